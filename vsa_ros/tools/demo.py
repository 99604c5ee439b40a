"""
`vsa_demo`: the whole method on the simulator, in one command, with figures and a summary table.

What it runs, every node a separate process talking over real DDS (method.md, "The pipeline"):

1. ``vsa_sim``: four simulated qbmove boards (qbmove Advanced firmware, FW-ADV, the simulator's
   default, with its sign quirk: the arm's joint angles are the host's, qbmove-protocol.md §3.5),
   each with its own asymmetric springs, on pseudo-terminals, coupled through a planar 4-link arm
   of 0.1 m links, with the perturbing robot and its F/T sensor.
2. ``qbmove_driver`` on the boards' pty (a lifecycle node: configured and activated through its
   ``~/change_state`` service, as a launch file would).
3. ``lwpr_controller`` with one LWPR inverse model per joint; when the model directory holds no
   model yet, it is trained first from the five training patterns (article Fig. 3) with a progress
   bar.
4. ``stiffness_shaper`` and ``stiffness_estimator``.

Then, for the article's diagonal-only objective (eq. 13) and for the full-matrix option (k12
shaped too, towards 0): ask the shaper for the target, apply it, wait for the arm to settle, read
the simulator's true K_c, perturb the end effector, and read the estimator's K_c. The table
compares commanded, true and estimated K_c, the ellipse orientation error (degrees and the
article's percentage, angle / 180 deg) and the solve time. The figures go to the output folder
(PNG): actuator tracking (article Fig. 5), relearning after a spring change (Fig. 6), measured and
re-estimated forces (Fig. 10) and the arm with its stiffness ellipses (Fig. 11); `summary.json`
holds the table's numbers and the figure paths.

Every child runs in its own process group with the Fast DDS profile of config/ (fast discovery),
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a DDS domain of its own and ROS_LOG_DIR in the output
folder; its output goes to ``<output>/logs/<name>.log``. At the end (also after an error or
Ctrl-C) the children get SIGINT, then SIGKILL if they linger; the demo checks that none is left and
removes the Fast DDS shared-memory segments its children left behind (only segments no live
process uses). Exit status: 0 when the pipeline ran and the acceptance figures hold, 1 when a
figure misses its bound, 2 when a step failed (the message names the step and what is missing).

"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

import vsa_ros
from vsa_ros.core.atomic_file import write_text_atomically
from vsa_ros.core.stamp_pairing import pair_by_stamp

#: The article's experiment (method.md, "Verification by perturbation"): commanded K_c.
ARTICLE_TARGET_STIFFNESS = (77.0, 308.0)
#: Where the demo shapes it: a point of the 4 x 0.1 m arm where the full matrix (k12 = 0) is
#: reachable with every joint stiffness well inside SHAPER_STIFFNESS_LIMITS and every joint
#: within SHAPER_POSITION_LIMITS (found by a grid search with vsa_ros.core.shaping; the article
#: does not give its point, and at Table 1-2's first point (0.0241, 0.3564) k11 = 77 N/m is out
#: of reach with joint stiffnesses >= 3 N*m/rad).
TARGET_POSITION = (0.075, 0.225)
#: Joint limits given to the shaper [rad]: inside the training patterns' shaft range (+-90 deg),
#: so the learned models are used where they saw data.
SHAPER_POSITION_LIMITS = (-1.2, 1.2)
#: Joint stiffness limits given to the shaper [N*m/rad]: the simulated boards' springs reach
#: about 2.1-2.4 N*m/rad at zero preset (2 a^2 k of eq. 5), so 3 leaves a margin.
SHAPER_STIFFNESS_LIMITS = (3.0, 13.0)
#: The article's ellipse orientation error between commanded and estimated K_c [%].
ARTICLE_ORIENTATION_ERROR_PERCENT = 2.8
#: Acceptance bounds of the demo (issue 7): relative Frobenius errors.
ESTIMATE_TOLERANCE = 0.10
REALISATION_TOLERANCE = 0.10

LINK_LENGTHS = (0.1, 0.1, 0.1, 0.1)
JOINT_NAMES = ('qbmove1', 'qbmove2', 'qbmove3', 'qbmove4')
DEVICE_IDS = (1, 2, 3, 4)
#: Relative spring asymmetry of each simulated board (vsa_sim's ``asymmetry``).
BOARD_ASYMMETRY = (0.15, -0.10, 0.08, -0.12)

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_STEP_FAILED = 2


class DemoError(RuntimeError):
    """A step of the demo failed; the message says which step and what is missing."""

    def __init__(self, step: str, message: str) -> None:
        super().__init__(f'{step}: {message}')
        self.step = step
        self.detail = message


def say(message: str) -> None:
    """Print one progress line of the demo (flushed, so logs interleave correctly)."""
    print(f'[vsa_demo] {message}', flush=True)


# --------------------------------------------------------------------------------------------
# Child processes
# --------------------------------------------------------------------------------------------


def package_root() -> Path:
    """Return the folder that holds the imported vsa_ros package (source tree or site-packages)."""
    return Path(vsa_ros.__file__).resolve().parent.parent


def _prefixes() -> list[Path]:
    # The interpreter's prefix (pip) and the ament prefixes (a sourced colcon install space).
    ament = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    return [Path(sys.prefix), *ament]


def find_config(name: str) -> Path:
    """
    Return a file of the package's config/ folder: the source tree's, else the installed share.

    Parameters
    ----------
    name : str
        File name, e.g. ``fastdds_profile.xml``.

    """
    candidates = [package_root() / 'config' / name,
                  *(prefix / 'share' / 'vsa_ros' / 'config' / name for prefix in _prefixes())]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise DemoError('setup', f'config file {name} not found in '
                    f'{", ".join(str(c.parent) for c in candidates)}; run `make setup`')


def find_executable(name: str) -> Path:
    """
    Return the console script ``name`` of this environment (next to the running interpreter).

    Parameters
    ----------
    name : str
        Executable, e.g. ``vsa_sim``.

    """
    # The venv's bin (pip), then colcon's install/<pkg>/lib/vsa_ros (apt ROS, ros2 run's place).
    candidates = [Path(sys.executable).parent / name, Path(sys.prefix) / 'bin' / name,
                  *(prefix / 'lib' / 'vsa_ros' / name for prefix in _prefixes())]
    for candidate in candidates:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    found = shutil.which(name)
    if found:
        return Path(found)
    raise DemoError('setup', f'executable {name} not found next to {sys.executable}; '
                    f'install vsa_ros into this environment (`make setup`)')


def yaml_value(value: Any) -> str:
    """Return a parameter value as YAML flow text (JSON is YAML; strings quoted)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else '.nan'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(yaml_value(v) for v in value) + ']'
    return json.dumps(value)


def write_params_file(path: Path, node_name: str, parameters: dict[str, Any]) -> Path:
    """
    Write a ROS 2 parameter file for one node.

    Parameters
    ----------
    path : Path
        File to write.
    node_name : str
        Node name (without namespace).
    parameters : dict
        Parameter names and values (bool, int, float, str or lists of one of them).

    """
    lines = [f'{node_name}:', '  ros__parameters:']
    lines += [f'    {key}: {yaml_value(value)}' for key, value in parameters.items()]
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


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


# --------------------------------------------------------------------------------------------
# The demo's own ROS client node (service calls, data collection), spun in a thread
# --------------------------------------------------------------------------------------------


class Latest:
    """The newest message of a topic with its arrival time, waitable."""

    def __init__(self) -> None:
        self._condition = threading.Condition()
        self.message: Any = None
        self.received: float = -math.inf
        self.count = 0

    def put(self, message: Any) -> None:
        with self._condition:
            self.message = message
            self.received = time.monotonic()
            self.count += 1
            self._condition.notify_all()

    def wait(self, predicate: Callable[[Any], bool] | None = None, timeout: float = 10.0,
             after: float = -math.inf) -> Any:
        """Return the newest message received after `after` that satisfies `predicate`."""
        deadline = time.monotonic() + timeout
        with self._condition:
            while True:
                message = self.message
                if (message is not None and self.received > after
                        and (predicate is None or predicate(message))):
                    return message
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return None
                self._condition.wait(min(remaining, 0.1))


