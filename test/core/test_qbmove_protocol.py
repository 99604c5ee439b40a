"""Tests of the qbmove v6 codec: the byte examples of qbmove-protocol.md §9, round trips, units."""

import math
import struct

import numpy as np
import pytest

from vsa_ros.core import qbmove_protocol as qp


def h(text: str) -> bytes:
    return bytes.fromhex(text.replace(' ', ''))


# ------------------------------------------------------------------- §9 worked byte examples

@pytest.mark.parametrize('encoded, expected', [
    (qp.encode_ping(1), '3A 3A 01 02 00 00'),
    (qp.encode_ping(0), '3A 3A 00 02 00 00'),
    (qp.encode_activate(1, True), '3A 3A 01 03 80 03 83'),
    (qp.encode_activate(1, False), '3A 3A 01 03 80 00 80'),
    (qp.encode_get_activate(1), '3A 3A 01 02 81 81'),
    (qp.encode_set_inputs(1, 1000, -1000), '3A 3A 01 06 82 03 E8 FC 18 8D'),
    (qp.encode_set_inputs_ack(1, 1000, -1000), '3A 3A 01 06 93 03 E8 FC 18 9C'),
    (qp.encode_set_pos_stiff(1, 0, 16384), '3A 3A 01 06 87 00 00 40 00 C7'),
    (qp.encode_get_measurements(1), '3A 3A 01 02 84 84'),
    (qp.encode_get_currents(1), '3A 3A 01 02 85 85'),
    (qp.encode_get_inputs(1), '3A 3A 01 02 83 83'),
    (qp.encode_get_info(1), '3A 3A 01 04 06 00 00 06'),
    (qp.encode_get_param_list(1), '3A 3A 01 04 0C 00 00 0C'),
    (qp.encode_set_param(1, qp.Param.ID, 5), '3A 3A 01 05 0C 00 01 05 08'),
    (qp.encode_set_param(1, qp.Param.POS_PID, [0.1, 0.0, 0.8]),
     '3A 3A 01 10 0C 00 02 3D CC CC CD 00 00 00 00 3F 4C CC CD 8C'),
    (qp.encode_set_param(1, qp.Param.POS_LIMITS, [-15000, 15000, -15000, 15000]),
     '3A 3A 01 14 0C 00 0B FF FF C5 68 00 00 3A 98 FF FF C5 68 00 00 3A 98 07'),
    (qp.encode_store_params(1), '3A 3A 01 02 03 03'),
    (qp.encode_set_zeros(1, [-100, 200, -300]), '3A 3A 01 08 01 FF 9C 00 C8 FE D4 80'),
    (qp.encode_set_watchdog(1, 60), '3A 3A 01 03 8F 1E 91'),
    (qp.encode_set_baudrate(1, 2_000_000), '3A 3A 01 03 90 03 93'),
    (qp.encode_calibrate(1), '3A 3A 01 02 0B 0B'),
    (qp.encode_bootloader(1), '3A 3A 01 02 09 09'),
    (qp.encode_restore_params(1), '3A 3A 01 02 05 05'),
    (qp.encode_init_mem(1), '3A 3A 01 02 0A 0A'),
])
def test_section9_requests(encoded, expected):
    assert encoded == h(expected)


def test_section9_replies():
    ping = qp.parse_frame(h('3A 3A 01 02 00 00'))
    assert qp.decode_ping(ping) == 1
    on = qp.parse_frame(h('3A 3A 01 03 81 03 82'))
    assert qp.decode_get_activate(on) is True
    meas = qp.parse_frame(h('3A 3A 01 08 84 00 64 FF 38 01 2C 0A'))
    assert qp.decode_measurements(meas) == (100, -200, 300)
    assert qp.decode_measurements(meas).shaft == 300
    curr = qp.parse_frame(h('3A 3A 01 06 85 00 FA FF 88 08'))
    assert qp.decode_currents(curr) == (250, -120)
    ack = qp.parse_frame(h('3A 3A 01 02 01 01'))
    assert qp.decode_ack(ack) is True


