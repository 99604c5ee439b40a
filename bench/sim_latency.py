"""
Reply latency of the simulated boards, as qbAPI sees it, against a minimal pty responder.

Issue 13: a framed reply must begin within qbAPI's 4 ms (qbmove-protocol.md §12); the target is
1 ms at the 99th percentile from the request's last byte, with four boards at maximum
co-contraction (motor references +-15000 wire ticks, +-2.876 rad, the clamp of
``qbadmin -s 20000,-20000``), on an idle machine and with one CPU hog per core.

Both peers run in child processes (test/support/sim_process.py), as vsa_sim runs apart from its
clients: the simulator (``PtyBus``, four boards on one pty) and a minimal responder that only
finds GET_MEASUREMENTS frames and writes a canned reply, the best a Python pty peer can do on
this machine.  The client is test/support/qbapi_client.py (drain, write, busy-poll FIONREAD for
4 ms for the header, then for the rest).  The requests (GET_MEASUREMENTS to IDs 1..4 in turn)
go to the peers in alternating blocks of 20: the machine is shared, and a burst of other work
lasting a few hundred requests (a compile, another agent's tests) would otherwise land on one
peer's block only.

Printed per load and peer: latency percentiles from the end of the write to the 4 header bytes
[ms], replies late (not complete within 4 + 4 ms) or bad (a late reply read as the next one's),
and for the simulator the cycles its physics skipped and its largest lag behind wall time,
and how often its reader's own time from reading a request to writing its reply exceeded 1 ms
(``PortStats.slow_serves``; the longest so far): a late reply with a quick serve was late
before the reader ran (the machine's scheduling); per load the 1-minute load average before and
after (other users of the machine).

Usage: ``.venv/bin/python bench/sim_latency.py [--requests 10000] [--loads idle,hogs]``
"""

import argparse
import contextlib
import multiprocessing
import os
from pathlib import Path
import sys
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# The working tree, not an installed copy (the spawned peers inherit sys.path).
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'test' / 'support'))

from qbapi_client import QbApiClient  # noqa: E402
from sim_process import bus_process, minimal_responder  # noqa: E402

BLOCK = 20
PERCENTILES = (50, 90, 99, 99.9, 100)


def hog() -> None:
    """Spin forever (one CPU's worth of load)."""
    while True:
        pass


def co_contract(path: str) -> None:
    """Activate boards 1..4 and drive their motors to +-15000 wire ticks (+-2.876 rad)."""
    with QbApiClient(path) as client:
        for device_id in (1, 2, 3, 4):
            for _ in range(3):
                if client.activate(device_id, True) == 0x03:
                    break
            client.set_inputs(device_id, 15000, -15000)
    time.sleep(1.0)     # 2.9 rad at 6 rad/s


def run_load(paths: dict[str, str], requests: int) -> dict[str, dict[str, object]]:
    """Send ``requests`` GET_MEASUREMENTS to each peer, alternating blocks; return figures."""
    clients = {name: QbApiClient(path) for name, path in paths.items()}
    try:
        sent = 0
        while sent < requests:
            block = min(BLOCK, requests - sent)
            for client in clients.values():
                for k in range(block):
                    client.get_measurements(1 + (sent + k) % 4)
            sent += block
        return {name: {'latencies': np.array(c.latencies) * 1e3, 'late': c.late,
                       'bad': c.bad, 'requests': c.requests} for name, c in clients.items()}
    finally:
        for client in clients.values():
            client.close()


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--requests', type=int, default=10_000,
                        help='requests per peer and load (default 10000)')
    parser.add_argument('--loads', default='idle,hogs',
                        help='comma-separated: idle, hogs (one CPU hog per core)')
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    print(f'{cores} cores; load average before: {os.getloadavg()[0]:.2f}; '
          f'{args.requests} requests per peer and load')
    context = multiprocessing.get_context('spawn')
    boards = [[{'device_id': i, 'watchdog_period': 0, 'seed': i} for i in (1, 2, 3, 4)]]
    columns = ' '.join(f'{"p" + format(p, "g"):>7}' for p in PERCENTILES)
    header = f'{"load":6} {"peer":19} {columns} {"late":>5} {"bad":>4}  simulator physics'
    rows = []
    simulators = {'simulator (4 brd)': {}}
    with contextlib.ExitStack() as stack:
        sims = {name: stack.enter_context(bus_process(boards, **options))
                for name, options in simulators.items()}
        minimal = stack.enter_context(minimal_responder())
        for sim in sims.values():
            co_contract(sim.paths[0])
        for load in args.loads.split(','):
            hogs = []
            if load == 'hogs':
                hogs = [context.Process(target=hog, daemon=True) for _ in range(cores)]
                for process in hogs:
                    process.start()
                time.sleep(0.5)
            elif load != 'idle':
                raise SystemExit(f'unknown load {load!r}: idle or hogs')
            before = {name: sim.stats() for name, sim in sims.items()}
            load_before = os.getloadavg()[0]
            try:
                paths = {name: sim.paths[0] for name, sim in sims.items()}
                figures = run_load({**paths, 'minimal responder': minimal.paths[0]},
                                   args.requests)
            finally:
                for process in hogs:
                    process.kill()
                    process.join()
            rows.append(f'{load}: load average {load_before:.2f} before, '
                        f'{os.getloadavg()[0]:.2f} after')
            for name, f in figures.items():
                physics = ''
                if name in sims:
                    after = sims[name].stats()
                    skipped = after['skipped_cycles'] - before[name]['skipped_cycles']
                    slow = (after['ports'][0]['slow_serves']
                            - before[name]['ports'][0]['slow_serves'])
                    physics = (f'  {skipped} cycles skipped, max lag '
                               f'{after["max_lag"] * 1e3:.1f} ms, '
                               f'{after["cycles"] - before[name]["cycles"]} cycles run; '
                               f'reader over 1 ms {slow}, longest '
                               f'{after["ports"][0]["max_serve_time"] * 1e3:.2f} ms')
                values = np.percentile(f['latencies'], PERCENTILES) if len(
                    f['latencies']) else [float('nan')] * len(PERCENTILES)
                rows.append(f'{load:6} {name:19} ' + ' '.join(f'{v:7.3f}' for v in values)
                            + f' {f["late"]:5d} {f["bad"]:4d}' + physics)
    print('latency from the end of the request to the reply header [ms]')
    print(header)
    for row in rows:
        print(row)


if __name__ == '__main__':
    main()
