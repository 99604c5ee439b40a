"""
Driver cycle rate: four simulated boards on one bus at wire-paced 2 Mbaud.

The full cycle of the driver (``BusWorker`` running ``QbmoveBus.cycle``): positions (CMD 132)
and currents (CMD 133) of every board, or CMD 134 with ``--mode combined``, then SET_INPUTS to
every board in one write.  Target (issue 2): >= 500 Hz with < 0.5 % missed cycles over 60 s.

Prints the achieved rate, missed and incomplete cycles, the cycle latency percentiles, the
wire-time floor of one cycle, and the CPU used by each thread (driver loop, pty reader, 1 kHz
physics) from /proc, so that a shortfall can be traced to the driver or to the simulator that
shares the machine.

The simulated boards run in a child process by default, as real boards are outside the driver's
process: in the same process the simulator's Python threads (1 kHz physics of four boards, the
paced pty reader) compete with the driver for the GIL, whose switch interval (5 ms) then shows
up in the driver's latency.  ``--in-process`` measures that case too.

``--node`` runs the same cycle as a user does: the ``qbmove_driver`` lifecycle node with its
executor, publishing ``joint_states`` over DDS to a subscriber in another process that
also sends ``motor_commands`` at 100 Hz.  It prints the node's loop figures and the message rate
and gaps the subscriber saw.

``--pin CPU`` places the driver's bus thread and the simulator's pty reader on one CPU.  Every
round trip wakes the simulator and then the driver; on this kind of virtual machine a wake-up
on another, idle CPU costs about 35 us more (a bare pty echo between two processes: 61 us
unpinned, 25 us on one CPU), eight times a cycle: a cost of simulating the boards on the host
that real boards do not have.

Usage: ``.venv/bin/python bench/driver_rate.py [--duration 60] [--rate 500] [--mode both]
[--in-process] [--node] [--pin CPU]``
"""

import argparse
import math
import multiprocessing
import os
from pathlib import Path
import select
import sys
import threading
import time

import numpy as np

# The working tree, not an installed copy (the spawned simulator inherits sys.path).
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vsa_ros.core import qbmove_protocol as qp  # noqa: E402
from vsa_ros.io.bus_worker import BusWorker  # noqa: E402
from vsa_ros.io.driver_config import DriverConfig  # noqa: E402
from vsa_ros.io.qbmove_bus import QbmoveBus  # noqa: E402
from vsa_ros.sim.pty_bus import BYTE_TIME_2MBAUD, PtyBus  # noqa: E402
from vsa_ros.sim.qbmove_board import BoardConfig  # noqa: E402

CLOCK_TICKS = os.sysconf('SC_CLK_TCK')


def thread_cpu_seconds():
    """Return {thread name: CPU seconds} of this process's threads (Linux /proc)."""
    names = {t.native_id: t.name for t in threading.enumerate()}
    cpu = {}
    for tid in os.listdir('/proc/self/task'):
        try:
            with open(f'/proc/self/task/{tid}/stat') as stat:
                fields = stat.read().rsplit(')', 1)[1].split()
        except OSError:
            continue
        seconds = (int(fields[11]) + int(fields[12])) / CLOCK_TICKS   # utime + stime
        name = names.get(int(tid), f'native-{tid}')
        cpu[name] = cpu.get(name, 0.0) + seconds
    return cpu


def wire_floor(n_boards, combined):
    """Return the bus time one cycle occupies at 2 Mbaud [s] (frame sizes of §2)."""
    set_inputs = 10 * n_boards
    if combined:
        per_board = 6 + 16
    else:
        per_board = (6 + 12) + (6 + 10)
    return (set_inputs + per_board * n_boards) * BYTE_TIME_2MBAUD


def sim_placement(pin):
    """Return PtyBus keyword arguments for ``--pin``: reader on ``pin``, physics elsewhere."""
    if pin is None:
        return {}
    others = sorted(os.sched_getaffinity(0) - {pin})
    return {'reader_cpus': (pin,), 'physics_cpus': tuple(others)}


