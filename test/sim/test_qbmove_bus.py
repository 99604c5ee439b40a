"""
QbmoveBus and BusWorker against simulated qbmove boards on a real pseudo-terminal.

Expected values come from qbmove-protocol.md (factory limits +-30000 internal ticks of 65536 per
turn, §3.2; max stiffness 3000 << res, §3.4; activation refused beyond 26000 ticks, §2; symmetric
springs balance at the motors' mean, method.md eq. 4) and from the simulator's true state, never
from the code under test.  The boards default to FW-ADV, whose sign quirk (§3.5) makes the wire
frame the negated internal frame of the physics.
"""

import ctypes
import math
import os

import numpy as np
import pytest

from vsa_test_support import wait_for

from vsa_ros.core import qbmove_protocol as qp
from vsa_ros.core.qbmove_protocol import DeviceTimeoutError
from vsa_ros.io.bus_worker import BusWorker
from vsa_ros.io.driver_config import DriverConfig
from vsa_ros.io.qbmove_bus import QbmoveBus
from vsa_ros.sim.pty_bus import PtyBus
from vsa_ros.sim.qbmove_board import BoardConfig, QbmoveBoard

RAD_PER_INTERNAL_TICK = 2 * math.pi / 65536
# Encoder quantum: 16 internal ticks (12-bit sensor, §3.1).
QUANTUM = 16 * RAD_PER_INTERNAL_TICK


def truth(port, board):
    """Return (motor1, motor2, shaft) [rad] of the physics in the wire frame."""
    with port.lock:
        sign = -1.0 if board.config.sign_quirk else 1.0
        motors = sign * np.asarray(board.physics.motor_positions, dtype=float)
        return np.array([motors[0], motors[1], sign * board.physics.shaft_position])


@pytest.fixture
def sim():
    with PtyBus([[BoardConfig(device_id=1), BoardConfig(device_id=2)]]) as bus:
        yield bus


@pytest.fixture
def sim4():
    with PtyBus([[BoardConfig(device_id=i, seed=i) for i in (1, 2, 3, 4)]]) as bus:
        yield bus


def make_bus(port, ids, **kwargs):
    kwargs.setdefault('timeout', 0.03)   # generous on a loaded 2-core machine
    bus = QbmoveBus(DriverConfig(port=port.path, device_ids=tuple(ids), **kwargs))
    bus.open()
    return bus


def test_ping_answers_present_boards_and_counts_timeouts_of_absent_ones(sim):
    port = sim.port()
    bus = make_bus(port, [1, 2, 7], retries=2)
    try:
        assert bus.ping(1) and bus.ping(2)
        assert not bus.ping(7)
        counters = bus.counters()[7]
        # Three attempts (retries=2), none answered, one failed request.  (On a loaded machine a
        # late reply to an earlier ping may land in one attempt: then it counts as malformed.)
        assert counters['timeouts'] + counters['malformed'] == 3
        assert counters['timeouts'] >= 2
        assert counters['retries'] == 2
        assert counters['failures'] == 1
        assert bus.counters()[1]['replies'] == 1
    finally:
        bus.close()


def test_board_config_uses_resolution_for_limits_and_max_stiffness():
    with PtyBus([[BoardConfig(device_id=3, resolutions=(2, 2, 2))]]) as sim:
        bus = make_bus(sim.port(), [3])
        try:
            status = bus.read_board_config(3)
            assert status.resolutions == (2, 2, 2)
            limit = 30000 * RAD_PER_INTERNAL_TICK      # factory +-30000 internal (§3.2)
            np.testing.assert_allclose(status.position_limits,
                                       [-limit, limit, -limit, limit], atol=1e-9)
            # memInit: max_stiffness = 3000 << res internal ticks (§3.4).
            assert status.max_stiffness == pytest.approx((3000 << 2) * RAD_PER_INTERNAL_TICK)
            assert status.firmware_version == 'QBADV v6.1.2'
            assert 'ID: 3' in bus.get_info(3)
            # At resolution 2 a wire tick is 4 internal ticks: readings still in rad.
            assert bus.activate(3, True)
            bus.set_inputs(3, 1.0, -0.5)
            board = sim.port().board(3)
            assert wait_for(lambda: np.allclose(truth(sim.port(), board)[:2], [1.0, -0.5],
                                                atol=3e-3))
            measured = bus.get_measurements(3)
            np.testing.assert_allclose(measured[:2], truth(sim.port(), board)[:2],
                                       atol=2 * QUANTUM)
        finally:
            bus.close()


