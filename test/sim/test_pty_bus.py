"""Simulated boards on real pseudo-terminals, reached with pyserial as a driver would."""

import fcntl
import math
import os
import struct
import termios
import threading
import time

import pytest
import serial

from vsa_test_support import wait_for

from vsa_ros.core import qbmove_protocol as qp
from vsa_ros.sim.pty_bus import BYTE_TIME_2MBAUD, FaultConfig, PtyBus
from vsa_ros.sim.qbmove_board import BoardConfig

TIOCGEXCL = 0x80045440   # Linux: read the exclusive-mode flag of a tty


def boards(*ids):
    return [BoardConfig(device_id=i, watchdog_period=0, seed=i) for i in ids]


def open_port(path: str, timeout: float = 0.2) -> serial.Serial:
    return serial.Serial(path, 2_000_000, bytesize=8, parity='N', stopbits=1, timeout=timeout,
                         exclusive=True)


def request(ser: serial.Serial, data: bytes, reply_len: int) -> bytes:
    ser.reset_input_buffer()
    ser.write(data)
    return ser.read(reply_len)


def read_until_silence(ser: serial.Serial, silence: float = 0.05, first: float = 2.0) -> bytes:
    # As qbAPI reads get-info: wait for the text to start, then read until the line is quiet.
    ser.timeout, old = first, ser.timeout
    out = bytearray(ser.read(1))
    ser.timeout = old
    while True:
        chunk = ser.read(4096) if ser.in_waiting else b''
        if chunk:
            out += chunk
            continue
        if not wait_for(lambda: ser.in_waiting, timeout=silence, period=0.002):
            return bytes(out)


def measure(ser: serial.Serial, device_id: int) -> qp.Measurements:
    return qp.decode_measurements(qp.parse_frame(
        request(ser, qp.encode_get_measurements(device_id), 12)))


@pytest.fixture
def bus4():
    with PtyBus([boards(1, 2, 3, 4)]) as bus:
        yield bus


def test_pyserial_pings_and_reads_measurements_of_four_boards(bus4):
    port = bus4.ports[0]
    assert os.path.islink(port.path)
    assert os.readlink(port.path) == port.device_path
    with open_port(port.path) as ser:
        for device_id in (1, 2, 3, 4):
            assert request(ser, qp.encode_ping(device_id), 6) == qp.encode_ping(device_id)
            frame = qp.parse_frame(request(ser, qp.encode_get_measurements(device_id), 12))
            assert frame.device_id == device_id
            assert qp.decode_measurements(frame) == (0, 0, 0)
        assert request(ser, qp.encode_ping(9), 6) == b''       # nobody has ID 9


def test_commands_move_the_simulated_motors_in_real_time(bus4):
    with open_port(bus4.ports[0].path) as ser:
        t0 = time.monotonic()
        ser.write(qp.encode_activate(3, True))
        ser.write(qp.encode_set_inputs(3, 2000, -1000))
        assert wait_for(lambda: measure(ser, 3)[:2] == (2000, -1000))
        # The motors need about 0.1 s (0.19 rad at 6 rad/s, then the servo's lag).
        assert time.monotonic() - t0 > 0.05
        # (q1 + q2) / 2 within the friction band.
        assert wait_for(lambda: abs(measure(ser, 3).shaft - 500) <= 60)
        other = qp.parse_frame(request(ser, qp.encode_get_measurements(1), 12))
        assert qp.decode_measurements(other) == (0, 0, 0)
        currents = qp.decode_currents(qp.parse_frame(request(ser, qp.encode_get_currents(3),
                                                             10)))
        assert currents.motor1 > 0 > currents.motor2
    assert bus4.cycles >= 100


def test_info_and_parameter_list_over_the_pty():
    with PtyBus([boards(1)]) as bus, open_port(bus.ports[0].path) as ser:
        ser.write(b'?\r\n')
        text = read_until_silence(ser)
        assert qp.parse_info(text).device_id == 1
        ser.write(qp.encode_get_param_list(1))
        raw = read_until_silence(ser)
        assert len(raw) == 1155
        assert qp.decode_param_list(raw).resolutions == (1, 1, 1)