class InProcessSim:
    """The simulated boards in this process (threads)."""

    def __init__(self, n_boards, pace, pin=None):
        configs = [BoardConfig(device_id=i, seed=i) for i in range(1, n_boards + 1)]
        self.sim = PtyBus([configs], pace=pace, **sim_placement(pin)).start()
        self.path = self.sim.port().path
        self._cpu0 = {}
        self._skipped0 = 0

    def mark(self):
        self._cpu0 = thread_cpu_seconds()
        self._skipped0 = self.sim.skipped_cycles

    def report(self):
        cpu = thread_cpu_seconds()
        sim_cpu = {name: cpu[name] - self._cpu0.get(name, 0.0) for name in cpu
                   if name.startswith(('pty-', 'qbmove-physics'))}
        return self.sim.skipped_cycles - self._skipped0, sim_cpu

    def close(self):
        self.sim.stop()


def _sim_process(n_boards, pace, conn, switch_interval, pin):
    if switch_interval:
        # The pty reader must not wait for the physics thread's GIL time slice (5 ms default).
        sys.setswitchinterval(switch_interval)
    configs = [BoardConfig(device_id=i, seed=i) for i in range(1, n_boards + 1)]
    with PtyBus([configs], pace=pace, **sim_placement(pin)) as sim:
        conn.send(sim.port().path)
        cpu0, skipped0 = {}, 0
        while True:
            message = conn.recv()
            if message == 'mark':
                cpu0, skipped0 = thread_cpu_seconds(), sim.skipped_cycles
                conn.send(None)
            elif message == 'report':
                cpu = thread_cpu_seconds()
                conn.send((sim.skipped_cycles - skipped0,
                           {f'sim:{name}': cpu[name] - cpu0.get(name, 0.0) for name in cpu}))
            else:
                break


class ChildProcessSim:
    """The simulated boards in a child process, like boards outside the driver's process."""

    def __init__(self, n_boards, pace, switch_interval=0.0, pin=None):
        context = multiprocessing.get_context('spawn')
        self._conn, child = context.Pipe()
        self._process = context.Process(target=_sim_process,
                                        args=(n_boards, pace, child, switch_interval, pin),
                                        daemon=True)
        self._process.start()
        self.path = self._conn.recv()

    def mark(self):
        self._conn.send('mark')
        self._conn.recv()

    def report(self):
        self._conn.send('report')
        return self._conn.recv()

    def close(self):
        self._conn.send('stop')
        self._process.join(timeout=10)


def raw_round_trips(transport, requests, reply_lens, samples=1000):
    """
    Return the median round trip [s] of each request with bare os.write/select/os.read.

    The baseline of this run: what one request/reply costs with no driver logic at all (the
    simulator's wake-ups, its pacing and the pty), to compare the driver's cycle against.
    """
    fd = transport._fd
    medians = []
    for request, reply_len in zip(requests, reply_lens):
        times = []
        for _ in range(samples):
            start = time.perf_counter()
            os.write(fd, request)
            data = b''
            while len(data) < reply_len:
                select.select([fd], [], [], 0.05)
                data += os.read(fd, 64)
            times.append(time.perf_counter() - start)
        medians.append(float(np.median(times)))
    return medians