def test_checksum_is_xor_of_command_and_payload():
    assert qp.checksum(b'') == 0
    assert qp.checksum(h('82 03 E8 FC 18')) == 0x8D
    frame = qp.encode_frame(7, 0x42, b'\x01\x02\x04')
    assert frame == h('3A 3A 07 05 42 01 02 04 45')


# ------------------------------------------------------------------------- decoders, errors

def test_decode_ack_legacy_error_and_v7_echo():
    assert qp.decode_ack(qp.parse_frame(h('3A 3A 02 02 00 00'))) is False
    v7 = qp.Frame(2, qp.Command.STORE_PARAMS, b'\x01')
    assert qp.decode_ack(v7, command=qp.Command.STORE_PARAMS) is True
    with pytest.raises(qp.ProtocolError):
        qp.decode_ack(qp.Frame(2, qp.Command.GET_MEASUREMENTS, b'\x00' * 6))


def test_decoders_reject_wrong_command_and_length():
    with pytest.raises(qp.ProtocolError):
        qp.decode_measurements(qp.Frame(1, qp.Command.GET_CURRENTS, b'\x00' * 4))
    with pytest.raises(qp.ProtocolError):
        qp.decode_measurements(qp.Frame(1, qp.Command.GET_MEASUREMENTS, b'\x00' * 4))
    with pytest.raises(qp.ProtocolError):
        qp.decode_get_activate(qp.Frame(1, qp.Command.GET_ACTIVATE, b'\x01'))
    assert qp.decode_get_activate(qp.Frame(1, qp.Command.GET_ACTIVATE, b'\x00')) is False


def test_parse_frame_errors():
    with pytest.raises(qp.ChecksumError):
        qp.parse_frame(h('3A 3A 01 02 84 85'))
    with pytest.raises(qp.ProtocolError):
        qp.parse_frame(h('3A 3A 01 03 84 84'))
    with pytest.raises(qp.ProtocolError):
        qp.parse_frame(h('3B 3A 01 02 84 84'))
    assert issubclass(qp.ChecksumError, qp.ProtocolError)
    assert issubclass(qp.DeviceTimeoutError, TimeoutError)


def test_curr_and_meas_layouts():
    # Intended layout: c1 c2 p1 p2 p3.
    payload = struct.pack('>5h', 250, -120, 100, -200, 300)
    frame = qp.Frame(1, qp.Command.GET_CURR_AND_MEAS, payload)
    assert qp.decode_curr_and_meas(frame) == (250, -120, 100, -200, 300)
    # Legacy firmware: body[5..6] = p1, body[7..8] uninitialised, body[9..10] = p2 (§8.1).
    body = bytearray(12)
    body[0] = 0x86
    body[1:5] = struct.pack('>2h', 250, -120)
    body[5:7] = struct.pack('>h', 100)
    body[7:9] = b'\xde\xad'
    body[9:11] = struct.pack('>h', -200)
    body[11] = qp.checksum(body[:11])
    raw = bytes((0x3A, 0x3A, 1, 12)) + bytes(body)
    legacy = qp.decode_curr_and_meas_legacy(qp.parse_frame(raw))
    assert legacy == (250, -120, 100, -200, None)


def test_set_inputs_ack_reply():
    assert qp.decode_set_inputs_ack(qp.Frame(1, qp.Command.SET_INPUTS_ACK, b'\x01')) is True
    assert qp.decode_set_inputs_ack(qp.Frame(1, qp.Command.SET_INPUTS_ACK, b'')) is True


@pytest.mark.parametrize('call', [
    lambda: qp.encode_set_inputs(1, 40000, 0),
    lambda: qp.encode_set_inputs(300, 0, 0),
    lambda: qp.encode_set_pos_stiff(1, 0, -40000),
    lambda: qp.encode_set_param(1, qp.Param.ID, 256),
    lambda: qp.encode_set_param(1, qp.Param.POS_PID, [0.1, 0.2]),
    lambda: qp.encode_set_param(1, 99, 1),
    lambda: qp.encode_set_param(1, qp.Param.POS_PID, [math.nan, 0.0, 0.0]),
    lambda: qp.encode_set_param(1, qp.Param.CURRENT_LIMIT, 1.5),
    lambda: qp.encode_set_watchdog(1, 501),
    lambda: qp.encode_set_zeros(1, [1, 2]),
    lambda: qp.encode_set_baudrate(1, 115200),
    lambda: qp.encode_frame(1, 1, b'\x00' * 254),
])
def test_encoders_reject_bad_input(call):
    with pytest.raises((ValueError, TypeError)):
        call()