class Recorder:
    """Rows converted from a topic's messages while recording is on."""

    def __init__(self, convert: Callable[[Any], Sequence[float]]) -> None:
        self._convert = convert
        self._lock = threading.Lock()
        self._rows: list[Sequence[float]] = []
        self.recording = False

    def put(self, message: Any) -> None:
        if not self.recording:
            return
        row = self._convert(message)
        with self._lock:
            self._rows.append(row)

    def start(self) -> None:
        with self._lock:
            self._rows = []
        self.recording = True

    def stop(self) -> np.ndarray:
        self.recording = False
        with self._lock:
            return np.asarray(self._rows, dtype=float)


class DemoClient:
    """
    The demo's ROS node in a private context, spun by an executor in a thread.

    `close` shuts the executor down, joins the thread, destroys the node and then the context
    (exiting while a spin thread runs would abort and leave shared memory behind).

    Parameters
    ----------
    domain_id : int
        DDS domain of the demo's processes.

    """

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = Context()
        # No rclpy signal handlers: Ctrl-C stays a KeyboardInterrupt, so main's cleanup runs.
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('vsa_demo', context=self.context)
        # Its callbacks only record messages; rclpy 7.1's MultiThreadedExecutor would busy-loop
        # (ros2/rclpy#1452) and take CPU from the processes the demo measures.
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name='vsa_demo_spin', daemon=True)
        self._thread.start()
        self._clients: dict[str, Any] = {}

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException, ShutdownException
        try:
            self.executor.spin()
        except (ExternalShutdownException, ShutdownException):
            pass

    def close(self) -> None:
        """Stop spinning, join the thread, destroy the node and shut the context down."""
        try:
            self.executor.shutdown(timeout_sec=5.0)
        finally:
            self._thread.join(timeout=10.0)
            for client in self._clients.values():
                self.node.destroy_client(client)
            self.node.destroy_node()
            self.context.try_shutdown()

    def subscribe(self, msg_type: Any, topic: str, callback: Callable[[Any], None],
                  latched: bool = False, depth: int = 200) -> None:
        """Subscribe `callback` to `topic` (transient-local for latched topics)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                         durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                     else DurabilityPolicy.VOLATILE))
        self.node.create_subscription(msg_type, topic, callback, qos)

    def publisher(self, msg_type: Any, topic: str, depth: int = 10) -> Any:
        return self.node.create_publisher(msg_type, topic, depth)

    def wait_for_service(self, srv_type: Any, name: str, timeout: float, step: str,
                         supervisor: ProcessSupervisor | None = None) -> None:
        """Wait until `name` has a server, or raise DemoError naming the missing service."""
        client = self._client(srv_type, name)
        deadline = time.monotonic() + timeout
        while not client.wait_for_service(timeout_sec=0.2):
            if supervisor is not None:
                supervisor.check_alive(step)
            if time.monotonic() > deadline:
                raise DemoError(step, f'service {name} not available after {timeout:.0f} s')

    def call(self, srv_type: Any, name: str, request: Any, timeout: float, step: str) -> Any:
        """Call a service and return its response, or raise DemoError on a timeout."""
        client = self._client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise DemoError(step, f'service {name} not available after {timeout:.0f} s')
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            raise DemoError(step, f'service {name} did not answer within {timeout:.0f} s')
        if future.exception() is not None:
            raise DemoError(step, f'service {name} failed: {future.exception()!r}')
        return future.result()

    def _client(self, srv_type: Any, name: str) -> Any:
        if name not in self._clients:
            self._clients[name] = self.node.create_client(srv_type, name)
        return self._clients[name]

    def wait_for_message(self, latest: Latest, topic: str, timeout: float, step: str,
                         supervisor: ProcessSupervisor | None = None,
                         predicate: Callable[[Any], bool] | None = None,
                         after: float = -math.inf) -> Any:
        """Wait for a message on `topic` (as collected in `latest`), or raise DemoError."""
        deadline = time.monotonic() + timeout
        while True:
            message = latest.wait(predicate, timeout=min(0.5, timeout), after=after)
            if message is not None:
                return message
            if supervisor is not None:
                supervisor.check_alive(step)
            if time.monotonic() > deadline:
                what = 'no message' if latest.count == 0 else 'no suitable message'
                raise DemoError(step, f'{what} on topic {topic} within {timeout:.0f} s '
                                f'({latest.count} received)')


# --------------------------------------------------------------------------------------------
# Small helpers for matrices and messages
# --------------------------------------------------------------------------------------------


def matrix_of(message: Any) -> np.ndarray:
    """Return the 2x2 K_c [N/m] of a CartesianStiffness message or a ShapeStiffness response."""
    return np.array([[message.k11, message.k12], [message.k12, message.k22]], dtype=float)


def relative_error(reference: np.ndarray, matrix: np.ndarray) -> float:
    """Return ||matrix - reference||_F / ||reference||_F (0.1 is 10 %)."""
    from vsa_ros.core.estimation import relative_error as core_relative_error
    return core_relative_error(reference, matrix)


def orientation_errors(reference: np.ndarray, matrix: np.ndarray) -> tuple[float, float]:
    """Return the ellipse orientation error (degrees, article percent = angle / 180 deg)."""
    from vsa_ros.core.estimation import orientation_error
    degrees = orientation_error(reference, matrix)
    return degrees, degrees / 180.0 * 100.0


def format_matrix(matrix: np.ndarray | None) -> str:
    """Return a 2x2 matrix as ``[[a, b], [b, c]]`` with one decimal."""
    if matrix is None:
        return '-'
    m = np.asarray(matrix, dtype=float)
    return f'[[{m[0, 0]:7.1f}, {m[0, 1]:7.1f}], [{m[1, 0]:7.1f}, {m[1, 1]:7.1f}]]'


def stamp_seconds(header: Any) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


@dataclass
class CaseResult:
    """One row group of the table: a shaping objective run through the whole pipeline."""

    name: str
    label: str
    full_matrix: bool
    target: np.ndarray
    target_position: tuple[float, float]
    commanded: np.ndarray | None = None
    true: np.ndarray | None = None
    estimated: np.ndarray | None = None
    estimated_std: list[float] = field(default_factory=list)
    n_samples: int = 0
    residual_rms: float = math.nan
    solve_time: float = math.nan
    objective: float = math.nan
    shaper_success: bool = False
    shaper_message: str = ''
    joint_positions: list[float] = field(default_factory=list)
    joint_stiffnesses: list[float] = field(default_factory=list)
    measured_joint_positions: list[float] = field(default_factory=list)
    observed_joint_stiffnesses: list[float] = field(default_factory=list)
    clamped: list[bool] = field(default_factory=list)
    achieved_position: list[float] = field(default_factory=list)
    settled: bool = False
    settle_time: float = math.nan
    perturbation: dict[str, np.ndarray] = field(default_factory=dict)

    def figures(self) -> dict[str, float]:
        """Return the comparisons of the table (relative errors, orientation errors)."""
        out: dict[str, float] = {}
        if self.estimated is not None and self.true is not None:
            out['estimated_vs_true'] = relative_error(self.true, self.estimated)
        if self.true is not None and self.commanded is not None:
            out['true_vs_commanded'] = relative_error(self.commanded, self.true)
        if self.estimated is not None and self.commanded is not None:
            out['estimated_vs_commanded'] = relative_error(self.commanded, self.estimated)
            deg, pct = orientation_errors(self.commanded, self.estimated)
            out['orientation_error_deg'] = deg
            out['orientation_error_percent'] = pct
        if self.true is not None and self.commanded is not None:
            deg, pct = orientation_errors(self.commanded, self.true)
            out['orientation_error_true_deg'] = deg
            out['orientation_error_true_percent'] = pct
        return out

    def to_json(self) -> dict[str, Any]:
        def listed(m: np.ndarray | None) -> list[list[float]] | None:
            return None if m is None else np.asarray(m, dtype=float).tolist()

        return {
            'label': self.label,
            'full_matrix': self.full_matrix,
            'target_position': list(self.target_position),
            'target_stiffness': listed(self.target),
            'commanded': listed(self.commanded),
            'true': listed(self.true),
            'estimated': listed(self.estimated),
            'estimated_std_k11_k12_k22': self.estimated_std,
            'n_samples': self.n_samples,
            'residual_rms': self.residual_rms,
            'solve_time': self.solve_time,
            'objective': self.objective,
            'shaper_success': self.shaper_success,
            'shaper_message': self.shaper_message,
            'joint_positions': self.joint_positions,
            'joint_stiffnesses': self.joint_stiffnesses,
            'measured_joint_positions': self.measured_joint_positions,
            'observed_joint_stiffnesses': self.observed_joint_stiffnesses,
            'clamped': self.clamped,
            'achieved_position': self.achieved_position,
            'settled': self.settled,
            'settle_time': self.settle_time,
            **{key: _json_float(value) for key, value in self.figures().items()},
        }


def _json_float(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def format_table(cases: Sequence[CaseResult]) -> str:
    """Return the side-by-side table of the shaping cases."""
    width = 46
    header = f'{"":26}' + ''.join(f'{case.label:<{width}}' for case in cases)
    rows = [header, '-' * len(header)]

    def row(title: str, values: Iterable[str]) -> None:
        rows.append(f'{title:26}' + ''.join(f'{v:<{width}}' for v in values))

    row('target K_c [N/m]', (format_matrix(c.target) if c.full_matrix else
                             f'k11 {c.target[0, 0]:.1f}, k22 {c.target[1, 1]:.1f} (k12 free)'
                             for c in cases))
    row('commanded K_c [N/m]', (format_matrix(c.commanded) for c in cases))
    row('true K_c (simulator)', (format_matrix(c.true) for c in cases))
    row('estimated K_c', (format_matrix(c.estimated) for c in cases))
    figures = [c.figures() for c in cases]

    def pct(f: dict[str, float], key: str) -> str:
        return f'{100.0 * f[key]:.1f} %' if key in f and math.isfinite(f[key]) else '-'

    row('estimated vs true', (pct(f, 'estimated_vs_true') for f in figures))
    row('true vs commanded', (pct(f, 'true_vs_commanded') for f in figures))
    row('estimated vs commanded', (pct(f, 'estimated_vs_commanded') for f in figures))
    row('orientation error (est.)', (
        f'{f["orientation_error_deg"]:.2f} deg ({f["orientation_error_percent"]:.2f} %)'
        if 'orientation_error_deg' in f and math.isfinite(f['orientation_error_deg']) else '-'
        for f in figures))
    row('orientation error (true)', (
        f'{f["orientation_error_true_deg"]:.2f} deg ({f["orientation_error_true_percent"]:.2f} %)'
        if 'orientation_error_true_deg' in f and math.isfinite(f['orientation_error_true_deg'])
        else '-' for f in figures))
    row('solve time', (f'{1e3 * c.solve_time:.1f} ms' if math.isfinite(c.solve_time) else '-'
                       for c in cases))
    row('perturbation samples', (str(c.n_samples) for c in cases))
    rows.append("relative errors: Frobenius norm of the difference over the reference's; "
                "orientation error: angle between the ellipses' major axes to the commanded "
                f'K_c (article: {ARTICLE_ORIENTATION_ERROR_PERCENT} %, angle / 180 deg)')
    return '\n'.join(rows)


def acceptance(cases: Sequence[CaseResult]) -> list[dict[str, Any]]:
    """Return the demo's acceptance checks (issue 7) with their values and bounds."""
    checks = []
    for case in cases:
        f = case.figures()
        value = f.get('estimated_vs_true', math.nan)
        checks.append({'name': f'{case.name}: estimated K_c within 10 % of the true K_c',
                       'value': _json_float(value), 'bound': ESTIMATE_TOLERANCE,
                       'passed': bool(value <= ESTIMATE_TOLERANCE)})
        if case.full_matrix:
            value = f.get('true_vs_commanded', math.nan)
            checks.append({'name': f'{case.name}: true K_c within 10 % of the commanded K_c',
                           'value': _json_float(value), 'bound': REALISATION_TOLERANCE,
                           'passed': bool(value <= REALISATION_TOLERANCE)})
            value = f.get('orientation_error_percent', math.nan)
            checks.append({'name': f"{case.name}: orientation error below the article's 2.8 %",
                           'value': _json_float(value),
                           'bound': ARTICLE_ORIENTATION_ERROR_PERCENT,
                           'passed': bool(value < ARTICLE_ORIENTATION_ERROR_PERCENT)})
    return checks


