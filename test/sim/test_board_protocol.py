"""Simulated qbmove board against the codec: replies, silences and firmware quirks (no pty)."""

import math
import struct

from hypothesis import given, settings, strategies as st
import pytest

from vsa_ros.core import qbmove_protocol as qp
from vsa_ros.sim.qbmove_board import BoardConfig, QbmoveBoard, WATCHDOG_TICK_SECONDS
from vsa_ros.sim.qbmove_physics import QbmovePhysicsParams


def h(text: str) -> bytes:
    return bytes.fromhex(text.replace(' ', ''))


def ask(board: QbmoveBoard, request: bytes) -> qp.Frame:
    reply = board.receive(request)
    return qp.parse_frame(reply)


def measurements(board: QbmoveBoard, device_id: int = 1) -> qp.Measurements:
    return qp.decode_measurements(ask(board, qp.encode_get_measurements(device_id)))


@pytest.fixture
def board() -> QbmoveBoard:
    # Watchdog off unless a test turns it on, so long steps do not switch the motors off.
    return QbmoveBoard(BoardConfig(device_id=1, watchdog_period=0))


# ---------------------------------------------------------------- receive state machine §1.6

def test_ping_reply_bytes(board):
    assert board.receive(h('3A 3A 01 02 00 00')) == h('3A 3A 01 02 00 00')


def test_broadcast_is_answered_with_own_id():
    board = QbmoveBoard(BoardConfig(device_id=7, watchdog_period=0))
    assert board.receive(qp.encode_ping(0)) == h('3A 3A 07 02 00 00')


def test_other_ids_are_unloaded_even_when_their_payload_looks_like_a_header(board):
    # SET_INPUTS to ID 2 with payload 3A 3A 3A 3A: UNLOAD must skip it as data.
    other = qp.encode_set_inputs(2, 0x3A3A, 0x3A3A)
    assert other.count(b'::') >= 2
    assert board.receive(other + qp.encode_ping(1)) == h('3A 3A 01 02 00 00')
    assert board.receive(qp.encode_ping(2)) == b''


def test_split_bytes_one_at_a_time(board):
    out = b''.join(board.receive(bytes((b,))) for b in qp.encode_ping(1) * 2)
    assert out == h('3A 3A 01 02 00 00') * 2


@pytest.mark.parametrize('bad_len', [0, 1, 129, 255])
def test_length_bounds_drop_back_to_wait_start(board, bad_len):
    # After a bad LEN the machine is in WAIT_START again, so the next frame is served.
    assert board.receive(bytes((0x3A, 0x3A, 1, bad_len)) + qp.encode_ping(1)) == \
        h('3A 3A 01 02 00 00')


def test_max_length_128_is_accepted(board):
    # LEN 128: CMD 0x0C (set param 1 = ID 9) followed by padding, checksum last.
    body = bytearray(128)
    body[0:4] = b'\x0c\x00\x01\x09'
    body[127] = qp.checksum(body[:127])
    assert board.receive(bytes((0x3A, 0x3A, 1, 128)) + bytes(body)) == b''
    assert board.receive(qp.encode_ping(1)) == h('3A 3A 09 02 00 00')  # g_mem.id replies


def test_bad_checksum_and_unknown_commands_are_silent(board):
    assert board.receive(h('3A 3A 01 02 84 85')) == b''
    for cmd in (qp.Command.GET_ACCEL, qp.Command.GET_CYCLE_TIME, qp.Command.SET_INPUTS_ACK,
                qp.Command.GET_EMG, 0x55, qp.Command.HAND_CALIBRATE):
        assert board.receive(qp.encode_frame(1, cmd, b'\x00\x00\x00\x00')) == b'', cmd
    assert board.receive(qp.encode_ping(1)) == h('3A 3A 01 02 00 00')