def test_activate_and_deactivate_are_verified_on_the_board(sim):
    port = sim.port()
    bus = make_bus(port, [1, 2])
    try:
        assert not port.board(1).motors_on
        assert bus.activate(1, True)
        assert port.board(1).motors_on and not port.board(2).motors_on
        assert bus.get_activate(1) is True
        assert bus.activate(1, False)
        assert not port.board(1).motors_on
    finally:
        bus.close()


def test_activation_refused_beyond_the_lost_rotation_limit():
    # 2.6 rad = 149 deg > 26000/65536 turn = 142.8 deg (§2 notes): the firmware forces it off.
    with PtyBus([[BoardConfig(device_id=1, motor_positions=(2.6, 0.0))]]) as sim:
        bus = make_bus(sim.port(), [1], rate=50.0)
        try:
            assert not bus.activate(1, True)
            assert not sim.port().board(1).motors_on
            worker = BusWorker(bus)
            failures = worker.set_motors(True)
            assert failures[0].refused and '142.8' in failures[0].text
            assert not worker.motors_wanted()[0]
        finally:
            bus.close()


def test_set_inputs_moves_the_motors_and_measurements_match_the_truth(sim):
    port = sim.port()
    bus = make_bus(port, [1, 2])
    board = port.board(1)
    try:
        assert bus.activate(1, True)
        bus.set_inputs(1, 0.6, -0.4)
        assert wait_for(lambda: np.allclose(truth(port, board)[:2], [0.6, -0.4], atol=2e-3))
        measured = bus.get_measurements(1)
        true = truth(port, board)
        np.testing.assert_allclose(measured[:2], true[:2], atol=2 * QUANTUM)
        assert measured[2] == pytest.approx(true[2], abs=0.02)
        currents = bus.get_currents(1)
        assert currents.shape == (2,) and np.all(np.isfinite(currents))
        # Board 2 was never activated: it did not move.
        np.testing.assert_allclose(truth(port, port.board(2))[:2], [0.0, 0.0], atol=1e-9)
    finally:
        bus.close()


def test_shaft_follows_the_springs_to_the_motors_mean(sim):
    port = sim.port()
    bus = make_bus(port, [1])
    try:
        assert bus.activate(1, True)
        bus.set_inputs(1, 0.5, 0.1)
        board = port.board(1)

        def settled_near(x):
            # Symmetric springs balance at x = (q1 + q2) / 2 (method.md eq. 4); shaft stiction
            # (f_c = 0.01 N m, §7) can hold it f_c / stiffness away: 0.016 rad at this preset
            # (2 a k cosh(a 0.2) = 0.6 N m/rad with a = 6.7, k = 0.022 of §7).
            with port.lock:
                moving = abs(board.physics.shaft_velocity) > 1e-3
            return not moving and abs(truth(port, board)[2] - x) < 0.02

        assert wait_for(lambda: settled_near(0.3), timeout=10.0)
        measured = bus.get_measurements(1)
        assert measured[2] == pytest.approx(0.5 * (measured[0] + measured[1]), abs=0.025)
        assert measured[2] == pytest.approx(truth(port, board)[2], abs=2 * QUANTUM)
        # The other direction: the shaft follows when the motors move together.
        bus.set_inputs(1, -0.2, -0.6)
        assert wait_for(lambda: settled_near(-0.4), timeout=10.0)
        assert bus.get_measurements(1)[2] == pytest.approx(-0.4, abs=0.025)
    finally:
        bus.close()


def test_four_boards_on_one_bus_follow_their_own_commands(sim4):
    port = sim4.port()
    bus = make_bus(port, [1, 2, 3, 4])
    commands = np.array([[0.3, -0.3], [0.1, 0.5], [-0.4, -0.2], [0.0, 0.25]])
    try:
        for device_id in (1, 2, 3, 4):
            assert bus.activate(device_id, True)

        def settled():
            result = bus.cycle(commands)
            return result.ok.all() and np.allclose(result.positions[:, :2], commands,
                                                   atol=3e-3)
        assert wait_for(settled, timeout=10.0)
        result = bus.cycle(commands)
        assert result.positions.shape == (4, 3) and result.currents.shape == (4, 2)
        assert np.all(np.isfinite(result.currents))
        for k, device_id in enumerate((1, 2, 3, 4)):
            true = truth(port, port.board(device_id))
            np.testing.assert_allclose(result.positions[k, :2], true[:2], atol=2 * QUANTUM)
            assert result.positions[k, 2] == pytest.approx(true[2], abs=0.02)
        assert all(c['failures'] == 0 for c in bus.counters().values())
    finally:
        bus.close()