# --------------------------------------------------------------------------------------------
# The pipeline
# --------------------------------------------------------------------------------------------


@dataclass
class Settings:
    """Durations and sizes of one run (``--quick`` shortens them for the system test)."""

    quick: bool
    seed: int
    startup_timeout: float = 30.0
    service_timeout: float = 15.0
    training_step_deg: float = 10.0
    # Each step ends once every joint rested training_rest_duration (the gate's samples), after
    # at least training_min_hold and at most training_max_hold (RestPacer).
    training_rest_duration: float = 0.25
    training_min_hold: float = 0.25
    training_max_hold: float = 2.5
    training_patterns: tuple[int, ...] = (1, 2, 3, 4, 5)
    settle_timeout: float = 12.0
    settle_window: float = 1.0
    perturb_duration: float = 12.0
    min_estimate_samples: int = 200
    actuator_timeout: float = 300.0
    # Fig. 5 over ROS: the slow reference of actuator_rig.tracking_reference on every joint.
    tracking_duration: float = 20.0
    tracking_settle: float = 2.0
    tracking_period: float = 0.02

    @classmethod
    def make(cls, quick: bool, seed: int) -> Settings:
        if quick:
            # Less training (30 deg steps, patterns 1 and 2: 42 steps, about 1.5 minutes): the
            # observers identify the springs and most models learn; a board's observer can
            # still see too few deflections for its springs (its model then stays empty).
            # With 20 deg steps of patterns 1-3 every model learned, but the learned commands
            # missed the shaping cases' stiffness by up to 45 % (issue 17).
            return cls(quick=True, seed=seed, perturb_duration=8.0, training_step_deg=30.0,
                       training_patterns=(1, 2), tracking_duration=8.0)
        return cls(quick=False, seed=seed)