def run(mode, duration, rate, n_boards, timeout, pace, in_process, switch_interval=0.0,
        pin=None):
    combined = mode == 'combined'
    ids = list(range(1, n_boards + 1))
    if in_process:
        sim = InProcessSim(n_boards, pace, pin)
    else:
        sim = ChildProcessSim(n_boards, pace, switch_interval, pin)
    try:
        bus = QbmoveBus(DriverConfig(port=sim.path, device_ids=tuple(ids), rate=rate,
                                     timeout=timeout, combined_read=combined,
                                     cpu_affinity=() if pin is None else (pin,)))
        bus.open()
        for device_id in ids:
            if not bus.activate(device_id, True):
                raise SystemExit(f'board {device_id} did not activate')
        # The baseline runs where the bus thread will run.
        placement = os.sched_getaffinity(0)
        if pin is not None:
            os.sched_setaffinity(0, {pin})
        if combined:
            raw = raw_round_trips(bus.transport, [qp.encode_get_curr_and_meas(1)], [16])
            raw_floor = n_boards * raw[0]
        else:
            raw = raw_round_trips(bus.transport, [qp.encode_get_measurements(1),
                                                  qp.encode_get_currents(1)], [12, 10])
            raw_floor = n_boards * (raw[0] + raw[1])
        os.sched_setaffinity(0, placement)
        # The SET_INPUTS leave after the reads and nothing waits for them: not in this floor.
        durations = []
        oks = []

        def on_cycle(result):
            durations.append(result.duration)
            oks.append(bool(result.ok.all()))

        worker = BusWorker(bus, on_cycle=on_cycle)
        assert worker.set_motors(True) == {}
        # A slow sine on every motor, so SET_INPUTS carries changing references.
        worker.start()
        time.sleep(1.0)                     # warm-up, not counted
        durations.clear()
        oks.clear()
        cycles0, missed0, incomplete0 = worker.cycles, worker.missed, worker.incomplete
        sim.mark()
        cpu0 = thread_cpu_seconds()
        t0 = time.monotonic()
        end = t0 + duration
        while True:
            now = time.monotonic()
            if now >= end:
                break
            phase = 2 * np.pi * 0.5 * (now - t0)
            worker.set_commands(np.full((n_boards, 2), 0.3 * np.sin(phase)))
            time.sleep(min(0.02, end - now))
        elapsed = time.monotonic() - t0
        cpu1 = thread_cpu_seconds()
        cycles = worker.cycles - cycles0
        missed = worker.missed - missed0
        incomplete = worker.incomplete - incomplete0
        skipped, sim_cpu = sim.report()
        worker.stop()
        counters = bus.counters()
        bus.close()
    finally:
        sim.close()
    driver_cpu = {name: cpu1[name] - cpu0.get(name, 0.0) for name in cpu1}
    if in_process:
        driver_cpu = {k: v for k, v in driver_cpu.items() if k not in sim_cpu}
    cpu = {**{f'driver:{k}': v for k, v in driver_cpu.items()}, **sim_cpu}
    slots = cycles + missed
    lat = np.array(durations) * 1e3
    where = 'same process' if in_process else 'child process'
    placement = ('threads not pinned' if pin is None else
                 f'bus thread and sim reader pinned to CPU {pin}, sim physics elsewhere')
    print(f'\n== mode {mode}: {n_boards} boards, target {rate:g} Hz, {elapsed:.1f} s, '
          f'pace {"2 Mbaud" if pace else "off"}, timeout {timeout * 1e3:g} ms, sim in {where}, '
          f'{placement}')
    print(f'achieved rate      {slots / elapsed:8.1f} Hz schedule, {cycles / elapsed:.1f} Hz '
          f'completed ({cycles} cycles; a missed slot is skipped, not caught up)')
    print(f'missed cycles      {100.0 * missed / max(slots, 1):8.3f} % ({missed} of {slots} '
          'slots overran)')
    print(f'incomplete cycles  {100.0 * incomplete / max(cycles, 1):8.3f} % '
          '(a board gave no reading)')
    if lat.size:
        p50, p90, p99 = np.percentile(lat, [50, 90, 99])
        print(f'cycle latency ms   p50 {p50:.3f}  p90 {p90:.3f}  p99 {p99:.3f}  '
              f'max {lat.max():.3f}')
    print(f'wire floor         {wire_floor(n_boards, combined) * 1e3:8.3f} ms of bus per cycle '
          f'({10 * n_boards * BYTE_TIME_2MBAUD * 1e3:.3f} of it SET_INPUTS, sent last and not '
          'waited for)')
    print(f'raw request floor  {raw_floor * 1e3:8.3f} ms per cycle (median bare round trips '
          f'{", ".join(f"{r * 1e6:.0f}" for r in raw)} us, no driver code; baseline)')
    totals = {k: sum(c[k] for c in counters.values()) for k in next(iter(counters.values()))}
    print(f'bus errors         timeouts {totals["timeouts"]}, checksum '
          f'{totals["checksum_errors"]}, malformed {totals["malformed"]}, retries '
          f'{totals["retries"]}, failures {totals["failures"]}')
    print(f'sim physics        {skipped} 1 ms cycles skipped (physics thread behind)')
    print('thread CPU         ' + ', '.join(
        f'{name} {100.0 * seconds / elapsed:.0f} %' for name, seconds in sorted(cpu.items())
        if seconds > 0.005 * elapsed))
    load = os.getloadavg()
    print(f'machine load       {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} '
          f'({os.cpu_count()} CPUs)')
    # Issue 2: the loop keeps its >= 500 Hz schedule and fewer than 0.5 % of its slots are
    # missed; completed cycles per second are then >= 99.5 % of the schedule by construction.
    ok_rate = slots / elapsed >= 0.999 * rate
    ok_missed = missed / max(slots, 1) < 0.005
    print(f'target             {"MET" if ok_rate and ok_missed else "NOT MET"} '
          f'(schedule >= {rate:g} Hz: {ok_rate}, < 0.5 % missed: {ok_missed})')