@pytest.mark.parametrize('request_bytes', [
    qp.encode_set_inputs(1, 100, -100),
    qp.encode_activate(1, True),
    qp.encode_activate(1, False),
    qp.encode_set_pos_stiff(1, 0, 1000),
    qp.encode_set_watchdog(1, 60),
    qp.encode_set_baudrate(1, 2_000_000),
    qp.encode_set_param(1, qp.Param.CURRENT_LIMIT, 1200),
    qp.encode_set_param(1, qp.Param.POS_PID, [0.1, 0.0, 0.8]),
])
def test_commands_without_reply(board, request_bytes):
    assert board.receive(request_bytes) == b''


def test_question_mark_crlf_prints_info_unframed(board):
    out = board.receive(b'xx?\r\n')
    assert out.startswith(b'\r\nFirmware version: QBADV v6.1.2.\r\n')
    assert not out.startswith(b'::')
    assert qp.parse_info(out).max_stiffness == 3000
    # Framed get-info gives the same text.
    assert board.receive(qp.encode_get_info(1)) == out


def test_acks_are_legacy(board):
    for request in (qp.encode_store_params(1), qp.encode_store_default_params(1),
                    qp.encode_restore_params(1), qp.encode_set_zeros(1, [0, 0, 0])):
        assert board.receive(request) == h('3A 3A 01 02 01 01')
    assert board.receive(qp.encode_calibrate(1)) == h('3A 3A 01 02 01 01')
    assert board.calibrating
    # RX is switched off by the first 10 Hz calibration step, then stays off (§8.7).
    assert board.receive(qp.encode_ping(1)) == h('3A 3A 01 02 00 00')
    board.step(0.15)
    assert board.receive(qp.encode_ping(1)) == b''


def test_init_mem_resets_the_id_to_one():
    board = QbmoveBoard(BoardConfig(device_id=4, watchdog_period=0))
    assert board.receive(qp.encode_init_mem(4)) == h('3A 3A 01 02 01 01')
    assert board.receive(qp.encode_ping(1)) == h('3A 3A 01 02 00 00')


def test_set_inputs_ack_in_62_mode():
    board = QbmoveBoard(BoardConfig(firmware_62=True, watchdog_period=0))
    reply = board.receive(qp.encode_set_inputs_ack(1, 1000, -1000))
    assert reply == h('3A 3A 01 03 93 01 92')
    assert qp.decode_set_inputs_ack(qp.parse_frame(reply))
    board.step(0.002)
    assert qp.decode_inputs(ask(board, qp.encode_get_inputs(1))) == (-1000, 1000)


# ------------------------------------------------------------- previous-cycle data, timing

def test_get_inputs_reports_previous_cycle_and_adv_sign(board):
    board.receive(qp.encode_set_inputs(1, 1000, -1000))
    assert qp.decode_inputs(ask(board, qp.encode_get_inputs(1))) == (0, 0)
    board.cycle()      # g_ref <- g_refNew at the end of this cycle; g_refOld still old
    assert qp.decode_inputs(ask(board, qp.encode_get_inputs(1))) == (0, 0)
    board.cycle()
    # FW-ADV stores -ref << res and GET_INPUTS does not negate back (§3.5).
    assert qp.decode_inputs(ask(board, qp.encode_get_inputs(1))) == (-1000, 1000)
    assert board.internal_references() == [-2000, 2000]


def test_mmp_has_no_sign_quirk():
    board = QbmoveBoard(BoardConfig(flavor='MMP'))
    board.receive(qp.encode_set_inputs(1, 1000, -1000))
    board.step(0.002)
    assert qp.decode_inputs(ask(board, qp.encode_get_inputs(1))) == (1000, -1000)
    assert board.internal_references() == [2000, -2000]
    assert qp.parse_info(board.info_text()).firmware_version == 'QBMMP v6.1.0'