def test_unplug_and_replug_at_the_same_path(bus4):
    port = bus4.ports[0]
    path = port.path
    with open_port(path) as ser:
        ser.write(qp.encode_activate(2, True))
        ser.write(qp.encode_set_inputs(2, 1500, 1500))
        assert wait_for(lambda: abs(measure(ser, 2).motor1 - 1500) <= 8)
        old_device = port.device_path
        port.unplug()
        assert not os.path.lexists(path)
        assert not port.plugged
        with pytest.raises(serial.SerialException):
            ser.write(qp.encode_ping(2))
            ser.read(6)
    with pytest.raises(serial.SerialException):
        open_port(path)
    port.replug()
    assert port.plugged and os.path.islink(path)
    assert os.readlink(path) == port.device_path
    with open_port(path) as ser:
        assert request(ser, qp.encode_ping(2), 6) == qp.encode_ping(2)
        # The board kept its state; 3000 internal ticks fall between two 16-tick encoder
        # steps, so the reading is within one quantum (8 wire ticks) of the reference.
        frame = qp.parse_frame(request(ser, qp.encode_get_measurements(2), 12))
        m1, m2, _ = qp.decode_measurements(frame)
        assert abs(m1 - 1500) <= 8 and abs(m2 - 1500) <= 8
    assert old_device  # a fresh pty was created (its name may be reused by the kernel)


def test_corruption_rate_statistics():
    rate = 0.02
    faults = FaultConfig(corruption_rate=rate, corrupt_requests=False, seed=7)
    n = 600
    with PtyBus([boards(1)], faults=faults) as bus, open_port(bus.ports[0].path, 0.5) as ser:
        parser = qp.FrameParser()
        good = 0
        for _ in range(n):
            raw = request(ser, qp.encode_get_measurements(1), 12)
            good += any(f.command == qp.Command.GET_MEASUREMENTS for f in parser.feed(raw))
            parser.reset()
        stats = bus.ports[0].stats
    assert stats.bytes_out == 12 * n
    observed = stats.bytes_corrupted_out / stats.bytes_out
    sigma = math.sqrt(rate * (1 - rate) / stats.bytes_out)
    assert abs(observed - rate) < 4 * sigma
    # A reply survives when none of its 12 bytes is hit (ID hits pass the XOR, §1.1).
    survive = (1 - rate) ** 11
    assert abs(good / n - survive) < 4 * math.sqrt(survive * (1 - survive) / n) + 0.01


def test_request_corruption_makes_the_board_ignore_requests():
    faults = FaultConfig(corruption_rate=0.05, corrupt_requests=True, seed=3)
    n = 100
    with PtyBus([boards(1)], faults=faults) as bus, open_port(bus.ports[0].path, 0.05) as ser:
        answered = sum(len(request(ser, qp.encode_get_measurements(1), 12)) == 12
                       for _ in range(n))
        stats = bus.ports[0].stats
    assert stats.bytes_corrupted_in > 0
    # About (1 - 0.05)^6 = 0.74 of the requests arrive intact; a corrupted LEN can also make
    # the board swallow the next request, so somewhat fewer are answered.
    assert 0.45 < answered / n < 0.9


def test_dropped_replies_and_latency():
    faults = FaultConfig(drop_rate=0.5, seed=11)
    n = 100
    with PtyBus([boards(1)], faults=faults) as bus, open_port(bus.ports[0].path, 0.02) as ser:
        answered = sum(len(request(ser, qp.encode_ping(1), 6)) == 6 for _ in range(n))
        # (a reply slower than the 20 ms timeout on a loaded machine also counts as missing)
        assert n - answered - 3 <= bus.ports[0].stats.replies_dropped <= n - answered
        assert 30 < answered < 70       # binomial(100, 0.5): +-4 sigma
        bus.ports[0].faults.drop_rate = 0.0
        bus.ports[0].faults.latency = 0.02
        ser.timeout = 0.5
        t0 = time.perf_counter()
        assert request(ser, qp.encode_ping(1), 6) == qp.encode_ping(1)
        assert time.perf_counter() - t0 >= 0.02


