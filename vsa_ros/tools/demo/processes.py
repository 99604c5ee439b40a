"""The demo's child processes: supervision in process groups, their environment, shm cleanup."""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Sequence

from vsa_ros.tools.demo.settings import DemoError, find_config, find_executable, package_root, say


@dataclass
class Child:
    """One started process: its name, Popen handle, log file and process group."""

    name: str
    process: subprocess.Popen
    log_path: Path
    started: float
    essential: bool = True  # the pipeline cannot go on without it
    stop_last: bool = False  # stopped after the others (the hardware they talk to)

    @property
    def pgid(self) -> int:
        return self.process.pid  # start_new_session: the child leads its own group

    def alive(self) -> bool:
        return self.process.poll() is None

    def log_tail(self, n_lines: int = 15) -> str:
        try:
            lines = self.log_path.read_text(encoding='utf-8', errors='replace').splitlines()
        except OSError:
            return '(no log)'
        return '\n'.join('    | ' + line for line in lines[-n_lines:]) or '    | (empty log)'


class ProcessSupervisor:
    """
    Start the demo's children, each in its own process group, and stop them all cleanly.

    Parameters
    ----------
    env : dict
        Environment of every child.
    log_dir : Path
        Folder of the children's logs (``<name>.log``).

    """

    def __init__(self, env: dict[str, str], log_dir: Path) -> None:
        self.env = env
        self.log_dir = log_dir
        self.children: list[Child] = []

    def start(self, name: str, executable: str, arguments: Sequence[str] = (),
              stop_last: bool = False) -> Child:
        """Start ``executable`` (a console script of this environment) as child ``name``."""
        path = find_executable(executable)
        log_path = self.log_dir / f'{name}.log'
        log = open(log_path, 'wb')
        try:
            process = subprocess.Popen(
                [str(path), *arguments], stdin=subprocess.DEVNULL, stdout=log,
                stderr=subprocess.STDOUT, env=self.env, start_new_session=True)
        finally:
            log.close()  # the child holds its own descriptor
        child = Child(name, process, log_path, time.monotonic(), stop_last=stop_last)
        self.children.append(child)
        return child

    def start_module(self, name: str, module: str, arguments: Sequence[str] = ()) -> Child:
        """Start ``python -m module`` of this interpreter as child ``name``."""
        log_path = self.log_dir / f'{name}.log'
        with open(log_path, 'wb') as log:
            process = subprocess.Popen(
                [sys.executable, '-m', module, *arguments], stdin=subprocess.DEVNULL,
                stdout=log, stderr=subprocess.STDOUT, env=self.env, start_new_session=True)
        child = Child(name, process, log_path, time.monotonic(), essential=False)
        self.children.append(child)
        return child

    def stop(self, child: Child, timeout: float = 10.0) -> int | None:
        """SIGINT one child's group, wait, SIGKILL if it is still there; return its status."""
        child.essential = False  # its exit is expected from now on
        if child.alive():
            _signal_group(child.pgid, signal.SIGINT)
            try:
                child.process.wait(timeout)
            except subprocess.TimeoutExpired:
                say(f'{child.name} did not exit within {timeout:.0f} s of SIGINT: SIGKILL')
        if child.alive() or _group_exists(child.pgid):
            _signal_group(child.pgid, signal.SIGKILL)
            child.process.wait(5.0)
        return child.process.poll()

    def check_alive(self, step: str) -> None:
        """Raise DemoError for the first child that exited, with the end of its log."""
        for child in self.children:
            code = child.process.poll()
            if code is not None and child.essential:
                raise DemoError(step, f'{child.name} exited with status {code}; end of '
                                f'{child.log_path}:\n{child.log_tail()}')

    def stop_all(self, timeout: float = 10.0) -> list[str]:
        """
        SIGINT every child's group, wait, SIGKILL stragglers; return what was still left.

        Two waves: first every node that talks to the hardware (driver, controller, ...), then
        the children started with ``stop_last`` (the simulated boards), so the driver never loses
        its port while it shuts down. Each wave waits at most ``timeout``.

        """
        waves = [[c for c in self.children if not c.stop_last],
                 [c for c in self.children if c.stop_last]]
        for wave in waves:
            for child in wave:
                if child.alive():
                    _signal_group(child.pgid, signal.SIGINT)
            deadline = time.monotonic() + timeout
            for child in wave:
                try:
                    child.process.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    say(f'{child.name} did not exit within {timeout:.0f} s of SIGINT: SIGKILL')
                    _signal_group(child.pgid, signal.SIGKILL)
        for child in self.children:
            # Also kill anything the child left in its group (the leader may be gone already).
            if child.alive() or _group_exists(child.pgid):
                _signal_group(child.pgid, signal.SIGKILL)
        leftovers = []
        for child in self.children:
            try:
                child.process.wait(5.0)
            except subprocess.TimeoutExpired:
                pass
            deadline = time.monotonic() + 5.0
            while _group_exists(child.pgid) and time.monotonic() < deadline:
                time.sleep(0.05)
            if child.alive() or _group_exists(child.pgid):
                leftovers.append(f'{child.name} (process group {child.pgid})')
        return leftovers

    def exit_codes(self) -> dict[str, int | None]:
        """Return each child's exit status (None while it runs)."""
        return {child.name: child.process.poll() for child in self.children}


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _group_exists(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def child_environment(log_dir: Path, domain_id: int) -> dict[str, str]:
    """Return the environment of the children (and the values the demo's own node needs)."""
    env = dict(os.environ)
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(find_config('fastdds_profile.xml'))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_LOG_DIR'] = str(log_dir / 'ros')
    env['PYTHONUNBUFFERED'] = '1'
    # The children import the same vsa_ros as the demo (a source tree on PYTHONPATH included).
    root = str(package_root())
    paths = [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
    if root not in paths:
        env['PYTHONPATH'] = os.pathsep.join([root, *paths])
    return env


# --------------------------------------------------------------------------------------------
# Fast DDS shared memory
# --------------------------------------------------------------------------------------------

SHM_DIR = Path('/dev/shm')


def _shm_entries() -> set[str]:
    try:
        return {name for name in os.listdir(SHM_DIR)
                if name.startswith('fastrtps_') or name.startswith('sem.fastrtps_')}
    except OSError:
        return set()


def _shm_in_use() -> set[str]:
    """Return the /dev/shm names some live process maps or holds open (its segments, locks)."""
    used: set[str] = set()
    prefix = str(SHM_DIR) + '/'
    for pid in os.listdir('/proc'):
        if not pid.isdigit():
            continue
        try:
            with open(f'/proc/{pid}/maps', encoding='utf-8', errors='replace') as maps:
                for line in maps:
                    index = line.find(prefix)
                    if index >= 0:
                        used.add(line[index + len(prefix):].split()[0])
        except OSError:
            pass
        try:
            for fd in os.listdir(f'/proc/{pid}/fd'):
                try:
                    target = os.readlink(f'/proc/{pid}/fd/{fd}')
                except OSError:
                    continue
                if target.startswith(prefix):
                    used.add(target[len(prefix):].split()[0])
        except OSError:
            pass
    return used


class SharedMemoryJanitor:
    """
    Remove the Fast DDS segments the demo's children leave when one had to be killed.

    Only entries that appeared after `snapshot`, are owned by this user and are mapped or held
    open by no live process are removed: segments of other live processes are never touched.

    """

    def __init__(self) -> None:
        self.before: set[str] = set()

    def snapshot(self) -> None:
        self.before = _shm_entries()

    def clean(self) -> list[str]:
        """Remove the dead segments that appeared since the snapshot; return their names."""
        candidates = _shm_entries() - self.before
        if not candidates:
            return []
        in_use = _shm_in_use()
        uid = os.getuid()
        removed = []
        for name in sorted(candidates):
            base = name.removeprefix('sem.').removesuffix('_el').removesuffix('_mutex')
            if name in in_use or base in in_use or f'{base}_el' in in_use:
                continue
            path = SHM_DIR / name
            try:
                if path.stat().st_uid != uid:
                    continue
                path.unlink()
                removed.append(name)
            except OSError:
                pass
        return removed