class Pipeline:
    """
    Start the nodes, train if needed, run the two shaping cases and collect their data.

    Parameters
    ----------
    settings : Settings
        Durations and sizes.
    supervisor : ProcessSupervisor
        Starts and stops the child processes.
    client : DemoClient
        The demo's ROS node.
    output : Path
        Output folder (logs, parameter files, model).
    model_dir : Path
        Folder of the controller's model file.

    """

    def __init__(self, settings: Settings, supervisor: ProcessSupervisor, client: DemoClient,
                 output: Path, model_dir: Path) -> None:
        self.settings = settings
        self.supervisor = supervisor
        self.client = client
        self.output = output
        self.model_dir = model_dir
        self.params_dir = output / 'logs' / 'params'
        self.params_dir.mkdir(parents=True, exist_ok=True)
        self.notes: list[str] = []
        self.step_times: dict[str, float] = {}
        self.trained = False
        self.training_steps: dict[str, int] = {}
        self.learned: dict[str, dict[str, Any]] = {}
        self.sim_info: dict[str, Any] = {}
        self.controller: Child | None = None
        self.arm_runs: dict[str, dict[str, Any]] = {}

    # -- helpers ---------------------------------------------------------------------------

    def _params(self, node: str, parameters: dict[str, Any]) -> list[str]:
        # The package's parameter file first (when it has one), the demo's values on top.
        arguments = ['--ros-args']
        try:
            arguments += ['--params-file', str(find_config(f'{node}.param.yaml'))]
        except DemoError:
            pass
        path = write_params_file(self.params_dir / f'{node}.yaml', node, parameters)
        return arguments + ['--params-file', str(path)]

    def _timed(self, step: str, function: Callable[[], Any]) -> Any:
        start = time.monotonic()
        say(f'{step} ...')
        result = function()
        self.step_times[step] = time.monotonic() - start
        say(f'{step}: done in {self.step_times[step]:.1f} s')
        return result

    # -- start-up --------------------------------------------------------------------------

    def start_simulator(self) -> list[str]:
        """Start vsa_sim (four boards on ptys, the arm, the perturber); return the pty paths."""
        step = 'start vsa_sim'
        ports_file = self.output / 'logs' / 'sim_ports.json'
        ports_file.unlink(missing_ok=True)
        self.supervisor.start('vsa_sim', 'vsa_sim', self._params('vsa_sim', {
            'n_boards': len(DEVICE_IDS),
            'board_ids': list(DEVICE_IDS),
            # Every board its own asymmetric springs: k (1 + a) and k (1 - a).
            'asymmetry': list(BOARD_ASYMMETRY),
            'link_length': LINK_LENGTHS[0],
            'one_bus': True,  # one RS-485 chain behind one port: one driver for all four
            'ports_file': str(ports_file),
            'seed': self.settings.seed,
            'true_joint_state_rate': 50.0,  # Fig. 5 over ROS scores the true joints
        }), stop_last=True)
        deadline = time.monotonic() + self.settings.startup_timeout
        while not ports_file.is_file():
            self.supervisor.check_alive(step)
            if time.monotonic() > deadline:
                raise DemoError(step, f'vsa_sim wrote no pty paths to {ports_file} within '
                                f'{self.settings.startup_timeout:.0f} s')
            time.sleep(0.05)
        info = json.loads(ports_file.read_text(encoding='utf-8'))
        self.sim_info = info
        ports = [str(port['path']) for port in info.get('ports', [])]
        if not ports:
            raise DemoError(step, f'{ports_file} lists no port: {info}')
        say(f'vsa_sim: boards {DEVICE_IDS} on {ports[0]}')
        return ports

    def start_nodes(self, ports: Sequence[str]) -> None:
        """Start the driver, the controller, the shaper and the estimator (in parallel)."""
        self.supervisor.start('qbmove_driver', 'qbmove_driver', self._params('qbmove_driver', {
            'port': ports[0],
            'device_ids': list(DEVICE_IDS),
            'joint_names': list(JOINT_NAMES),
        }))
        self.controller = self.supervisor.start('lwpr_controller', 'lwpr_controller',
                                                self._params('lwpr_controller', {
                                                    'joint_names': list(JOINT_NAMES),
                                                    'model_path': str(self.model_dir) + os.sep,
                                                    'learning': False,
                                                    'save_period': 0.0,
                                                }))
        self.supervisor.start('stiffness_shaper', 'stiffness_shaper', self._params(
            'stiffness_shaper', {
                'link_lengths': list(LINK_LENGTHS),
                'joint_names': list(JOINT_NAMES),
                'joint_position_limits': list(SHAPER_POSITION_LIMITS),
                'joint_stiffness_limits': list(SHAPER_STIFFNESS_LIMITS),
                'initial_positions': [0.5, 0.5, 0.5, 0.5],
            }))
        self.supervisor.start('stiffness_estimator', 'stiffness_estimator', self._params(
            'stiffness_estimator', {
                'window': 0,
                'min_samples': 50,
                'publish_rate': 5.0,
            }))

    def model_files(self) -> list[Path]:
        # lwpr_controller_node.model_files: <model_path>/<joint>.lwpr
        return [self.model_dir / f'{name}.lwpr' for name in JOINT_NAMES]

    def subscribe(self) -> None:
        """Subscribe the demo's node to everything it waits for or records."""
        from geometry_msgs.msg import PoseStamped, WrenchStamped
        from sensor_msgs.msg import JointState
        from vsa_interfaces.msg import CartesianStiffness, JointReferences, VsaJointState

        c = self.client
        self.joint_states = Latest()
        self.vsa_state = Latest()
        self.true_stiffness = Latest()
        self.estimated_stiffness = Latest()
        self.commanded_stiffness = Latest()
        self.wrench_recorder = Recorder(lambda m: (stamp_seconds(m.header), m.wrench.force.x,
                                                   m.wrench.force.y))
        self.pose_recorder = Recorder(lambda m: (stamp_seconds(m.header), m.pose.position.x,
                                                 m.pose.position.y))
        self.wrench_latest = Latest()
        c.subscribe(JointState, 'joint_states', self.joint_states.put, depth=10)
        # The controller's lag: arrival of vsa_state here against the driver's stamp it carries.
        self.vsa_state_recorder = Recorder(lambda m: (time.time(), stamp_seconds(m.header)))

        def on_vsa_state(message: Any) -> None:
            self.vsa_state.put(message)
            self.vsa_state_recorder.put(message)

        c.subscribe(VsaJointState, 'vsa_state', on_vsa_state, depth=10)
        c.subscribe(CartesianStiffness, 'true_stiffness', self.true_stiffness.put, depth=10)
        # One publisher of the references for training and tracking (each new one would have
        # to be discovered by the controller again).
        self.references = c.publisher(JointReferences, 'joint_references')
        n = len(JOINT_NAMES)
        self.true_joint_recorder = Recorder(lambda m: (
            (stamp_seconds(m.header), *m.position, *m.stiffness)
            if list(m.name) == list(JOINT_NAMES) else (math.nan,) * (1 + 2 * n)))
        c.subscribe(VsaJointState, 'true_joint_state', self.true_joint_recorder.put, depth=100)
        c.subscribe(CartesianStiffness, 'estimated_stiffness', self.estimated_stiffness.put,
                    depth=10)
        c.subscribe(CartesianStiffness, 'commanded_stiffness', self.commanded_stiffness.put,
                    latched=True, depth=1)

        def on_wrench(message: Any) -> None:
            self.wrench_recorder.put(message)
            self.wrench_latest.put(message)

        c.subscribe(WrenchStamped, 'wrench', on_wrench, depth=500)
        c.subscribe(PoseStamped, 'pose', self.pose_recorder.put, depth=500)

    def bring_up_driver(self) -> None:
        """Configure and activate the driver's lifecycle, switch the motors on."""
        from lifecycle_msgs.msg import State, Transition
        from lifecycle_msgs.srv import ChangeState, GetState
        from std_srvs.srv import SetBool

        step = 'qbmove_driver lifecycle'
        c, s = self.client, self.settings
        c.wait_for_service(ChangeState, '/qbmove_driver/change_state', s.startup_timeout, step,
                           self.supervisor)
        for transition, label in ((Transition.TRANSITION_CONFIGURE, 'configure'),
                                  (Transition.TRANSITION_ACTIVATE, 'activate')):
            request = ChangeState.Request()
            request.transition.id = transition
            response = c.call(ChangeState, '/qbmove_driver/change_state', request,
                              s.service_timeout, step)
            if not response.success:
                raise DemoError(step, f'transition {label} refused; end of the driver log:\n'
                                f'{self.supervisor.children[1].log_tail()}')
        state = c.call(GetState, '/qbmove_driver/get_state', GetState.Request(),
                       s.service_timeout, step)
        if state.current_state.id != State.PRIMARY_STATE_ACTIVE:
            raise DemoError(step, f'driver is {state.current_state.label!r}, not active')
        c.wait_for_service(SetBool, '/qbmove_driver/activate', s.service_timeout, step)
        response = c.call(SetBool, '/qbmove_driver/activate', SetBool.Request(data=True),
                          s.service_timeout, step)
        if not response.success:
            raise DemoError(step, f'~/activate refused: {response.message}')
        c.wait_for_message(self.joint_states, 'joint_states', s.startup_timeout, step,
                           self.supervisor)

    def wait_for_nodes(self) -> None:
        """Wait for every service and topic the experiment needs, naming what is missing."""
        from std_srvs.srv import SetBool, Trigger
        from vsa_interfaces.srv import ShapeStiffness

        step = 'wait for nodes'
        c, s = self.client, self.settings
        for srv_type, name in ((ShapeStiffness, '/stiffness_shaper/shape_stiffness'),
                               (Trigger, '/stiffness_estimator/reset'),
                               (SetBool, '/vsa_sim/perturb'),
                               (SetBool, '/lwpr_controller/set_learning')):
            c.wait_for_service(srv_type, name, s.startup_timeout, step, self.supervisor)
        c.wait_for_message(self.true_stiffness, 'true_stiffness', s.startup_timeout, step,
                           self.supervisor)
        c.wait_for_message(self.vsa_state, 'vsa_state', s.startup_timeout, step,
                           self.supervisor)

    # -- the experiment --------------------------------------------------------------------

    def set_learning(self, enabled: bool) -> None:
        """Switch the controller's online learning (off while the cases run: fixed commands)."""
        from std_srvs.srv import SetBool
        response = self.client.call(SetBool, '/lwpr_controller/set_learning',
                                    SetBool.Request(data=enabled), self.settings.service_timeout,
                                    'lwpr_controller set_learning')
        if not response.success:
            raise DemoError('lwpr_controller set_learning', response.message)

    def run_case(self, case: CaseResult) -> CaseResult:
        """Shape, apply, settle, read the true K_c, perturb, read the estimate."""
        from std_srvs.srv import SetBool, Trigger
        from vsa_interfaces.srv import ShapeStiffness

        c, s = self.client, self.settings
        step = f'{case.name}: shape_stiffness'
        request = ShapeStiffness.Request()
        request.target_x, request.target_y = case.target_position
        request.target_kx, request.target_ky = float(case.target[0, 0]), float(case.target[1, 1])
        request.full_matrix = case.full_matrix
        request.target_kxy = float(case.target[0, 1]) if case.full_matrix else 0.0
        request.weight_x = request.weight_y = 1.0
        request.n_starts = 0
        request.apply = True
        applied_at = time.monotonic()
        response = c.call(ShapeStiffness, '/stiffness_shaper/shape_stiffness', request,
                          s.service_timeout, step)
        case.shaper_success = bool(response.success)
        case.shaper_message = response.message
        case.solve_time = float(response.solve_time)
        case.objective = float(response.objective)
        case.joint_positions = list(response.joint_positions)
        case.joint_stiffnesses = list(response.joint_stiffnesses)
        case.achieved_position = [response.achieved_x, response.achieved_y]
        case.commanded = matrix_of(response)
        if not response.success or not response.applied:
            raise DemoError(step, f'the shaper found no applicable solution: {response.message}')
        say(f'{case.name}: shaper solved in {1e3 * case.solve_time:.1f} ms, joints '
            f'{np.round(case.joint_positions, 3).tolist()} rad, stiffness '
            f'{np.round(case.joint_stiffnesses, 2).tolist()} N*m/rad')

        step = f'{case.name}: settle'
        case.settled, case.true = self.wait_settled(step, applied_at)
        case.settle_time = time.monotonic() - applied_at
        state = self.vsa_state.message
        if state is not None:
            case.measured_joint_positions = [float(v) for v in state.position]
            case.observed_joint_stiffnesses = [float(v) for v in state.stiffness]
            case.clamped = [bool(v) for v in state.clamped]
        if not case.settled:
            self.notes.append(f'{case.name}: the arm had not settled after '
                              f'{s.settle_timeout:.0f} s; true K_c taken as it was')

        step = f'{case.name}: perturb'
        self.pose_recorder.start()
        self.wrench_recorder.start()
        response = c.call(SetBool, '/vsa_sim/perturb', SetBool.Request(data=True),
                          s.service_timeout, step)
        if not response.success:
            raise DemoError(step, f'vsa_sim refused to perturb: {response.message}')
        # service_timeout, not a few seconds: on a loaded machine the first sample can lag.
        c.wait_for_message(self.wrench_latest, 'wrench', s.service_timeout, step,
                           self.supervisor, after=time.monotonic())
        reset = c.call(Trigger, '/stiffness_estimator/reset', Trigger.Request(),
                       s.service_timeout, step)
        reset_at = time.monotonic()
        if not reset.success:
            raise DemoError(step, f'stiffness_estimator reset refused: {reset.message}')
        end = reset_at + s.perturb_duration
        while time.monotonic() < end:
            self.supervisor.check_alive(step)
            time.sleep(0.2)
        estimate = c.wait_for_message(
            self.estimated_stiffness, 'estimated_stiffness', s.service_timeout, step,
            self.supervisor,
            predicate=lambda m: m.n_samples >= s.min_estimate_samples,
            after=time.monotonic())
        c.call(SetBool, '/vsa_sim/perturb', SetBool.Request(data=False), s.service_timeout,
               step)
        poses = self.pose_recorder.stop()
        wrenches = self.wrench_recorder.stop()
        case.estimated = matrix_of(estimate)
        case.estimated_std = [float(estimate.std_k11), float(estimate.std_k12),
                              float(estimate.std_k22)]
        case.n_samples = int(estimate.n_samples)
        case.residual_rms = float(estimate.residual_rms)
        case.perturbation = {'poses': poses, 'wrenches': wrenches,
                             'reset_stamp': np.array(self.client.node.get_clock().now()
                                                     .nanoseconds * 1e-9 - (time.monotonic()
                                                                            - reset_at))}
        # Let the perturber return the end effector before the next case (>= 0.6 s), and let
        # the estimator take what it still has queued.
        if not self.wait_estimator_drained(step):
            self.notes.append(f'{case.name}: the estimator still took samples '
                              f'{s.service_timeout:.0f} s after the perturbation')
        return case

    def wait_estimator_drained(self, step: str) -> bool:
        """
        Wait until the estimator's sample count stops growing (>= 0.6 s); return whether it did.

        Under load the estimator's callbacks lag the simulator by seconds and its stale policy
        keeps those samples (stiffness_estimator_node.py); the next case resets it only after
        its own perturbation started, so samples of this case still queued by then would join
        the next case's estimate.

        """
        s = self.settings
        start = time.monotonic()
        since = start
        steady: tuple[float, int] | None = None
        while time.monotonic() < start + s.service_timeout:
            self.supervisor.check_alive(step)
            message = self.estimated_stiffness.wait(timeout=1.0, after=since)
            if message is None:
                continue
            since = self.estimated_stiffness.received
            if steady is None or message.n_samples != steady[1]:
                steady = (since, int(message.n_samples))
            elif since - steady[0] >= 0.6:
                return True
        return False

    def wait_settled(self, step: str, since: float) -> tuple[bool, np.ndarray]:
        """
        Wait until the simulator's true K_c is steady; return (settled, mean true K_c).

        Steady: over `settle_window` seconds every element stays within 0.5 % of the largest
        element's magnitude.

        """
        s = self.settings
        history: list[tuple[float, np.ndarray]] = []
        deadline = since + s.settle_timeout
        last_count = -1
        while True:
            self.supervisor.check_alive(step)
            message = self.true_stiffness.wait(timeout=1.0, after=since)
            now = time.monotonic()
            if message is not None and self.true_stiffness.count != last_count:
                last_count = self.true_stiffness.count
                history.append((now, matrix_of(message)))
            history = [(t, m) for t, m in history if t >= now - s.settle_window]
            if (len(history) >= 3 and history[-1][0] - history[0][0] >= 0.8 * s.settle_window
                    and now - since >= 1.0):
                stack = np.array([m for _, m in history])
                scale = np.abs(stack).max()
                if np.ptp(stack, axis=0).max() <= 0.005 * scale:
                    return True, stack.mean(axis=0)
            if now > deadline:
                if not history:
                    raise DemoError(step, 'no true_stiffness from vsa_sim while settling')
                return False, np.array([m for _, m in history]).mean(axis=0)
            time.sleep(0.1)

    # -- training --------------------------------------------------------------------------

    def train(self) -> int:
        """
        Play the training patterns (article Fig. 3) to every joint while the controller learns.

        The patterns are motor references; they go to the controller as joint references
        (shaft position, stiffness) through the static model (eq. 4-5), so the controller's
        motor commands follow the pattern and it learns from the measured, quasi-static states.
        Each step is held until every joint has rested (`RestPacer`, the controller's gate on
        the measured joint_states) or ``training_max_hold`` passed: the arm's links ring for
        about a second after a step. Returns the number of steps played.

        """
        from sensor_msgs.msg import JointState
        from tqdm import tqdm
        from vsa_interfaces.msg import JointReferences

        from vsa_ros.core.qbmove_model import QbmoveModel
        from vsa_ros.core.timebase import RelativeTime
        from vsa_ros.core.training_patterns import RestPacer, training_sequence
        from vsa_ros.nodes.conversions import (joint_measurements_from_joint_state,
                                               stamp_to_nanoseconds)

        s = self.settings
        sequence = training_sequence(step_duration=s.training_max_hold,
                                     patterns=s.training_patterns, step_deg=s.training_step_deg)
        model = QbmoveModel()
        q1, q2 = sequence.q1, sequence.q2
        positions = 0.5 * (q1 + q2)
        stiffnesses = np.asarray(model.stiffness(positions, np.maximum(q1, q2),
                                                 np.minimum(q1, q2)), dtype=float)
        pacer = RestPacer(len(JOINT_NAMES), rest_duration=s.training_rest_duration,
                          min_hold=s.training_min_hold, max_hold=s.training_max_hold)
        condition = threading.Condition()
        # As the controller: seconds since the first stamp, exact from integer nanoseconds.
        clock = RelativeTime()

        def on_joint_states(message: Any) -> None:
            rows = joint_measurements_from_joint_state(message, JOINT_NAMES)
            t = clock.seconds(stamp_to_nanoseconds(message.header.stamp))
            with condition:
                if pacer.update(t, rows[:, 2], rows[:, 0], rows[:, 1]):
                    condition.notify_all()

        self.client.subscribe(JointState, 'joint_states', on_joint_states, depth=50)
        publisher = self.references
        patterns = ', '.join(map(str, s.training_patterns))
        with tqdm(total=len(sequence), desc=f'training (patterns {patterns})', unit='step',
                  file=sys.stdout, dynamic_ncols=False, ncols=90) as bar:
            for index in range(len(sequence)):
                self.supervisor.check_alive('training')
                message = JointReferences()
                message.header.stamp = self.client.node.get_clock().now().to_msg()
                message.name = list(JOINT_NAMES)
                message.position = [float(positions[index])] * len(JOINT_NAMES)
                message.stiffness = [float(stiffnesses[index])] * len(JOINT_NAMES)
                with condition:
                    pacer.start_step()
                publisher.publish(message)
                with condition:
                    # Wall-clock fallback in case joint_states stop: a little over max_hold.
                    condition.wait_for(pacer.done, timeout=s.training_max_hold + 1.0)
                    pacer.end_step()
                bar.update(1)
        self.training_steps = {'rested': pacer.rested_steps,
                               'timed_out': pacer.timed_out_steps}
        say(f'training: {pacer.rested_steps} steps ended at rest, {pacer.timed_out_steps} '
            f'after {s.training_max_hold:g} s')
        return len(sequence)

    def track(self, label: str) -> dict[str, Any]:
        """
        Send `tracking_reference` to every joint through the controller; score the true joints.

        The references go to the running controller as joint references at
        ``tracking_period``; vsa_sim's ``true_joint_state`` (true shaft angles, eq. 5 with the
        boards' real springs) is compared with the reference that was in force at each of its
        stamps. Returns times [s], the reference, the true positions and stiffnesses, shape
        (n, joints), and their RMS errors per joint.

        """
        from vsa_interfaces.msg import JointReferences

        from vsa_ros.sim.actuator_rig import tracking_reference

        s = self.settings
        step = f'Fig. 5 over ROS: {label}'
        t_ref, x_ref, k_ref = tracking_reference(s.tracking_duration, s.tracking_period)
        publisher = self.references
        n = len(JOINT_NAMES)

        def send(position: float, stiffness: float) -> float:
            message = JointReferences()
            stamp = self.client.node.get_clock().now()
            message.header.stamp = stamp.to_msg()
            message.name = list(JOINT_NAMES)
            message.position = [float(position)] * n
            message.stiffness = [float(stiffness)] * n
            publisher.publish(message)
            return stamp.nanoseconds * 1e-9

        sent_at = time.monotonic()
        while time.monotonic() - sent_at < s.tracking_settle:  # from rest at the first point
            send(x_ref[0], k_ref[0])
            time.sleep(0.1)
        self.true_joint_recorder.start()
        self.vsa_state_recorder.start()
        start = time.monotonic()
        stamps = np.empty_like(t_ref)
        for index in range(len(t_ref)):
            self.supervisor.check_alive(step)
            delay = start + t_ref[index] - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
            stamps[index] = send(x_ref[index], k_ref[index])
        time.sleep(s.tracking_period)
        rows = self.true_joint_recorder.stop()
        states = self.vsa_state_recorder.stop()
        lag = states[:, 0] - states[:, 1] if states.size else np.full(1, math.nan)
        rows = rows[np.isfinite(rows[:, 0]) & (rows[:, 0] >= stamps[0])] if rows.size else rows
        if len(rows) < 10:
            raise DemoError(step, f'only {len(rows)} true_joint_state messages while tracking')
        # The reference in force at each true sample: the last one sent before its stamp.
        index = np.clip(np.searchsorted(stamps, rows[:, 0], side='right') - 1, 0, len(t_ref) - 1)
        position, stiffness = rows[:, 1:1 + n], rows[:, 1 + n:1 + 2 * n]
        return {
            'time': rows[:, 0] - stamps[0],
            'position_reference': x_ref[index], 'stiffness_reference': k_ref[index],
            'position': position, 'stiffness': stiffness,
            'position_rms': np.sqrt(np.mean((position - x_ref[index, None]) ** 2, axis=0)),
            'stiffness_rms': np.sqrt(np.mean((stiffness - k_ref[index, None]) ** 2, axis=0)),
            # joint_states sample -> the controller's vsa_state for it arriving here [s]
            'controller_lag': (float(np.median(lag)), float(np.percentile(lag, 95))),
        }

    def arm_tracking(self) -> dict[str, dict[str, Any]]:
        """
        Fig. 5 over ROS: track with the trained controller, then with the static model.

        The static model is a second controller started in the first one's place with no model
        files, learning off and its prior fixed to the nominal springs (``follow_observer``
        false): eq. 4-5 alone, as the learned controller started.

        """
        runs = {'learned': self._timed('Fig. 5 over ROS: learned controller',
                                       lambda: self.track('learned controller'))}
        self.supervisor.stop(self.controller)
        self.controller = self.supervisor.start('lwpr_controller_static', 'lwpr_controller',
                                                self._params('lwpr_controller', {
                                                    'joint_names': list(JOINT_NAMES),
                                                    'model_path': '',
                                                    'learning': False,
                                                    'follow_observer': False,
                                                    'save_period': 0.0,
                                                }))
        started = time.monotonic()
        self.client.wait_for_message(self.vsa_state, 'vsa_state', self.settings.startup_timeout,
                                     'static controller start', self.supervisor, after=started)
        runs['static'] = self._timed('Fig. 5 over ROS: static model',
                                     lambda: self.track('static model'))
        return runs

    def report_models(self) -> dict[str, dict[str, Any]]:
        """Print and return what each joint's saved model learned (samples, RFs per output)."""
        from vsa_ros.core.lwpr import LWPR

        learned: dict[str, dict[str, Any]] = {}
        for name, path in zip(JOINT_NAMES, self.model_files()):
            model = LWPR.load(path)
            observer = path.with_name(path.name + '.observer.npz')
            observer_samples = 0
            if observer.is_file():
                with np.load(observer, allow_pickle=False) as data:
                    observer_samples = int(float(data['n_samples']))
            learned[name] = {'samples': int(model.n_data),
                             'receptive_fields': [int(n) for n in model.num_rfs],
                             'observer_samples': observer_samples}
            say(f'model of {name}: learned from {int(model.n_data)} samples, receptive fields '
                f'{[int(n) for n in model.num_rfs]} per output, observer '
                f'{observer_samples} quasi-static samples')
        return learned

    def save_model(self) -> None:
        from std_srvs.srv import Trigger
        response = self.client.call(Trigger, '/lwpr_controller/save_model', Trigger.Request(),
                                    self.settings.service_timeout, 'lwpr_controller save_model')
        if not response.success:
            raise DemoError('lwpr_controller save_model', response.message)

    # -- the whole run ---------------------------------------------------------------------

    def execute(self, cases: Sequence[CaseResult],
                before_cases: Callable[[], Any] | None = None) -> list[CaseResult]:
        """Run every step; raise DemoError naming the step that failed."""
        self.subscribe()
        ports = self._timed('start vsa_sim', self.start_simulator)
        self._timed('start driver, controller, shaper, estimator',
                    lambda: self.start_nodes(ports))
        self._timed('driver lifecycle: configure, activate', self.bring_up_driver)
        self._timed('wait for nodes', self.wait_for_nodes)
        if all(path.is_file() for path in self.model_files()):
            say(f'using the saved models in {self.model_dir} (no training)')
        else:
            say(f'no model in {self.model_dir}: training from the five patterns')
            self.set_learning(True)
            self._timed('training', self.train)
            self.save_model()
            self.trained = True
        self.learned = self.report_models()
        self.set_learning(False)
        if before_cases is not None:
            # The perturbation cases need the CPU: the estimator drops samples that arrive late.
            self._timed('wait for the actuator experiment (Fig. 5, 6)', before_cases)
        done = []
        for case in cases:
            done.append(self._timed(f'case {case.name}', lambda case=case: self.run_case(case)))
        # Last, as it replaces the trained controller by a static one.
        self.arm_runs = self.arm_tracking()
        return done