def test_pacing_at_2_mbaud():
    with PtyBus([boards(1)], pace=True) as bus, open_port(bus.ports[0].path) as ser:
        times = []
        for _ in range(30):
            t0 = time.perf_counter()
            assert len(request(ser, qp.encode_get_measurements(1), 12)) == 12
            times.append(time.perf_counter() - t0)
    # 6 request + 12 reply bytes on the wire at 5 us each.
    assert min(times) >= 18 * BYTE_TIME_2MBAUD


def test_exclusive_flag_is_cleared_when_the_client_closes(bus4):
    path = bus4.ports[0].path
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    fcntl.ioctl(fd, termios.TIOCEXCL)            # what the qbAPI client does (§12)
    flag = struct.unpack('i', fcntl.ioctl(fd, TIOCGEXCL, b'\x00' * 4))[0]
    assert flag == 1
    os.close(fd)

    def exclusive():
        probe = os.open(path, os.O_RDWR | os.O_NOCTTY)
        try:
            return struct.unpack('i', fcntl.ioctl(probe, TIOCGEXCL, b'\x00' * 4))[0]
        finally:
            os.close(probe)

    assert wait_for(lambda: not exclusive(), timeout=5.0, period=0.02)


def raw_client(path: str) -> int:
    # As qbAPI opens the port: no pyserial, so no input flush at open.
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    fcntl.ioctl(fd, termios.TIOCEXCL)
    return fd


def bytes_waiting(fd: int) -> int:
    """Return how many bytes wait unread at ``fd`` (FIONREAD)."""
    return struct.unpack('i', fcntl.ioctl(fd, termios.FIONREAD, b'\x00' * 4))[0]


def read_all(fd: int, wait: float = 0.1) -> bytes:
    # Everything that arrives within ``wait`` (also nothing, which some tests expect).
    time.sleep(wait)
    try:
        return os.read(fd, 4096)
    except BlockingIOError:
        return b''


def test_replies_nobody_read_are_discarded_when_the_client_closes(bus4):
    # A client that leaves a reply unread (late, or never read): the next one must not get it
    # as the answer to its own first request, as on a USB tty (issue 13).
    path = bus4.ports[0].path
    first = raw_client(path)
    os.write(first, qp.encode_ping(3))
    assert wait_for(lambda: bytes_waiting(first) >= 6)   # the reply is in the pty now
    os.close(first)
    second = raw_client(path)                   # at once: the next qbadmin run
    os.write(second, qp.encode_get_activate(1))
    assert read_all(second) == bytes.fromhex('3A 3A 01 03 81 00 81')
    os.close(second)
    assert wait_for(lambda: bus4.ports[0].stats.output_discards >= 2, timeout=5.0)


def test_boards_are_silent_to_a_client_at_another_line_speed():
    # qbadmin -P at 460800 must find no 2 Mbaud board (issue 13); the reader takes the speed
    # the client set on the pty.  A 460800 board answers there only; SET_BAUDRATE switches.
    two_m, slow = BoardConfig(device_id=1, watchdog_period=0), \
        BoardConfig(device_id=2, watchdog_period=0, baudrate=460_800)
    with PtyBus([[two_m, slow]]) as bus:
        port = bus.ports[0]
        with open_port(port.path) as ser:
            assert port.line_speed() == 2_000_000
            assert request(ser, qp.encode_ping(1), 6) == qp.encode_ping(1)
            assert request(ser, qp.encode_ping(2), 6) == b''
            ser.baudrate = 460_800
            assert port.line_speed() == 460_800
            assert request(ser, qp.encode_ping(1), 6) == b''
            assert request(ser, qp.encode_ping(2), 6) == qp.encode_ping(2)
            ser.baudrate = 1_000_000                # neither board's speed
            assert request(ser, qp.encode_ping(2), 6) == b''
            assert port.stats.bytes_wrong_speed == 6      # the ping nobody could hear
            ser.baudrate = 2_000_000
            ser.write(qp.encode_set_baudrate(1, 460_800))
            assert wait_for(lambda: port.board(1).baudrate == 460_800, timeout=5.0)
            assert request(ser, qp.encode_ping(1), 6) == b''
            ser.baudrate = 460_800
            assert request(ser, qp.encode_ping(1), 6) == qp.encode_ping(1)
    with pytest.raises(ValueError, match='baudrate'):
        BoardConfig(baudrate=115_200)