def _subscriber_process(conn, n_boards, domain_id):
    # A user's controller: counts joint_states, sends motor_commands at 100 Hz (slow sine).
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    rclpy.init(domain_id=domain_id)
    node = rclpy.create_node('driver_rate_client')
    arrivals = []
    recording = [False]

    def on_state(msg):
        if recording[0]:
            arrivals.append(time.monotonic())

    node.create_subscription(JointState, 'joint_states', on_state, 100)
    commands = node.create_publisher(JointState, 'motor_commands', 10)
    names = [f'qbmove{i}_motor{m}' for i in range(1, n_boards + 1) for m in (1, 2)]
    t0 = time.monotonic()

    def send():
        value = 0.3 * math.sin(2 * math.pi * 0.5 * (time.monotonic() - t0))
        commands.publish(JointState(name=names, position=[value] * len(names)))

    node.create_timer(0.01, send)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    conn.send('ready')
    while True:
        executor.spin_once(timeout_sec=0.01)
        if conn.poll():
            message = conn.recv()
            if message == 'mark':
                arrivals.clear()
                recording[0] = True
                conn.send(None)
            elif message == 'report':
                recording[0] = False
                conn.send(list(arrivals))
            else:
                break
    node.destroy_node()
    rclpy.shutdown()


def run_node(mode, duration, rate, n_boards, timeout, pace, pin=None):
    """Measure the qbmove_driver node (its executor publishing over DDS) instead of the loop."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    from vsa_ros.nodes.qbmove_driver_node import QbmoveDriverNode

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    domain_id = int(os.environ.get('ROS_DOMAIN_ID', '73'))
    sim = ChildProcessSim(n_boards, pace, pin=pin)
    context = multiprocessing.get_context('spawn')
    conn, child = context.Pipe()
    client = context.Process(target=_subscriber_process, args=(child, n_boards, domain_id),
                             daemon=True)
    client.start()
    assert conn.recv() == 'ready'
    rclpy.init(domain_id=domain_id)
    executor = SingleThreadedExecutor()         # as the qbmove_driver executable
    params = {'port': sim.path, 'device_ids': list(range(1, n_boards + 1)), 'rate': rate,
              'timeout': timeout, 'combined_read': mode == 'combined'}
    if pin is not None:
        params['cpu_affinity'] = [pin]
    node = QbmoveDriverNode(parameter_overrides=[Parameter(k, value=v)
                                                 for k, v in params.items()])
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise SystemExit('qbmove_driver did not configure')
        if node.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise SystemExit('qbmove_driver did not activate')
        worker = node.worker
        time.sleep(2.0)                     # discovery and warm-up, not counted
        conn.send('mark')
        conn.recv()
        cycles0, missed0, accepted0 = worker.cycles, worker.missed, node.commands_accepted
        counters0 = node.bus.counters()
        cpu0 = thread_cpu_seconds()
        t0 = time.monotonic()
        time.sleep(duration)
        elapsed = time.monotonic() - t0
        cpu1 = thread_cpu_seconds()
        counters1 = node.bus.counters()
        cycles, missed = worker.cycles - cycles0, worker.missed - missed0
        accepted = node.commands_accepted - accepted0
        conn.send('report')
        arrivals = np.asarray(conn.recv())
        node.trigger_deactivate()
        node.trigger_cleanup()
    finally:
        conn.send('stop')
        client.join(timeout=10)
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.shutdown()
        sim.close()
    slots = cycles + missed
    print(f'\n== node qbmove_driver, mode {mode}: {n_boards} boards, rate {rate:g} Hz, '
          f'{elapsed:.1f} s, pace {"2 Mbaud" if pace else "off"}, sim and client in child '
          f'processes, {"not pinned" if pin is None else f"cpu_affinity [{pin}]"}')
    print(f'bus loop           {cycles / elapsed:8.1f} Hz completed, '
          f'{100.0 * missed / max(slots, 1):.3f} % of {slots} slots missed')
    print(f'joint_states seen  {arrivals.size / elapsed:8.1f} Hz by the subscriber '
          f'({arrivals.size} messages)')
    if arrivals.size > 2:
        gaps = np.diff(arrivals) * 1e3
        p50, p99 = np.percentile(gaps, [50, 99])
        print(f'message gaps ms    p50 {p50:.3f}  p99 {p99:.3f}  max {gaps.max():.3f}')
    print(f'motor_commands     {accepted / elapsed:8.1f} Hz accepted')
    totals = {k: sum(c[k] - counters0[i][k] for i, c in counters1.items())
              for k in ('requests', 'timeouts', 'retries', 'failures')}
    print('bus                ' + ', '.join(f'{k} {v}' for k, v in totals.items()))
    print('thread CPU         ' + ', '.join(
        f'{name} {100.0 * (cpu1[name] - cpu0.get(name, 0.0)) / elapsed:.0f} %'
        for name in sorted(cpu1) if cpu1[name] - cpu0.get(name, 0.0) > 0.005 * elapsed))
    ok = slots / elapsed >= 0.999 * rate and missed / max(slots, 1) < 0.005
    print(f'target             {"MET" if ok else "NOT MET"} (schedule >= {rate:g} Hz, '
          '< 0.5 % missed)')


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=60.0, help='seconds per mode')
    parser.add_argument('--rate', type=float, default=500.0, help='target cycle rate [Hz]')
    parser.add_argument('--boards', type=int, default=4)
    parser.add_argument('--timeout', type=float, default=0.01, help='reply timeout [s]')
    parser.add_argument('--mode', choices=('separate', 'combined', 'both'), default='both',
                        help='separate: CMD 132 + 133 (default of the driver); combined: 134')
    parser.add_argument('--no-pace', action='store_true', help='do not pace at 2 Mbaud')
    parser.add_argument('--in-process', action='store_true',
                        help='run the simulated boards in this process (shares the GIL)')
    parser.add_argument('--sim-switch-interval', type=float, default=0.0,
                        help='sys.setswitchinterval of the simulator process [s] (0: default)')
    parser.add_argument('--node', action='store_true',
                        help='measure the qbmove_driver node over DDS instead of the bare loop')
    parser.add_argument('--pin', type=int, default=None, metavar='CPU',
                        help="pin the driver's bus thread and the simulator's pty reader to CPU "
                             '(the physics thread to the others): the simulated boards then cost '
                             'no cross-CPU wake-ups, as real boards cost none')
    args = parser.parse_args()
    if args.pin is not None and args.pin not in os.sched_getaffinity(0):
        parser.error(f'--pin {args.pin}: allowed CPUs are {sorted(os.sched_getaffinity(0))}')
    modes = ('separate', 'combined') if args.mode == 'both' else (args.mode,)
    for mode in modes:
        if args.node:
            run_node(mode, args.duration, args.rate, args.boards, args.timeout, not args.no_pace,
                     args.pin)
            continue
        run(mode, args.duration, args.rate, args.boards, args.timeout, not args.no_pace,
            args.in_process, args.sim_switch_interval, args.pin)


if __name__ == '__main__':
    main()