# --------------------------------------------------------------------------------------------
# Actuator learning on one simulated board (Fig. 5 and 6), faster than real time, without ROS
# --------------------------------------------------------------------------------------------


def actuator_experiment(output: Path, quick: bool, seed: int) -> dict[str, Any]:
    """
    Produce Fig. 5 and Fig. 6 on one simulated board; return their figures and file names.

    The experiment is `vsa_ros.sim.actuator_rig.ActuatorRig`'s, the one the issue's acceptance
    test (test/sim/test_actuator_learning.py) checks: spring 2 15 % stiffer than nominal, the
    learner fed 12-bit encoder angles and measured currents, scored against the true shaft
    position and true stiffness. Fig. 5: after two passes of the training patterns, feed-forward
    tracking with the learned model against the symmetric static model (eq. 4-5). Fig. 6:
    spring 2 30 % softer, then four incremental passes of the patterns.

    """
    from vsa_ros.core.joint_learner import JointLearner
    from vsa_ros.sim.actuator_rig import ActuatorRig
    from vsa_ros.tools import demo_figures

    step_deg, step_duration = (10.0, 0.45) if quick else (5.0, 0.45)
    rig = ActuatorRig(asymmetry=0.15, seed=seed)
    started = time.monotonic()
    # Two passes, as the study and the tests: during the first the observer still converges,
    # and a residual learnt against springs that then change restarts (joint_learner.py).
    learned = rig.train(step_deg, step_duration) + rig.train(step_deg, step_duration)
    static = rig.track(JointLearner())  # eq. 4-5 with nominal symmetric springs
    lwpr = rig.track(rig.joint.learner)
    fig5 = demo_figures.plot_actuator_tracking(
        output / 'fig5_actuator_tracking.png', lwpr.time, lwpr.position_reference,
        lwpr.stiffness_reference,
        {f'static model (position RMS {np.degrees(static.position_rms):.2f} deg, stiffness RMS '
         f'{static.stiffness_rms:.2f} N m/rad)': (static.position, static.stiffness),
         f'LWPR model (position RMS {np.degrees(lwpr.position_rms):.2f} deg, stiffness RMS '
         f'{lwpr.stiffness_rms:.2f} N m/rad)': (lwpr.position, lwpr.stiffness)},
        title='Feed-forward tracking, one board with a 15 % stiffer spring (cf. article Fig. 5)')
    # Fig. 6: wear of spring 2, the 30 % softer (back below nominal).
    rig.change_spring(1, 0.7)
    labels = ['before change', 'after change']
    runs = [lwpr, rig.track(rig.joint.learner)]
    for number in range(1, 5):
        learned += rig.train(step_deg, step_duration)
        runs.append(rig.track(rig.joint.learner))
        labels.append(f'after pass {number}')
    stiffness_rms = [run.stiffness_rms for run in runs]
    position_rms = [run.position_rms for run in runs]
    fig6 = demo_figures.plot_relearning(
        output / 'fig6_relearning.png', labels, stiffness_rms, position_rms,
        baseline=1.2 * lwpr.stiffness_rms,
        title='Spring 2 made 30 % softer, then incremental learning passes (cf. article Fig. 6)',
        series=[{'time': run.time, 'stiffness_reference': run.stiffness_reference,
                 'stiffness': run.stiffness,
                 'position_error': run.position - run.position_reference} for run in runs])
    return {
        'source': 'a separate run on one simulated qbmove (its physics model, '
                  'vsa_ros.sim.qbmove_physics; no firmware, serial link or ROS) with the '
                  "controller's learning path (vsa_ros.core.joint_learner.ObservedJoint) fed "
                  '12-bit encoder angles and measured currents (vsa_ros.sim.actuator_rig), '
                  "stepped faster than real time; not the pipeline's four boards",
        'training_step_deg': step_deg,
        'samples_learned': learned,
        'static_position_rms': static.position_rms,
        'static_stiffness_rms': static.stiffness_rms,
        'lwpr_position_rms': lwpr.position_rms,
        'lwpr_stiffness_rms': lwpr.stiffness_rms,
        'relearning_labels': labels,
        'relearning_stiffness_rms': stiffness_rms,
        'relearning_position_rms': position_rms,
        'compute_time': time.monotonic() - started,
        'figures': {'fig5_actuator': str(fig5), 'fig6': str(fig6)},
    }


