"""
vsa_urdf: print the arm's URDF, generated from the shaper's parameter file (for RViz, TF).

Usage::

    vsa_urdf                                     # config/stiffness_shaper.param.yaml
    vsa_urdf --params-file my_arm.param.yaml --joint-naming qbrobotics > arm.urdf

The launch files give the same text to robot_state_publisher; ``stiffness_shaper`` publishes it
on ``robot_description`` (latched). Exit codes: 0 printed, 2 usage or a bad parameter file.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
from typing import Sequence

import yaml

from vsa_ros.core.joint_naming import board_joints, DEFAULT_SCHEME, SCHEMES
from vsa_ros.core.urdf import planar_arm_urdf

#: The shaper's defaults (stiffness_shaper_node.py), used where the file does not set them.
_DEFAULTS = {'link_lengths': [0.1, 0.1, 0.1, 0.1],
             'joint_names': ['qbmove1', 'qbmove2', 'qbmove3', 'qbmove4'],
             'frame_id': 'base_link', 'joint_naming': DEFAULT_SCHEME}


def shipped_parameter_file() -> Path:
    """Return config/stiffness_shaper.param.yaml of the source tree or the installed share."""
    here = Path(__file__).resolve().parents[2] / 'config' / 'stiffness_shaper.param.yaml'
    if here.is_file():
        return here
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    for prefix in [*prefixes, sys.prefix]:
        candidate = Path(prefix) / 'share' / 'vsa_ros' / 'config' / 'stiffness_shaper.param.yaml'
        if candidate.is_file():
            return candidate
    raise FileNotFoundError('stiffness_shaper.param.yaml not found in the source tree, '
                            'AMENT_PREFIX_PATH or the interpreter prefix')


def description_from_parameter_file(path: str | os.PathLike[str] | None = None,
                                    joint_names: Sequence[str] | None = None,
                                    joint_naming: str | None = None) -> str:
    """
    Return the URDF of the arm a shaper parameter file describes.

    Parameters
    ----------
    path : str or Path, optional
        A ``stiffness_shaper`` parameter file (default: the shipped one).
    joint_names : sequence of str, optional
        Board names overriding the file's ``joint_names``.
    joint_naming : str, optional
        ``'vsa_ros'`` or ``'qbrobotics'``, overriding the file's.

    Raises
    ------
    ValueError
        If the file is not a parameter file or describes no valid arm.

    """
    path = shipped_parameter_file() if path is None else Path(path)
    try:
        document = yaml.safe_load(Path(path).read_text())
        sections = [v['ros__parameters'] for v in document.values()
                    if isinstance(v, dict) and 'ros__parameters' in v]
    except (OSError, yaml.YAMLError, AttributeError, TypeError) as error:
        raise ValueError(f'{path} is not a readable parameter file: {error}') from None
    values = dict(_DEFAULTS)
    for section in sections:
        values.update(section)
    if joint_names is not None:
        values['joint_names'] = list(joint_names)
    if joint_naming is not None:
        values['joint_naming'] = joint_naming
    shafts = [board_joints(name, values['joint_naming']).shaft for name in values['joint_names']]
    limits = values.get('joint_position_limits') or [-3.141592653589793, 3.141592653589793]
    return planar_arm_urdf(values['link_lengths'], shafts, base_frame=values['frame_id'],
                           joint_limits=(min(limits[0::2]), max(limits[1::2])))


def main(argv: Sequence[str] | None = None) -> int:
    """Print the URDF; return the exit code."""
    parser = argparse.ArgumentParser(prog='vsa_urdf', description=__doc__.split('\n')[1])
    parser.add_argument('--params-file', help='stiffness_shaper parameter file '
                        '(default: the shipped config/stiffness_shaper.param.yaml)')
    parser.add_argument('--joint-names', nargs='+', help='board names, base first')
    parser.add_argument('--joint-naming', choices=SCHEMES, help="the driver's joint_naming")
    args = parser.parse_args(argv)
    try:
        print(description_from_parameter_file(args.params_file, args.joint_names,
                                              args.joint_naming), end='')
    except (ValueError, FileNotFoundError) as error:
        print(f'vsa_urdf: {error}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