def test_combined_read_uses_cmd_134_and_agrees_with_separate_reads(sim):
    port = sim.port()
    bus = make_bus(port, [1, 2], combined_read=True)
    try:
        assert bus.activate(1, True)
        bus.set_inputs(1, 0.4, 0.2)
        board = port.board(1)

        def settled():
            # The servo holds half an encoder quantum (7.7e-4 rad) off the reference; the
            # shaft must have stopped swinging too, or the two reads below would differ.
            with port.lock:
                still = abs(board.physics.shaft_velocity) < 1e-3
            return still and np.allclose(truth(port, board)[:2], [0.4, 0.2], atol=1.5e-3)
        assert wait_for(settled)
        before = dict(port.board(1).counters)
        result = bus.cycle()
        after = port.board(1).counters
        assert after['get_curr_meas'] == before['get_curr_meas'] + 1
        assert after['get_meas'] == before['get_meas']
        assert after['get_curr'] == before['get_curr']
        assert result.ok.all() and np.all(np.isfinite(result.currents))
        separate = bus.get_measurements(1)
        np.testing.assert_allclose(result.positions[0], separate, atol=2 * QUANTUM)
    finally:
        bus.close()


def test_default_cycle_reads_positions_and_currents_as_two_requests(sim):
    port = sim.port()
    bus = make_bus(port, [1])
    try:
        before = dict(port.board(1).counters)
        result = bus.cycle(np.array([[0.0, 0.0]]))
        after = port.board(1).counters
        assert after['get_meas'] == before['get_meas'] + 1
        assert after['get_curr'] == before['get_curr'] + 1
        assert after['get_curr_meas'] == before['get_curr_meas']
        # The references leave last, in a write the cycle does not wait for.
        assert wait_for(lambda: port.board(1).counters['set_inputs'] == before['set_inputs'] + 1,
                        timeout=1.0)
        assert result.ok.all() and np.all(np.isfinite(result.currents))
    finally:
        bus.close()


def test_the_references_leave_after_every_read_in_one_write(sim4):
    # Nothing waits for SET_INPUTS (no reply), so its wire time must not delay the reads.
    port = sim4.port()
    bus = make_bus(port, [1, 2, 3, 4], combined_read=True)
    writes = []
    write = bus.transport.write
    bus.transport.write = lambda data: (writes.append(bytes(data)), write(data))[1]
    commands = np.array([[0.1, -0.1], [0.2, 0.0], [0.0, 0.3], [-0.2, 0.1]])
    try:
        result = bus.cycle(commands)
    finally:
        bus.close()
    assert result.ok.all()
    assert writes[:4] == [qp.encode_get_curr_and_meas(i) for i in (1, 2, 3, 4)]
    ticks = qp.rad_to_ticks(commands, 1)
    batch = b''.join(qp.encode_set_inputs(i, int(a), int(b))
                     for i, (a, b) in zip((1, 2, 3, 4), ticks))
    assert writes[4:] == [batch]


def test_one_percent_byte_corruption_is_survived_and_counted(sim4):
    port = sim4.port()
    bus = make_bus(port, [1, 2, 3, 4])
    commands = np.array([[0.2, -0.2], [0.3, 0.1], [-0.1, -0.3], [0.05, 0.15]])
    try:
        for device_id in (1, 2, 3, 4):
            assert bus.activate(device_id, True)
        assert wait_for(lambda: np.allclose(bus.cycle(commands).positions[:, :2], commands,
                                            atol=3e-3), timeout=10.0)
        port.faults.corruption_rate = 0.01
        ok = 0
        n_cycles = 150
        for _ in range(n_cycles):
            result = bus.cycle(commands)
            ok += int(result.ok.sum())
            # A reading that passes validation is never garbage: the motors hold still.
            good = result.ok
            np.testing.assert_allclose(result.positions[good, :2], commands[good], atol=5e-3,
                                       err_msg=f'counters {bus.counters()}')
        port.faults.corruption_rate = 0.0
        assert port.stats.bytes_corrupted_in > 0 and port.stats.bytes_corrupted_out > 0
        # Three attempts per request: nearly every board-cycle still gets its reading.
        assert ok >= 0.9 * 4 * n_cycles, bus.counters()
        totals = {key: sum(c[key] for c in bus.counters().values())
                  for key in ('checksum_errors', 'timeouts', 'malformed', 'retries')}
        assert totals['retries'] > 0
        assert totals['checksum_errors'] + totals['timeouts'] + totals['malformed'] > 0
        # The motors still follow new commands.
        commands = -commands
        assert wait_for(lambda: np.allclose(bus.cycle(commands).positions[:, :2], commands,
                                            atol=3e-3), timeout=10.0)
    finally:
        bus.close()