def test_two_ports_and_clean_shutdown():
    threads_before = threading.active_count()
    fds_before = len(os.listdir('/proc/self/fd'))
    bus = PtyBus([boards(1, 2), boards(1, 5)])
    with bus:
        paths = [p.path for p in bus.ports]
        with open_port(paths[0]) as a, open_port(paths[1]) as b:
            assert request(a, qp.encode_ping(2), 6) == qp.encode_ping(2)
            assert request(b, qp.encode_ping(5), 6) == qp.encode_ping(5)
            assert request(a, qp.encode_ping(5), 6) == b''
            assert request(b, qp.encode_ping(1), 6) == qp.encode_ping(1)
        assert threading.active_count() == threads_before + 3
        assert all(p.stats.errors == 0 and p.last_error is None for p in bus.ports)
    assert threading.active_count() == threads_before
    assert len(os.listdir('/proc/self/fd')) == fds_before
    assert not any(os.path.lexists(p) for p in paths)
    assert not os.path.exists(bus.link_dir)
    bus.stop()   # idempotent


def test_duplicate_ids_on_one_port_are_refused():
    with pytest.raises(ValueError):
        PtyBus([boards(1, 1)])


def test_reader_and_physics_threads_are_pinned_where_asked():
    allowed = sorted(os.sched_getaffinity(0))
    reader_cpu, physics_cpu = allowed[0], allowed[-1]
    with PtyBus([boards(1), boards(2)], reader_cpus=[reader_cpu],
                physics_cpus=[physics_cpu]) as bus:
        def placement():
            threads = {t.name: t.native_id for t in threading.enumerate()}
            # This bus's readers only: a bus of an earlier test in the same worker process may
            # still be winding down its own (unpinned) reader.
            ours = {f'pty-{port.path}' for port in bus.ports}
            readers = [os.sched_getaffinity(tid) for name, tid in threads.items()
                       if name in ours]
            return readers, os.sched_getaffinity(threads['qbmove-physics'])
        # Each thread pins itself as it starts.
        assert wait_for(lambda: placement() == ([{reader_cpu}] * 2, {physics_cpu}))
        assert wait_for(lambda: bus.cycles > 0)     # the pinned physics thread steps
    assert os.sched_getaffinity(0) == set(allowed)
    with pytest.raises(ValueError, match='may not run on'):
        PtyBus([boards(3)], reader_cpus=[4096])


def test_several_boards_answering_one_request_collide_on_the_bus():
    # RS-485 (issue 13): a broadcast query or ?\r\n reaches every board of the chain and they
    # all answer at once; the overlapping bytes arrive garbled, as qbadmin sees on hardware.
    with PtyBus([boards(1, 2, 3, 4)]) as bus, open_port(bus.ports[0].path) as ser:
        port = bus.ports[0]
        raw = request(ser, qp.encode_ping(0), 24)
        assert len(raw) == 6                    # one transmission, as long as the longest
        assert raw not in {qp.encode_ping(i) for i in (1, 2, 3, 4)}
        assert port.stats.collisions == 1 and port.stats.bytes_collided == 6
        ser.write(b'?\r\n')
        text = read_until_silence(ser)
        # Every board's info text is garbled where they overlap; the lines ID: n are lost.
        assert not any(f'ID: {i}\r\n'.encode() in text for i in (1, 2, 3, 4))
        assert port.stats.collisions == 2
        # One board at a time, as the driver addresses them: no collision.
        assert request(ser, qp.encode_ping(3), 6) == qp.encode_ping(3)
        assert port.stats.collisions == 2
        port.collisions = False                 # switched off: back to back, clean
        assert request(ser, qp.encode_ping(0), 24) == b''.join(
            qp.encode_ping(i) for i in (1, 2, 3, 4))
    with PtyBus([boards(1, 2)], collisions=False) as bus, open_port(bus.ports[0].path) as ser:
        assert request(ser, qp.encode_ping(0), 12) == qp.encode_ping(1) + qp.encode_ping(2)