# --------------------------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='vsa_demo',
        description='Run the whole vsa_ros pipeline on simulated qbmoves: learning, Cartesian '
                    'stiffness shaping, perturbation and estimation; print a table, write '
                    'figures and summary.json.')
    parser.add_argument('--output', default='out/demo', help='output folder (default %(default)s)')
    parser.add_argument('--quick', action='store_true',
                        help='shortened run (shorter perturbation, quicker figures)')
    parser.add_argument('--model-dir', default=None,
                        help='folder of the LWPR model; trained when it holds none '
                             '(default: a temporary folder, removed at the end)')
    parser.add_argument('--keep-model', action='store_true',
                        help='keep the trained model (in <output>/model without --model-dir)')
    parser.add_argument('--seed', type=int, default=1, help='seed of the simulation (default 1)')
    parser.add_argument('--domain-id', type=int, default=None,
                        help='DDS domain of the demo (default: ROS_DOMAIN_ID if set, else one '
                        'picked from the process id)')
    # Internal: the demo runs the Fig. 5/6 experiment in a child process of its own, so it
    # overlaps the start-up and the training of the real-time pipeline.
    parser.add_argument('--actuator-experiment', metavar='JSON', default=None,
                        help=argparse.SUPPRESS)
    return parser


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


def pipeline_figures(output: Path, cases: Sequence[CaseResult],
                     arm_runs: dict[str, dict[str, Any]]) -> dict[str, str]:
    """Draw Fig. 5 over ROS, Fig. 10 (forces, full-matrix case), Fig. 11; return the paths."""
    from vsa_ros.core.estimation import estimate_stiffness
    from vsa_ros.core.kinematics import PlanarArm
    from vsa_ros.tools import demo_figures

    figures = {'fig5': str(demo_figures.plot_arm_tracking(
        output / 'fig5_arm_tracking.png', arm_runs, JOINT_NAMES,
        title='Feed-forward tracking of the four joints over ROS: trained controller and '
              'static model (cf. article Fig. 5)'))}
    case = next((c for c in cases if c.full_matrix), cases[-1])
    times, positions, forces = pair_by_stamp(case.perturbation.get('poses', np.zeros((0, 3))),
                                             case.perturbation.get('wrenches', np.zeros((0, 3))))
    if len(times) < 10:
        raise DemoError('figures', f'only {len(times)} paired wrench/pose samples recorded in '
                        f'case {case.name}: no Fig. 10')
    # The same least squares as the estimator node (eq. 18 with a force offset), on the samples
    # the demo recorded, so the re-estimated forces of eq. 21 can be drawn.
    fit = estimate_stiffness(positions, forces)
    figures['fig10'] = str(demo_figures.plot_forces(
        output / 'fig10_forces.png', times - times[0], forces, fit.predict_forces(positions),
        title=f'Measured and re-estimated forces, {case.label} (cf. article Fig. 10)\n'
              f'K_c fitted to these samples: {format_matrix(fit.matrix)} N/m'))
    arm = PlanarArm(LINK_LENGTHS)
    panels = []
    for c in cases:
        q = c.measured_joint_positions or c.joint_positions
        matrices = {name: m for name, m in (('commanded', c.commanded), ('true', c.true),
                                            ('estimated', c.estimated)) if m is not None}
        panels.append({'title': f'{c.label}\nq = {np.round(q, 3).tolist()} rad',
                       'points': arm.joint_positions(q), 'matrices': matrices})
    figures['fig11'] = str(demo_figures.plot_arm_ellipses(output / 'fig11_arm_ellipses.png',
                                                          panels))
    return figures


