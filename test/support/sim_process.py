"""
Serial peers in a process of their own, for clients that busy-wait as qbAPI does.

A client polling FIONREAD holds the GIL; with the simulated boards in the same process it would
delay their replies itself.  vsa_sim runs apart from its clients too, so the tests and
``bench/sim_latency.py`` put the peers in a child process:

- ``bus_process(ports)``: a ``PtyBus`` with the given boards (``BoardConfig`` keyword dicts);
- ``minimal_responder()``: the least a pty peer can do (read, find a GET_MEASUREMENTS or ping
  frame, write a canned reply), the baseline a machine's own scheduling gives.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import os
import select
import tty
from typing import Any, Iterator


class _Peer:
    def __init__(self, conn: Any, paths: list[str]) -> None:
        self._conn = conn
        self.paths = paths

    def stats(self) -> dict[str, Any]:
        """Return the bus's counters: per-port stats, skipped cycles, max lag [s]."""
        self._conn.send('stats')
        if not self._conn.poll(30.0):
            raise RuntimeError('the peer process does not answer')
        return self._conn.recv()


def _serve_bus(conn: Any, ports: list[list[dict[str, Any]]], options: dict[str, Any]) -> None:
    from vsa_ros.sim.pty_bus import PtyBus
    from vsa_ros.sim.qbmove_board import BoardConfig

    with PtyBus([[BoardConfig(**b) for b in port] for port in ports], **options) as bus:
        conn.send([p.path for p in bus.ports])
        while True:
            message = conn.recv()
            if message == 'stats':
                conn.send({'ports': [dataclasses.asdict(p.stats) for p in bus.ports],
                           'skipped_cycles': bus.skipped_cycles,
                           'max_lag': bus.max_lag,
                           'cycles': bus.cycles})
            else:
                return


def _serve_minimal(conn: Any) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    conn.send([os.ttyname(slave)])
    pending = b''
    while True:
        readable, _, _ = select.select([master, conn], [], [], 1.0)
        if conn in readable:
            return
        if master not in readable:
            continue
        pending += os.read(master, 4096)
        while True:
            start = pending.find(b'::')
            if start < 0:
                pending = pending[-1:]
                break
            pending = pending[start:]
            if len(pending) < 4 or len(pending) < 4 + pending[3]:
                break
            frame, pending = pending[:4 + pending[3]], pending[4 + pending[3]:]
            device, command = frame[2], frame[4]
            if command == 0x84:        # GET_MEASUREMENTS: (100, -200, 300), §9
                os.write(master, b'::' + bytes((device,))
                         + bytes.fromhex('08 84 00 64 FF 38 01 2C 0A'))
            elif command == 0x00:      # PING
                os.write(master, b'::' + bytes((device,)) + b'\x02\x00\x00')


@contextlib.contextmanager
def _child(target: Any, *args: Any) -> Iterator[_Peer]:
    context = multiprocessing.get_context('spawn')
    parent, child = context.Pipe()
    process = context.Process(target=target, args=(child, *args), daemon=True)
    process.start()
    child.close()       # the child's end lives in the child: its exit ends our reads
    try:
        if not parent.poll(60.0):
            raise RuntimeError('the peer process did not start')
        yield _Peer(parent, parent.recv())
    finally:
        with contextlib.suppress(OSError):
            parent.send('stop')
        process.join(10.0)
        if process.is_alive():
            process.kill()
            process.join()


def bus_process(ports: list[list[dict[str, Any]]], **options: Any) -> Any:
    """Return a context manager running a PtyBus of ``ports`` in a child process."""
    return _child(_serve_bus, ports, options)


def minimal_responder() -> Any:
    """Return a context manager running the minimal pty responder in a child process."""
    return _child(_serve_minimal)