def test_a_board_that_stops_answering_times_out_is_counted_and_probed_rarely(sim):
    port = sim.port()
    bus = make_bus(port, [1, 2], retries=2, reconnect_period=0.3)
    try:
        assert bus.cycle().ok.all()
        silent = port.board(2)
        with port.lock:
            port.boards.remove(silent)        # board 2 loses power on the chain
        for _ in range(3):                     # unresponsive after 3 failed requests
            result = bus.cycle()
            assert result.ok[0] and not result.ok[1]
        counters = bus.counters()[2]
        assert counters['failures'] == 3 and counters['timeouts'] == 9
        assert not bus.boards[2].responding
        # Now it is only probed once per reconnect period: the other board's cycles are fast.
        durations = [bus.cycle().duration for _ in range(5)]
        assert min(durations) < bus.config.timeout
        assert bus.boards[1].responding
        with port.lock:
            port.boards.append(silent)
        recovered = wait_for(lambda: bus.cycle().recovered, timeout=10.0)
        assert recovered == (1,)
        assert bus.cycle().ok.all()
    finally:
        bus.close()


def test_unplug_and_replug_at_the_same_path_reconnects(sim):
    port = sim.port()
    bus = make_bus(port, [1, 2], reconnect_period=0.05)
    try:
        assert bus.cycle().ok.all()
        port.unplug()
        assert wait_for(lambda: not bus.cycle().port_open, timeout=10.0)
        assert bus.disconnects == 1
        assert not bus.cycle().ok.any()
        port.replug()
        assert wait_for(lambda: bus.cycle().ok.all(), timeout=10.0)
        assert bus.reconnects == 1
        assert bus.is_open
    finally:
        bus.close()


def test_worker_holds_position_on_activation_and_reactivates_after_replug(sim):
    port = sim.port()
    bus = make_bus(port, [1], reconnect_period=0.05)
    board = port.board(1)
    with port.lock:
        # Motors parked away from zero: activation must hold them there, not jump to 0.
        board.physics.set_motor_positions(-0.3, -0.1)    # internal frame (ADV: negated)
    worker = BusWorker(bus)
    worker.start()
    try:
        assert wait_for(lambda: worker.latest() is not None and worker.latest().ok.all())
        assert worker.set_motors(True) == {}
        np.testing.assert_allclose(worker.commands()[0], [0.3, 0.1], atol=2 * QUANTUM)
        cycles = worker.cycles
        assert wait_for(lambda: worker.cycles > cycles + 10)     # held there meanwhile
        np.testing.assert_allclose(truth(port, board)[:2], [0.3, 0.1], atol=3 * QUANTUM)
        worker.set_commands([[0.5, 0.5]])
        assert wait_for(lambda: np.allclose(truth(port, board)[:2], [0.5, 0.5], atol=3e-3))
        # Unplugged, and the board loses power with the cable: it comes back with its motors
        # off and references 0 (main.c power-up); the worker must power it again at the
        # measured positions, not let it jump to 0.
        port.unplug()
        assert wait_for(lambda: not worker.latest().port_open, timeout=10.0)
        with port.lock:
            board.power_cycle()
        assert not board.motors_on
        port.replug()
        assert wait_for(lambda: worker.latest().ok.all(), timeout=10.0)
        assert wait_for(lambda: board.motors_on, timeout=10.0)
        cycles = worker.cycles
        assert wait_for(lambda: worker.cycles > cycles + 10)     # held there meanwhile
        np.testing.assert_allclose(truth(port, board)[:2], [0.5, 0.5], atol=3e-3)
        worker.set_commands([[-0.2, 0.1]])
        assert wait_for(lambda: np.allclose(truth(port, board)[:2], [-0.2, 0.1], atol=3e-3))
        assert worker.cycles > 10
    finally:
        worker.stop()
        bus.close()