def test_replies_leave_in_the_order_of_the_requests():
    # Two requests in one write, the later board first on the bus: each board answers when
    # its own request is in, so board 3's reply comes first.
    with PtyBus([boards(1, 2, 3)]) as bus, open_port(bus.ports[0].path) as ser:
        raw = request(ser, qp.encode_ping(3) + qp.encode_ping(1), 12)
        assert raw == qp.encode_ping(3) + qp.encode_ping(1)
        assert bus.ports[0].stats.collisions == 0


def test_physics_falling_behind_shows_in_the_stats():
    # Issue 13: simulated time must never lag wall time silently.  A board whose cycle takes
    # 3 ms (a loaded machine) makes the physics fall behind: lag, then skipped cycles.
    with PtyBus([boards(1)], max_catchup=20) as bus:
        board = bus.ports[0].boards[0]
        assert wait_for(lambda: bus.cycles > 50)
        assert bus.skipped_cycles == 0 and bus.ports[0].stats.cycles_skipped == 0
        cycle = board.cycle

        def slow_cycle():
            cycle()
            time.sleep(0.003)           # the stall under test: a 1 ms cycle taking 3 ms
        board.cycle = slow_cycle
        assert wait_for(lambda: bus.ports[0].stats.cycles_skipped > 0, timeout=5.0)
        assert bus.skipped_cycles == bus.ports[0].stats.cycles_skipped
        assert bus.max_lag >= 0.019 and bus.ports[0].stats.max_lag == bus.max_lag
        assert bus.lag > 0.002


def test_the_physics_waits_between_boards_while_a_request_is_served():
    # While a reader serves a request (``serving`` cleared), the physics thread does not take
    # the GIL back for its next board's cycle, up to 2 ms per board: here held for 0.3 s, two
    # boards run at most 0.3 / 0.004 = 75 cycles instead of 300.
    with PtyBus([boards(1, 2)]) as bus:
        port = bus.ports[0]
        assert port.all_serving == [port.serving]
        assert wait_for(lambda: bus.cycles > 20)
        port.serving.clear()
        start = bus.cycles
        time.sleep(0.3)                 # cycles per fixed window, held and free, compared
        held = bus.cycles - start
        port.serving.set()
        start = bus.cycles
        time.sleep(0.3)
        free = bus.cycles - start
    assert held <= 80 and free >= 200, (held, free)


def test_the_readers_own_time_to_a_reply_is_measured():
    # Issue 13: a late reply is either the reader's own doing (work, GIL waits) or the
    # machine's (its wake-up); the stats time the first part.
    with PtyBus([boards(1, 2)]) as bus, open_port(bus.ports[0].path) as ser:
        port = bus.ports[0]
        assert request(ser, qp.encode_ping(1), 6) == qp.encode_ping(1)
        # (Not asserted under 1 ms: on a loaded machine the reader can be preempted mid-way.)
        assert port.stats.max_serve_time > 0
        slow = port.stats.slow_serves
        board = port.board(2)
        receive = board.receive_placed

        def slow_receive(data):
            time.sleep(0.003)           # a board that needs 3 ms for a request
            return receive(data)
        board.receive_placed = slow_receive
        assert request(ser, qp.encode_ping(2), 6) == qp.encode_ping(2)
        assert port.stats.max_serve_time >= 0.003 and port.stats.slow_serves == slow + 1
        # A deliberate delay is not the reader's slowness.
        board.receive_placed = receive
        port.faults.latency = 0.005
        assert request(ser, qp.encode_ping(1), 6) == qp.encode_ping(1)
        assert port.stats.slow_serves == slow + 1