def test_get_activate_sees_activate_at_once_and_reports_mask(board):
    # qbadmin sends GET_ACTIVATE 1 ms after ACTIVATE, when the firmware has run a cycle and
    # loaded g_ref.onoff: bytes handed over together must get the same answer (issue 13).
    assert board.receive(qp.encode_activate(1, True) + qp.encode_get_activate(1)) == \
        h('3A 3A 01 03 81 03 82')
    assert board.motors_on                     # MOTOR_ON_OFF is written at once
    board.cycle()
    assert board.receive(qp.encode_get_activate(1)) == h('3A 3A 01 03 81 03 82')
    assert board.receive(qp.encode_activate(1, False) + qp.encode_get_activate(1)) == \
        h('3A 3A 01 03 81 00 81')
    assert not board.motors_on


@pytest.mark.parametrize('flavor, settled', [('ADV', (1000, -1000)), ('MMP', (1000, -1000))])
def test_set_inputs_moves_motors_and_measurements_follow(flavor, settled):
    board = QbmoveBoard(BoardConfig(flavor=flavor, watchdog_period=0))
    board.receive(qp.encode_activate(1, True))
    board.receive(qp.encode_set_inputs(1, 1000, -1000))
    board.step(1.0)
    m1, m2, shaft = measurements(board)
    assert (m1, m2) == settled
    assert abs(shaft) <= 8          # symmetric springs: shaft at (q1 + q2) / 2 = 0
    # Measurements convert with the codec's rad/tick and agree with the true angles.
    true = board.physics.motor_positions
    sign = -1 if flavor == 'ADV' else 1
    quantum = 16 * 2 * math.pi / 65536   # the 12-bit sensor quantum (§3.1)
    assert qp.ticks_to_rad(m1, 1) == pytest.approx(sign * true[0], abs=quantum)


def test_currents_sign_follows_the_wire_frame(board):
    # Motor 1 above the shaft, motor 2 below: spring 1 pulls motor 1 down, so motor 1 pushes
    # up (positive current), motor 2 the opposite.
    board.receive(qp.encode_activate(1, True))
    board.receive(qp.encode_set_inputs(1, 2000, -2000))
    board.step(1.0)
    c1, c2 = qp.decode_currents(ask(board, qp.encode_get_currents(1)))
    assert c1 > 20 and c2 < -20
    # Magnitude: c_t * k sinh(a * preset) with preset = 2000 ticks (method.md eq. 5).
    preset = 2000 * qp.rad_per_tick(1)
    expected = 1.5 * 0.0223 * math.sinh(6.8465 * preset) * 1000
    assert c1 == pytest.approx(expected, rel=0.15)
    assert -c2 == pytest.approx(expected, rel=0.15)