def test_set_param_typed_round_trip():
    for index, (ptype, count) in qp.PARAM_SPECS.items():
        if ptype == qp.ParamType.FLOAT:
            values = [0.5 * (i + 1) for i in range(count)]
        elif ptype in (qp.ParamType.UINT8, qp.ParamType.UINT32):
            values = [i + 1 for i in range(count)]
        else:
            values = [-(i + 1) * 100 for i in range(count)]
        frame = qp.parse_frame(qp.encode_set_param(3, index, values))
        assert frame.command == qp.Command.GET_PARAM_LIST
        assert struct.unpack('>H', frame.payload[:2])[0] == index
        assert list(qp.unpack_param_values(index, frame.payload[2:])) == values


# ------------------------------------------------------------------------------- round trips

@pytest.mark.parametrize('m1, m2', [(0, 0), (32767, -32768), (-1, 1), (1000, -1000)])
def test_set_inputs_round_trip(m1, m2):
    frame = qp.parse_frame(qp.encode_set_inputs(5, m1, m2))
    assert (frame.device_id, frame.command) == (5, qp.Command.SET_INPUTS)
    assert struct.unpack('>2h', frame.payload) == (m1, m2)


def test_every_no_payload_encoder_is_a_valid_frame():
    for enc, cmd in [(qp.encode_get_measurements, 132), (qp.encode_get_currents, 133),
                     (qp.encode_get_curr_and_meas, 134), (qp.encode_get_inputs, 131),
                     (qp.encode_get_velocities, 137), (qp.encode_get_counters, 138),
                     (qp.encode_store_default_params, 4)]:
        frame = qp.parse_frame(enc(9))
        assert frame == qp.Frame(9, cmd, b'')


# --------------------------------------------------------------------------- parameter list

def _handmade_param_list() -> bytes:
    # Built by hand from the §4.1 layout, independent of the simulator.
    body = bytearray(1151)
    body[0], body[1] = 0x0C, 13

    def slot(p, type_code, values_bytes, label, menu=None):
        base = 2 + 50 * (p - 1)
        body[base] = type_code
        body[base + 1] = len(values_bytes[1])
        data = values_bytes[0]
        body[base + 2:base + 2 + len(data)] = data
        lab = label.encode() + b'\x00'
        start = base + 2 + len(data)
        body[start:start + len(lab)] = lab
        if menu is not None:
            body[start + len(lab)] = menu

    def vals(fmt, *values):
        return struct.pack('>' + fmt, *values), values

    slot(1, 2, vals('B', 7), '1 - Device ID:')
    slot(2, 7, vals('3f', -0.25, 0.0, -0.75), '2 - Position PID [P, I, D]:')
    slot(4, 0, vals('B', 0), '4 - Startup Activation: NO', menu=3)
    slot(7, 2, vals('3B', 1, 1, 2), '7 - Resolutions:')
    slot(8, 3, vals('3h', -5, 6, -7), '8 - Measurement Offsets:')
    slot(11, 5, vals('4i', -15000, 15000, -14000, 14000), '11 - Pos. limits [inf, sup]:')
    slot(13, 3, vals('h', 1500), '13 - Current limit:')
    for p in (3, 5, 6, 9, 10, 12):
        slot(p, 2, vals('B', 0), f'{p} - x:')
    menu = b'0 -> Usb\n1 -> Shaft\n'
    body[652:652 + len(menu)] = menu
    body[-1] = qp.checksum(body[:(1151 - 1) & 0xFF])
    return bytes((0x3A, 0x3A, 7, 1151 & 0xFF)) + bytes(body)