def seen_by_the_worker_thread(sim, probe, **config):
    """Return what ``probe()`` gave inside the worker thread over its first cycles."""
    seen = []
    bus = make_bus(sim.port(), [1], rate=200.0, **config)
    worker = BusWorker(bus, on_cycle=lambda _: seen.append(probe()))
    worker.start()
    try:
        assert wait_for(lambda: len(seen) >= 3)
    finally:
        worker.stop()
        bus.close()
    return seen


def test_the_worker_thread_waits_with_1_us_of_timer_slack(sim):
    # Linux's default of 50 us per timed wait would delay every 2 ms cycle's start.
    pr_get_timerslack = 30
    libc = ctypes.CDLL(None)
    slack = seen_by_the_worker_thread(sim, lambda: libc.prctl(pr_get_timerslack, 0, 0, 0, 0))
    assert libc.prctl(pr_get_timerslack, 0, 0, 0, 0) == 50_000      # this thread: untouched
    assert set(slack) == {1000}


def test_the_worker_thread_alone_is_pinned_to_its_cpu_affinity(sim):
    cpu = max(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)
    seen = seen_by_the_worker_thread(sim, lambda: os.sched_getaffinity(0), cpu_affinity=[cpu])
    assert all(cpus == {cpu} for cpus in seen)
    assert os.sched_getaffinity(0) == before


def test_a_swallowing_receiver_is_resynchronised_after_one_timeout(sim):
    # A request whose LEN byte was corrupted to 100 makes every board on the bus swallow the
    # next 100 bytes (RECEIVE / UNLOAD, §1.6): without resynchronisation the next 16 pings
    # would vanish.  The bus sends its 0xFF filler after the first silent attempt.
    port = sim.port()
    bus = make_bus(port, [1, 2], timeout=0.03, retries=2)
    try:
        bus.transport.write(bytes((0x3A, 0x3A, 0x01, 100, 0x84)))
        assert bus.ping(1)
        counters = bus.counters()[1]
        assert counters['timeouts'] == 1 and counters['retries'] == 1
        assert bus.resyncs == 1
        assert bus.ping(2) and bus.counters()[2]['timeouts'] == 0
    finally:
        bus.close()


def test_set_inputs_with_ack_is_answered_by_firmware_62_only():
    # CMD_SET_INPUTS_ACK exists since firmware 6.2.0; NMMI 6.1.x boards ignore it (§2, §8.3).
    with PtyBus([[BoardConfig(device_id=1, firmware_62=True), BoardConfig(device_id=2)]]) as sim:
        port = sim.port()
        bus = make_bus(port, [1, 2], use_ack=True, retries=0)
        try:
            assert bus.activate(1, True)
            bus.set_inputs(1, 0.3, -0.3)
            assert wait_for(lambda: np.allclose(truth(port, port.board(1))[:2], [0.3, -0.3],
                                                atol=3e-3))
            result = bus.cycle(np.array([[0.1, 0.2], [np.nan, np.nan]]))
            assert result.ok.all()
            assert bus.counters()[1]['failures'] == 0
            # FW-ADV stores references negated (§3.5); they apply at the next 1 ms cycle.
            assert wait_for(lambda: np.allclose(
                np.asarray(port.board(1).internal_references()) * -RAD_PER_INTERNAL_TICK,
                [0.1, 0.2], atol=2 * RAD_PER_INTERNAL_TICK))
            with pytest.raises(DeviceTimeoutError, match='did not answer command 147'):
                bus.set_inputs(2, 0.1, 0.1)
        finally:
            bus.close()


# ------------------------------------------------- what answers after a reopen (issue 15, 4)