def firmware_current(milliamps: float) -> int:
    # FW-ADV analog_read_end: 12-bit ADC counts, zero at 1638, (ADC - 1638) * 25771 >> 13 mA.
    adc = min(4095, 1638 + round(abs(milliamps) * 8192 / 25771))
    return int(math.copysign(((adc - 1638) * 25771) // 8192, milliamps))


def test_currents_pass_the_firmware_adc_and_saturate_at_7729_ma():
    # qbadmin -s 6000,-6000: the springs hold ~44 A of motor current, which wrapped at 16 bits
    # (-21464 / 21451 mA); the firmware's 12-bit ADC saturates at (4095 - 1638) * 25771 >> 13.
    assert firmware_current(1e6) == 7729
    # Without the deflection stop, which keeps the default springs below 4 A.
    board = QbmoveBoard(BoardConfig(device_id=1, watchdog_period=0,
                                    physics=QbmovePhysicsParams(max_deflection=math.inf)))
    board.receive(qp.encode_activate(1, True))
    board.receive(qp.encode_set_inputs(1, 6000, -6000))
    board.step(1.5)
    true = board.physics.motor_currents
    assert abs(true[0]) > 30 and abs(true[1]) > 30          # the physics' own amperes
    assert qp.decode_currents(ask(board, qp.encode_get_currents(1))) == (7729, -7729)
    assert qp.decode_curr_and_meas(ask(board, qp.encode_get_curr_and_meas(1)))[:2] == \
        (7729, -7729)
    assert 'Current 1 (mA): 7729' in board.info_text()


def test_currents_are_quantised_as_the_adc_counts():
    params = QbmovePhysicsParams(current_noise=0.0, friction_current=0.0)
    board = QbmoveBoard(BoardConfig(device_id=1, watchdog_period=0, physics=params))
    board.receive(qp.encode_activate(1, True))
    board.receive(qp.encode_set_inputs(1, 2000, -2000))
    board.step(1.0)
    true = board.physics.motor_currents * 1000.0    # what the next cycle's ADC samples
    board.cycle()
    c1, c2 = qp.decode_currents(ask(board, qp.encode_get_currents(1)))
    # ADV: wire currents are signed opposite to the internal-frame torque (sign quirk).
    assert (c1, c2) == (firmware_current(-true[0]), firmware_current(-true[1]))
    assert 100 < c1 < 7729 and -7729 < c2 < -100


def test_resolution_shift():
    board = QbmoveBoard(BoardConfig(resolutions=(2, 2, 2), watchdog_period=0))
    board.receive(qp.encode_activate(1, True))
    board.receive(qp.encode_set_inputs(1, 500, -500))
    board.step(1.0)
    m1, m2, _ = measurements(board)
    assert (m1, m2) == (500, -500)
    # 500 ticks at res 2 are pi * 500 / 2**13 rad (§3.1).
    assert abs(board.physics.motor_positions[0]) == pytest.approx(
        math.pi * 500 / 2 ** 13, abs=16 * 2 * math.pi / 65536)
    assert qp.parse_info(board.info_text()).max_stiffness == 3000


# ---------------------------------------------------------------- layouts, refusal, limits

def test_curr_and_meas_correct_and_legacy_layouts():
    for legacy in (False, True):
        board = QbmoveBoard(BoardConfig(legacy_curr_and_meas=legacy, watchdog_period=0))
        board.receive(qp.encode_activate(1, True))
        board.receive(qp.encode_set_inputs(1, 1200, -800))
        board.step(1.0)
        meas = measurements(board)
        curr = qp.decode_currents(ask(board, qp.encode_get_currents(1)))
        frame = ask(board, qp.encode_get_curr_and_meas(1))
        assert len(frame.payload) == 10
        if legacy:
            raw = struct.unpack('>5h', frame.payload)
            assert raw[2] == meas.motor1 and raw[4] == meas.motor2   # at body 5 and 9
            assert qp.decode_curr_and_meas_legacy(frame) == (*curr, meas.motor1, meas.motor2,
                                                             None)
        else:
            assert qp.decode_curr_and_meas(frame) == (*curr, *meas)


def test_activation_refused_beyond_26000_internal_ticks():
    beyond = 26100 * 2 * math.pi / 65536
    for positions in ((beyond, 0.0), (0.0, -beyond)):
        board = QbmoveBoard(BoardConfig(motor_positions=positions, watchdog_period=0))
        board.receive(qp.encode_activate(1, True))
        board.cycle()
        assert not board.motors_on
        assert board.receive(qp.encode_get_activate(1)) == h('3A 3A 01 03 81 00 81')
    inside = 25900 * 2 * math.pi / 65536
    board = QbmoveBoard(BoardConfig(motor_positions=(inside, inside), watchdog_period=0))
    board.receive(qp.encode_activate(1, True))
    board.cycle()
    assert board.motors_on


def test_position_limits_clamp_references(board):
    board.receive(qp.encode_set_inputs(1, 20000, -20000))
    board.step(0.002)
    # Limits are +-30000 internal = +-15000 wire; ADV stores negated references.
    assert board.internal_references() == [-30000, 30000]
    # Lower the limits to +-10000 wire ticks, store, and clamp again.
    board.receive(qp.encode_set_param(1, qp.Param.POS_LIMITS, [-10000, 10000, -10000, 10000]))
    board.receive(qp.encode_store_params(1))
    board.receive(qp.encode_set_inputs(1, 12000, -12000))
    board.step(0.002)
    assert board.internal_references() == [-20000, 20000]


def test_set_pos_stiff_semantics(board):
    # stiff_int = max_stiffness * stiff / 32768 = 6000 * 0.5 = 3000 internal (§3.4).
    board.receive(qp.encode_set_pos_stiff(1, 0, 16384))
    board.step(0.002)
    assert board.internal_references() == [-3000, 3000]
    # Position clamped to [inf + max_stiff, sup - max_stiff] = +-24000 internal.
    board.receive(qp.encode_set_pos_stiff(1, 14000, 0))
    board.step(0.002)
    assert board.internal_references() == [-24000, -24000]


# ------------------------------------------------------------------ parameter list, info

def test_param_list_long_packet_quirks(board):
    raw = board.receive(qp.encode_get_param_list(1))
    assert len(raw) == 4 + 1151
    assert raw[:4] == h('3A 3A 01 7F')          # LEN = 1151 & 0xFF (§1.5)
    body = raw[4:]
    assert body[-1] == qp.checksum(body[:126])  # checksum over (1151 - 1) & 0xFF bytes
    plist = qp.decode_param_list(raw)
    assert plist.num_params == 13
    assert plist.values(qp.Param.ID) == (1,)
    assert plist.values(qp.Param.POS_PID) == pytest.approx((-0.1, 0.0, -0.8), abs=1e-4)
    assert plist.resolutions == (1, 1, 1)
    assert plist.position_limits == (-15000, 15000, -15000, 15000)
    assert plist.values(qp.Param.CURRENT_LIMIT) == (1500,)
    assert plist.entries[6].label == '6 - Control mode: Position'
    assert plist.entries[10].label == '10 - Pos. limit active: YES'
    assert len(plist.menus) == 3
    mmp = QbmoveBoard(BoardConfig(flavor='MMP')).receive(qp.encode_get_param_list(1))
    assert len(mmp) == 4 + 1201 and mmp[3] == 0xB1
    assert qp.decode_param_list(mmp).values(qp.Param.POS_PID) == pytest.approx((0.1, 0, 0.8),
                                                                               abs=1e-4)


def test_set_param_is_ram_only_until_store(board):
    board.receive(qp.encode_set_param(1, qp.Param.CURRENT_LIMIT, 1200))
    plist = qp.decode_param_list(board.receive(qp.encode_get_param_list(1)))
    assert plist.values(qp.Param.CURRENT_LIMIT) == (1500,)     # list shows c_mem
    board.receive(qp.encode_store_params(1))
    plist = qp.decode_param_list(board.receive(qp.encode_get_param_list(1)))
    assert plist.values(qp.Param.CURRENT_LIMIT) == (1200,)


def test_id_change_replies_from_old_id_then_moves(board):
    assert board.receive(h('3A 3A 01 05 0C 00 01 05 08')) == b''   # §9 example, no reply
    # Still listening on 1 (c_mem) but writing with the RAM ID 5 (g_mem).
    assert board.receive(qp.encode_ping(1)) == h('3A 3A 05 02 00 00')
    assert board.receive(qp.encode_ping(5)) == b''
    assert board.receive(qp.encode_store_params(1)) == h('3A 3A 01 02 01 01')
    assert board.receive(qp.encode_ping(5)) == h('3A 3A 05 02 00 00')
    assert board.receive(qp.encode_ping(1)) == b''
    assert board.device_id == 5


def test_offsets_sign_quirk_in_param_list(board):
    assert board.receive(qp.encode_set_zeros(1, [-100, 200, -300])) == h('3A 3A 01 02 01 01')
    board.receive(qp.encode_store_params(1))
    plist = qp.decode_param_list(board.receive(qp.encode_get_param_list(1)))
    # SET_ZEROS negates the motors, the list negates them back: the host reads what it set.
    assert plist.values(qp.Param.MEAS_OFFSET) == (-100, 200, -300)


def test_info_text_format(board):
    info = qp.parse_info(board.info_text())
    assert info.device_id == 1
    assert info.motor_enabled is False
    assert info.voltage_mv == 24000
    assert info.position_limits == (-15000, 15000, -15000, 15000)
    text = board.info_text()
    # PID printed from the int32 fixed point: trunc(-0.1 * 65536) / 65536 = -0.099991.
    assert 'P -> -0.099991\r\n' in text
    assert '\r\nMax stiffness: 3000\r\nCurrent limit: 1500\r\n' in text
    assert text.splitlines()[1] == 'Firmware version: QBADV v6.1.2.'


# ------------------------------------------------------------------------------- watchdog

def activated(board: QbmoveBoard) -> bool:
    return qp.decode_get_activate(ask(board, qp.encode_get_activate(board.device_id)))


def test_watchdog_clears_activation_without_rx():
    board = QbmoveBoard(BoardConfig(watchdog_period=0))
    board.receive(qp.encode_set_watchdog(1, 60))     # byte 30 -> (30 * 500) >> 10 = 14 ticks
    assert board.watchdog_period == 14
    period = 14 * WATCHDOG_TICK_SECONDS
    assert period == pytest.approx(0.6, abs=0.05)
    board.receive(qp.encode_activate(1, True))
    board.step(period - 0.05)
    assert activated(board)          # (this request refreshes the watchdog: restart the wait)
    board.step(period - 0.05)
    assert activated(board)
    board.step(period + 0.01)
    assert not activated(board)
    # FW-ADV 6.1.2 only clears g_ref.onoff: in position mode the motors are still driven.
    assert board.motors_on
    assert 'Motor enabled: NO' in board.info_text()


def test_watchdog_can_cut_the_motors():
    board = QbmoveBoard(BoardConfig(watchdog_period=0, watchdog_cuts_motors=True))
    board.receive(qp.encode_set_watchdog(1, 60))
    board.receive(qp.encode_activate(1, True))
    board.step(0.7)
    assert not board.motors_on
    assert not activated(board)
    board.receive(qp.encode_activate(1, True))      # a new ACTIVATE switches them on again
    board.cycle()
    assert board.motors_on and activated(board)


def test_watchdog_refreshed_by_any_byte_and_disabled_by_zero():
    board = QbmoveBoard(BoardConfig(watchdog_period=0))
    board.receive(qp.encode_set_watchdog(1, 60))
    board.receive(qp.encode_activate(1, True))
    for _ in range(10):
        board.step(0.3)
        board.receive(b'\x00')                       # garbage still refreshes it
    assert activated(board)
    board.receive(qp.encode_set_watchdog(1, 0))
    board.step(20.0)
    assert activated(board)


def test_adv_default_watchdog_is_about_ten_seconds():
    board = QbmoveBoard(BoardConfig(watchdog_cuts_motors=True))
    board.receive(qp.encode_activate(1, True))
    board.step(10.0)
    assert board.motors_on
    board.step(0.5)
    assert not board.motors_on
    assert not QbmoveBoard(BoardConfig(flavor='MMP')).watchdog_period


def test_calibration_finds_max_stiffness_from_the_current_threshold():
    board = QbmoveBoard(BoardConfig(watchdog_period=0, seed=4))
    assert board.receive(qp.encode_calibrate(1)) == h('3A 3A 01 02 01 01')
    board.step(2.0)
    assert board.calibrating and board.receive(qp.encode_ping(1)) == b''
    board.step(15.0)
    assert not board.calibrating
    assert board.receive(qp.encode_ping(1)) == h('3A 3A 01 02 00 00')
    # The stall threshold 1000 mA is crossed where c_t k sinh(a p) + i_f = 1 A (method.md
    # eq. 5 springs, c_t = 1.5 A/N·m, i_f = 0.05 A): p = asinh(0.95 / (1.5 k)) / a.
    preset = math.asinh(0.95 / (1.5 * 0.0223)) / 6.8465
    expected = preset / (2 * math.pi / 65536)
    assert board.max_stiffness == pytest.approx(expected, abs=3 * 91)
    info = qp.parse_info(board.receive(qp.encode_get_info(1)))
    assert info.max_stiffness == board.max_stiffness >> 1
    # Stored to both EEPROM pages: it survives a power cycle.
    board.power_cycle()
    assert board.max_stiffness == pytest.approx(expected, abs=3 * 91)


def test_set_zeros_shifts_all_three_readings_alike():
    board = QbmoveBoard(BoardConfig(watchdog_period=0, motor_positions=(0.2, -0.1)))
    board.cycle()
    before = measurements(board)
    board.receive(qp.encode_set_zeros(1, [100, 100, 100]))   # RAM offsets act at once
    board.cycle()
    board.cycle()
    after = measurements(board)
    assert [a - b for a, b in zip(after, before)] == [100, 100, 100]


def test_step_carries_fractions_of_a_cycle(board):
    assert board.step(0.0004) == 0
    assert board.step(0.0004) == 0
    assert board.step(0.0004) == 1
    assert board.time == pytest.approx(0.001)


def test_power_up_with_startup_activation_drives_to_zero():
    start = (0.3, -0.2)
    board = QbmoveBoard(BoardConfig(startup_activation=True, motor_positions=start,
                                    watchdog_period=0))
    assert board.motors_on
    assert board.receive(qp.encode_get_activate(1)) == h('3A 3A 01 03 81 03 82')
    board.step(1.0)
    assert measurements(board)[:2] == (0, 0)


def test_power_cycle_keeps_stored_and_loses_unsaved_parameters(board):
    board.receive(qp.encode_set_param(1, qp.Param.CURRENT_LIMIT, 1100))
    board.receive(qp.encode_store_params(1))
    board.receive(qp.encode_set_param(1, qp.Param.CURRENT_LIMIT, 900))   # never stored
    board.receive(qp.encode_activate(1, True))
    board.power_cycle()
    assert not board.motors_on
    assert qp.parse_info(board.info_text()).current_limit == 1100


def test_receive_replies_keeps_replies_apart(board):
    replies = board.receive_replies(qp.encode_ping(1) + b'?\r\n' + qp.encode_get_activate(1))
    assert replies[0] == h('3A 3A 01 02 00 00')
    assert replies[1].startswith(b'\r\nFirmware version:')
    assert replies[2] == h('3A 3A 01 03 81 00 81')
    assert len(replies) == 3


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from([
    qp.encode_ping(1), qp.encode_ping(2), qp.encode_get_measurements(1),
    qp.encode_get_measurements(3), qp.encode_set_inputs(1, 0x3A3A, -5),
    qp.encode_set_inputs(2, 0x3A3A, 0x3A3A), qp.encode_get_activate(1),
    qp.encode_activate(1, True), b'::', b'?\r\n', b'\x00\x3a', b'::\x01\x81',
    qp.encode_get_currents(0)]), max_size=12), st.data())
def test_any_split_gives_the_same_replies(requests, data):
    stream = b''.join(requests)
    whole = QbmoveBoard(BoardConfig(watchdog_period=0))
    split = QbmoveBoard(BoardConfig(watchdog_period=0))
    expected = whole.receive(stream)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=6)))
    out, last = b'', 0
    for cut in cuts + [len(stream)]:
        out += split.receive(stream[last:cut])
        last = cut
    assert out == expected
