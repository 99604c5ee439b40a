"""The demo's constants and durations, its error and progress line, config and parameter files."""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
import os
from pathlib import Path
import shutil
import sys
from typing import Any

import vsa_ros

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