def test_a_foreign_device_at_the_port_path_after_an_unplug_gets_no_motor_references(sim):
    # The simulator is gone and another pty now sits behind the same path: the bus reopens
    # it and polls it, but it never answered as the configured board, so it must get no
    # SET_INPUTS (before the fix: ~80 per board ID a second).
    port = sim.port()
    bus = make_bus(port, [1, 2], reconnect_period=0.05)
    for device_id in (1, 2):
        bus.read_board_config(device_id)
    worker = BusWorker(bus)
    worker.start()
    master = slave = -1
    try:
        assert worker.set_motors(True) == {}
        assert wait_for(lambda: port.board(1).counters['set_inputs'] > 5)
        port.unplug()
        assert wait_for(lambda: not bus.is_open, timeout=10.0)
        master, slave = os.openpty()
        os.symlink(os.ttyname(slave), port.path)
        assert wait_for(lambda: bus.reconnects == 1 and bus.is_open, timeout=10.0)
        cycles = worker.cycles
        received = bytearray()
        os.set_blocking(master, False)

        def read_some():
            try:
                received.extend(os.read(master, 65536))
            except BlockingIOError:
                pass
            return worker.cycles > cycles + 50

        assert wait_for(read_some, timeout=20.0)
        read_some()
        frames = qp.FrameParser().feed(bytes(received))
        commands = {frame.command for frame in frames}
        assert qp.Command.GET_MEASUREMENTS in commands     # it is polled ...
        assert qp.Command.SET_INPUTS not in commands       # ... but never driven
        assert qp.Command.ACTIVATE not in commands
        assert not any(bus.boards[i].verified for i in (1, 2))
    finally:
        worker.stop()
        bus.close()
        for fd in (master, slave):
            if fd >= 0:
                os.close(fd)
        if os.path.islink(port.path):
            os.unlink(port.path)


def test_a_different_board_behind_the_port_after_a_replug_stays_off(sim):
    port = sim.port()
    bus = make_bus(port, [1], reconnect_period=0.05)
    bus.read_board_config(1)
    worker = BusWorker(bus)
    worker.start()
    try:
        assert worker.set_motors(True) == {}
        port.unplug()
        assert wait_for(lambda: not bus.is_open, timeout=10.0)
        # Same ID, other firmware: not the board configure read.
        stranger = QbmoveBoard(BoardConfig(device_id=1, firmware_version='QBADV v6.9.9'))
        with port.lock:
            port.boards[port.boards.index(port.board(1))] = stranger
        port.replug()
        assert wait_for(lambda: bus.boards[1].identity_error is not None, timeout=10.0)
        assert 'firmware' in bus.boards[1].identity_error
        assert 'QBADV v6.9.9' in bus.boards[1].identity_error
        cycles = worker.cycles
        assert wait_for(lambda: worker.cycles > cycles + 30, timeout=10.0)
        assert worker.latest().ok.all()                    # measured, ...
        assert stranger.counters['set_inputs'] == 0        # ... never given references
        assert not stranger.motors_on
        failures = worker.set_motors(True)
        assert failures[0].refused and 'not the board configured' in failures[0].text
        assert stranger.counters['set_inputs'] == 0 and not stranger.motors_on
    finally:
        worker.stop()
        bus.close()


def test_a_board_going_silent_is_reported_once_and_its_return_once_rate_limited(sim):
    # Issue 15: nothing was logged when a board went silent, and a flapping board logged
    # "answers again" 124 times in 13 min.
    port = sim.port()
    bus = make_bus(port, [1, 2], reconnect_period=0.05)
    for device_id in (1, 2):     # as the driver's configure does
        bus.read_board_config(device_id)
    bus.forget_recovered()
    events = []
    worker = BusWorker(bus, on_event=lambda level, text: events.append(text))
    worker.start()
    silent = port.board(2)

    def unplug_board():
        with port.lock:
            port.boards.remove(silent)
        assert wait_for(lambda: not bus.boards[2].responding, timeout=10.0)

    def replug_board():
        with port.lock:
            port.boards.append(silent)
        assert wait_for(lambda: bus.boards[2].responding, timeout=10.0)

    def reports():
        return [e for e in events if 'board 2' in e]

    try:
        assert wait_for(lambda: worker.latest() is not None and worker.latest().ok.all())
        unplug_board()
        assert wait_for(lambda: len(reports()) == 1), events
        assert 'board 2 stopped answering' in reports()[0]
        replug_board()
        assert wait_for(lambda: len(reports()) == 2)
        assert 'board 2 answers again' in reports()[1]
        # Five more flaps within REPORT_INTERVAL: none reported ...
        for _ in range(5):
            unplug_board()
            replug_board()
        cycles = worker.cycles
        assert wait_for(lambda: worker.cycles > cycles + 10)
        assert len(reports()) == 2
        # ... until the interval has passed: the next silence says how many were not.
        worker.REPORT_INTERVAL = 0.0
        worker._next_report = [0.0, 0.0]
        unplug_board()
        assert wait_for(lambda: len(reports()) == 3)
        assert '5 more times since the last report' in reports()[2]
        assert not any('board 1' in e for e in events)
    finally:
        worker.stop()
        bus.close()