def test_decode_param_list_handmade():
    raw = b'\x00\x11' + _handmade_param_list()   # leading garbage is skipped
    plist = qp.decode_param_list(raw)
    assert plist.device_id == 7
    assert plist.length_byte == 0x7F
    assert plist.num_params == 13
    assert plist.values(qp.Param.ID) == (7,)
    assert plist.values(qp.Param.POS_PID) == (-0.25, 0.0, -0.75)
    assert plist.entries[4].label == '4 - Startup Activation: NO'
    assert plist.entries[4].menu == 3
    assert plist.resolutions == (1, 1, 2)
    assert plist.values(qp.Param.MEAS_OFFSET) == (-5, 6, -7)
    assert plist.position_limits == (-15000, 15000, -14000, 14000)
    assert plist.values(qp.Param.CURRENT_LIMIT) == (1500,)
    assert plist.menus[0] == '0 -> Usb\n1 -> Shaft\n'
    with pytest.raises(qp.ProtocolError):
        plist.values(14)


def test_decode_param_list_truncated_raises():
    with pytest.raises(qp.ProtocolError):
        qp.decode_param_list(_handmade_param_list()[:300])
    with pytest.raises(qp.ProtocolError):
        qp.decode_param_list(b'garbage')


# ------------------------------------------------------------------------------ info string

INFO_TEXT = (
    '\r\nFirmware version: QBADV v6.1.2.\r\n\r\nDEVICE INFO\r\nID: 3\r\n'
    'Number of sensors: 3\r\nPWM Limit: 100\r\n\r\nMOTOR INFO\r\n'
    'Motor references - Position: 0 0 \r\nMotor enabled: NO\r\n\r\nMEASUREMENTS INFO\r\n'
    'Sensor value:\r\n1 -> 0\r\n2 -> 0\r\n3 -> 0\r\nVoltage (mV): 24000\r\n'
    'Current 1 (mA): 0\r\nCurrent 2 (mA): 0\r\n\r\nDEVICE PARAMETERS\r\nPID Controller:\r\n'
    'P -> -0.099991\r\nI -> 0.000000\r\nD -> -0.799988\r\nCurrent PID Controller:\r\n'
    'P -> 3.000000\r\nI -> 0.000000\r\nD -> 0.000000\r\n\r\nStartup activation: NO\r\n'
    'Input mode: USB\r\nControl Mode: Position\r\nSensor resolution:\r\n1 -> 1\r\n2 -> 1\r\n'
    '3 -> 2\r\nMeasurement Offset:\r\n1 -> 0\r\n2 -> 0\r\n3 -> 0\r\n'
    'Measurement Multiplier:\r\n1 -> 1.000000\r\n2 -> 1.000000\r\n3 -> 1.000000\r\n'
    'Position limit active: 1\r\nPosition limit motor 1: inf -> -15000  sup -> 15000\r\n'
    'Position limit motor 2: inf -> -14000  sup -> 14000\r\nMax stiffness: 2750\r\n'
    'Current limit: 1500\r\ndebug: 0\r\n')


def test_parse_info():
    info = qp.parse_info(INFO_TEXT.encode())
    assert info.firmware_version == 'QBADV v6.1.2'
    assert info.device_id == 3
    assert info.max_stiffness == 2750
    assert info.motor_enabled is False
    assert info.resolutions == (1, 1, 2)
    assert info.position_limits == (-15000, 15000, -14000, 14000)
    assert info.current_limit == 1500
    assert info.voltage_mv == 24000
    assert info.fields['Control Mode'] == 'Position'


def test_parse_info_defaults_max_stiffness_like_ros():
    assert qp.parse_info('garbage without the line').max_stiffness == 3000


# ------------------------------------------------------------------------------------- units