def run_actuator_experiment(args: argparse.Namespace) -> int:
    """Child-process mode: run `actuator_experiment` and write its results as JSON."""
    try:
        result = actuator_experiment(Path(args.output).resolve(), args.quick, args.seed)
    except KeyboardInterrupt:
        return 130
    write_text_atomically(args.actuator_experiment,
                          json.dumps(result, indent=2, default=_json_default))
    return 0


def pick_domain_id() -> int:
    # Domains 0-101 are the test suite's; 120-229 keeps clear of them and of the ports' limit.
    return 120 + os.getpid() % 110


def demo_domain_id(requested: int | None, environ: Mapping[str, str]) -> int:
    """
    Return the demo's DDS domain: --domain-id, else the user's ROS_DOMAIN_ID, else one picked.

    Honouring ROS_DOMAIN_ID lets a user watch the demo with their own tools (RViz, ros2 topic).

    Raises
    ------
    ValueError
        If ROS_DOMAIN_ID is set but not an integer in 0..232.

    """
    if requested is not None:
        return requested
    value = environ.get('ROS_DOMAIN_ID', '').strip()
    if not value:
        return pick_domain_id()
    if not value.isdigit() or not 0 <= int(value) <= 232:
        raise ValueError(f'ROS_DOMAIN_ID must be an integer in 0..232, got {value!r}')
    return int(value)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo; return the exit status (0 ok, 1 a figure missed a bound, 2 a step failed)."""
    args = build_parser().parse_args(argv)
    if args.actuator_experiment is not None:
        return run_actuator_experiment(args)
    try:
        domain_id = demo_domain_id(args.domain_id, os.environ)
    except ValueError as error:
        print(f'vsa_demo: {error}', file=sys.stderr)
        return 2
    started = time.monotonic()
    output = Path(args.output).resolve()
    log_dir = output / 'logs'
    log_dir.mkdir(parents=True, exist_ok=True)
    temporary_model = None
    if args.model_dir is not None:
        model_dir = Path(args.model_dir).resolve()
    elif args.keep_model:
        model_dir = output / 'model'
    else:
        temporary_model = Path(tempfile.mkdtemp(prefix='vsa_demo_model_'))
        model_dir = temporary_model
    model_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {'ok': False, 'failed_step': None, 'error': None,
                               'quick': bool(args.quick), 'seed': args.seed,
                               'domain_id': domain_id, 'output': str(output)}
    exit_code = EXIT_STEP_FAILED
    settings = Settings.make(args.quick, args.seed)
    supervisor = janitor = client = pipeline = None
    cases: list[CaseResult] = []
    try:
        env = child_environment(log_dir, domain_id)
        # The demo's own participant needs the same discovery settings as its children.
        for key in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'ROS_AUTOMATIC_DISCOVERY_RANGE',
                    'ROS_DOMAIN_ID', 'ROS_LOG_DIR'):
            os.environ[key] = env[key]
        os.environ.pop('ROS_LOCALHOST_ONLY', None)
        say(f'output {output}, DDS domain {domain_id}, logs in {log_dir}')
        janitor = SharedMemoryJanitor()
        janitor.snapshot()
        supervisor = ProcessSupervisor(env, log_dir)
        actuator_json = log_dir / 'actuator_experiment.json'
        actuator_json.unlink(missing_ok=True)
        actuator = supervisor.start_module(
            'actuator_experiment', 'vsa_ros.tools.demo',
            ['--actuator-experiment', str(actuator_json), '--output', str(output),
             '--seed', str(args.seed), *(['--quick'] if args.quick else [])])
        client = DemoClient(domain_id)
        pipeline = Pipeline(settings, supervisor, client, output, model_dir)
        target = np.diag(ARTICLE_TARGET_STIFFNESS)
        cases = [CaseResult('diagonal', 'diagonal objective (article)', False, target,
                            TARGET_POSITION),
                 CaseResult('full_matrix', 'full matrix (k12 -> 0)', True, target,
                            TARGET_POSITION)]

        def wait_for_actuator() -> None:
            try:
                actuator.process.wait(settings.actuator_timeout)
            except subprocess.TimeoutExpired:
                raise DemoError('actuator experiment (Fig. 5, 6)', f'not finished within '
                                f'{settings.actuator_timeout:.0f} s; see {actuator.log_path}')

        pipeline.execute(cases, before_cases=wait_for_actuator)
        figures = pipeline_figures(output, cases, pipeline.arm_runs)
        summary['arm_tracking'] = {
            label: {'position_rms': run['position_rms'], 'stiffness_rms': run['stiffness_rms'],
                    'samples': len(run['time']), 'controller_lag': run['controller_lag']}
            for label, run in pipeline.arm_runs.items()}
        summary['arm_tracking']['source'] = (
            "the four-board arm over ROS: vsa_sim's boards behind the driver, the trained "
            'lwpr_controller and then a static one (no model, nominal springs), each fed the '
            "slow reference on every joint; scored with vsa_sim's true_joint_state")
        if actuator.process.returncode != 0 or not actuator_json.is_file():
            raise DemoError('actuator experiment (Fig. 5, 6)', f'exited with status '
                            f'{actuator.process.returncode}; end of {actuator.log_path}:\n'
                            f'{actuator.log_tail()}')
        summary['actuator_experiment'] = json.loads(actuator_json.read_text(encoding='utf-8'))
        figures.update(summary['actuator_experiment']['figures'])
        summary['figures'] = {key: figures[key] for key in sorted(figures)}
        exit_code = EXIT_OK
    except DemoError as error:
        summary['failed_step'] = error.step
        summary['error'] = error.detail
        say(f'FAILED at step "{error.step}": {error.detail}')
    except KeyboardInterrupt:
        summary['failed_step'] = 'interrupted'
        summary['error'] = 'interrupted by the user'
        say('interrupted: stopping the nodes')
        exit_code = 130
    finally:
        if client is not None:
            client.close()
        leftovers = supervisor.stop_all() if supervisor is not None else []
        removed = janitor.clean() if janitor is not None else []
        summary['exit_codes'] = supervisor.exit_codes() if supervisor is not None else {}
        summary['child_pids'] = ({c.name: c.process.pid for c in supervisor.children}
                                 if supervisor is not None else {})
        summary['leftover_processes'] = leftovers
        summary['removed_shm_segments'] = removed
        if leftovers:
            say(f'WARNING: processes left running: {", ".join(leftovers)}')
        if removed:
            say(f'removed {len(removed)} shared-memory segments left by killed children')
    if pipeline is not None:
        summary['steps'] = pipeline.step_times
        summary['notes'] = pipeline.notes
        summary['trained'] = pipeline.trained
        summary['learned'] = pipeline.learned
        summary['training_steps'] = pipeline.training_steps
    if exit_code == EXIT_OK:
        print()
        print(format_table(cases))
        checks = acceptance(cases)
        summary['checks'] = checks
        summary['cases'] = {case.name: case.to_json() for case in cases}
        for label, run in pipeline.arm_runs.items():
            lag = run['controller_lag']
            print(f'Fig. 5 over ROS, {label:>8}: position RMS '
                  f'{", ".join(f"{1e3 * v:.1f}" for v in run["position_rms"])} mrad, stiffness '
                  f'RMS {", ".join(f"{v:.2f}" for v in run["stiffness_rms"])} N*m/rad '
                  f'({", ".join(JOINT_NAMES)}); controller lag median '
                  f'{1e3 * lag[0]:.0f} ms, 95 % {1e3 * lag[1]:.0f} ms')
        print('Fig. 5 (fig5), Fig. 10, Fig. 11 and the table come from the nodes over DDS; '
              'fig5_actuator and Fig. 6 from a separate run on one simulated qbmove (its physics '
              "model, no firmware, serial link or ROS) with the controller's learning code "
              '(ObservedJoint: observer, gate, LWPR), faster than real time.')
        for name, path in summary.get('figures', {}).items():
            print(f'  {name}: {path}')
        for note in pipeline.notes if pipeline is not None else []:
            say(f'note: {note}')
        for check in checks:
            value = check['value']
            shown = f'{value:.4g}' if isinstance(value, float) else str(value)
            say(f'{"PASS" if check["passed"] else "FAIL"} {check["name"]}: {shown} '
                f'(bound {check["bound"]})')
        summary['ok'] = all(check['passed'] for check in checks)
        exit_code = EXIT_OK if summary['ok'] else EXIT_CHECK_FAILED
    summary['duration_s'] = time.monotonic() - started
    write_text_atomically(output / 'summary.json',
                          json.dumps(summary, indent=2, default=_json_default))
    if temporary_model is not None:
        shutil.rmtree(temporary_model, ignore_errors=True)
    say(f'finished in {summary["duration_s"]:.1f} s, exit status {exit_code}; summary in '
        f'{output / "summary.json"}')
    return exit_code


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return str(value)


if __name__ == '__main__':
    sys.exit(main())