def test_rad_per_tick_matches_section_3_1():
    assert qp.rad_per_tick(1) == pytest.approx(math.pi / 16384)
    assert qp.rad_per_tick(1) == pytest.approx(1.9175e-4, rel=1e-4)
    assert qp.rad_per_tick(0) == pytest.approx(2 * math.pi / 65536)
    assert qp.rad_per_tick(3) == pytest.approx(math.pi / 4096)
    # One full turn is 32768 wire ticks at res 1 (65536 >> 1).
    assert qp.ticks_to_rad(32768 // 2, 1) == pytest.approx(math.pi)


def test_tick_conversions_scalar_and_array():
    assert qp.rad_to_ticks(math.pi / 2, 1) == 8192
    assert qp.rad_to_ticks(-2.876, 1) == round(-2.876 * 16384 / math.pi)
    arr = qp.ticks_to_rad(np.array([100, -200, 300]), np.array([1, 1, 2]))
    np.testing.assert_allclose(arr, [100 * math.pi / 16384, -200 * math.pi / 16384,
                                     300 * math.pi / 8192])
    back = qp.rad_to_ticks(arr, np.array([1, 1, 2]))
    np.testing.assert_array_equal(back, [100, -200, 300])
    with pytest.raises(ValueError):
        qp.rad_to_ticks(math.nan)
    with pytest.raises(ValueError):
        qp.rad_to_ticks(7.0, 1)     # > 2 pi at res 1 does not fit int16
    with pytest.raises(ValueError):
        qp.rad_per_tick(16)


# -------------------------------------------------------------------------- one board's codec

TICK1 = math.pi / 16384     # one wire tick at resolution 1 (§3.1) [rad]
TICK2 = math.pi / 8192      # ... at resolution 2


def test_board_codec_clamps_once_and_says_how_many():
    codec = qp.BoardCodec((-0.5, 0.4), (1, 1, 2))
    assert codec.clamp(0.1, -0.2) == (0.1, -0.2, 0)
    assert codec.clamp(2.0, -0.2) == (0.4, -0.2, 1)
    assert codec.clamp(-3.0, 7.0) == (-0.5, 0.4, 2)
    # NaN (an entry not commanded) passes, uncounted.
    motor1, motor2, clamped = codec.clamp(math.nan, 9.0)
    assert math.isnan(motor1) and motor2 == 0.4 and clamped == 1
    # The references' ticks use each motor's own resolution, after the clamp.
    assert codec.reference_ticks(2.0, -3.0) == (round(0.4 / TICK1), round(-0.5 / TICK1), 2)
    assert qp.BoardCodec((-3.0, 3.0), (2, 1, 1)).reference_ticks(1.0, 1.0) \
        == (round(1.0 / TICK2), round(1.0 / TICK1), 0)
    with pytest.raises(ValueError, match='angle must be finite'):
        codec.reference_ticks(math.nan, 0.0)


def test_board_codec_converts_readings_with_each_sensors_resolution():
    codec = qp.BoardCodec((-2.876, 2.876), (1, 1, 2))
    assert codec.positions((16384, -8192, 8192)) == (math.pi, -math.pi / 2, math.pi)
    assert codec.currents((1500, -20)) == pytest.approx((1.5, -0.02))
    # Param 11 is (inf1, sup1, inf2, sup2): motor 1's resolution for the first pair (§3.2).
    codec = qp.BoardCodec((-2.876, 2.876), (1, 2, 1))
    assert codec.position_limits((-15000, 15000, -7500, 7500)) == pytest.approx(
        (-15000 * TICK1, 15000 * TICK1, -7500 * TICK2, 7500 * TICK2))
    assert codec.max_stiffness(3000) == pytest.approx(3000 * TICK1)


@pytest.mark.parametrize('limits, resolutions, words', [
    ((0.4, -0.5), (1, 1, 1), 'motor_limits must be finite'),
    ((-0.5, math.inf), (1, 1, 1), 'motor_limits must be finite'),
    ((0.5,), (1, 1, 1), 'motor_limits must be finite'),
    ((-0.5, 0.5), (1, 1), 'resolutions must be 3 shifts'),
    ((-0.5, 0.5), (1, 16, 1), 'resolution must be in 0..15'),
])
def test_board_codec_refuses_bad_parameters(limits, resolutions, words):
    with pytest.raises(ValueError, match=words):
        qp.BoardCodec(limits, resolutions)


def test_current_conversions():
    assert qp.ma_to_amp(250) == pytest.approx(0.25)
    np.testing.assert_allclose(qp.ma_to_amp(np.array([250, -120])), [0.25, -0.12])
    assert qp.amp_to_ma(-0.12) == -120
    with pytest.raises(ValueError):
        qp.amp_to_ma(math.inf)


def test_command_enum_codes():
    assert qp.Command.GET_MEASUREMENTS == 132
    assert qp.Command.SET_INPUTS_ACK == 147
    assert qp.Command.GET_PARAM_LIST == 12
    assert qp.Command.SET_WATCHDOG == 0x8F
