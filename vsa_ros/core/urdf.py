"""
URDF of the planar VSA arm, generated from its link lengths (for robot_state_publisher and RViz).

Joint i turns link i about +Z at the end of link i-1 (the base frame for the first), as
``PlanarArm`` models it (method.md eq. 7-9): with every joint at 0 the arm lies along +X. The
revolute joints are named as ``joint_states`` names the shafts (``<board>_shaft``, or
qbrobotics' ``<board>_shaft_joint``), so robot_state_publisher moves them from the driver's
messages; a fixed ``end_effector`` frame sits at the tip.
"""

from __future__ import annotations

import math
from typing import Sequence
from xml.sax.saxutils import quoteattr

_NAME_CHARS = set('abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-/')


def _check_name(name: object, what: str) -> str:
    if not isinstance(name, str) or not name or not set(name) <= _NAME_CHARS:
        raise ValueError(f'{what} must be a non-empty name of letters, digits, _ - /, '
                         f'got {name!r}')
    return name


def planar_arm_urdf(link_lengths: Sequence[float], joint_names: Sequence[str],
                    base_frame: str = 'base_link', robot_name: str = 'vsa_arm',
                    joint_limits: tuple[float, float] = (-math.pi, math.pi),
                    link_width: float = 0.02) -> str:
    """
    Return the URDF (XML text) of a planar serial arm.

    Parameters
    ----------
    link_lengths : sequence of float
        Link lengths from the base to the end effector [m], each > 0.
    joint_names : sequence of str
        One revolute joint name per link, base first (the shaft names of ``joint_states``).
    base_frame : str
        Name of the root link (the frame of the stiffness markers).
    robot_name : str
        The robot's name.
    joint_limits : tuple of float
        (lower, upper) position limits of every joint [rad].
    link_width : float
        Width and height of the drawn links [m].

    Raises
    ------
    ValueError
        On lengths that are not positive and finite, a count mismatch, repeated or bad names.

    """
    lengths = [float(v) for v in link_lengths]
    if not lengths or not all(math.isfinite(v) and v > 0.0 for v in lengths):
        raise ValueError(f'link_lengths must be positive and finite, got {lengths}')
    names = [_check_name(n, 'joint_names entries') for n in joint_names]
    if len(names) != len(lengths):
        raise ValueError(f'joint_names has {len(names)} names for {len(lengths)} links')
    links = [f'link{i + 1}' for i in range(len(lengths))]
    frames = [_check_name(base_frame, 'base_frame'), *links, 'end_effector']
    if len(set(names)) != len(names) or len(set(frames)) != len(frames):
        raise ValueError(f'joint and link names must be unique, got {names} and {frames}')
    low, high = (float(v) for v in joint_limits)
    width = float(link_width)
    robot = quoteattr(_check_name(robot_name, 'robot_name'))
    out = ['<?xml version="1.0"?>', f'<robot name={robot}>',
           f'  <link name={quoteattr(base_frame)}/>']
    parent, offset = base_frame, 0.0
    for joint, link, length in zip(names, links, lengths):
        out += [
            f'  <joint name={quoteattr(joint)} type="revolute">',
            f'    <parent link={quoteattr(parent)}/>',
            f'    <child link={quoteattr(link)}/>',
            f'    <origin xyz="{offset!r} 0 0" rpy="0 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{low!r}" upper="{high!r}" effort="10" velocity="10"/>',
            '  </joint>',
            f'  <link name={quoteattr(link)}>',
            '    <visual>',
            f'      <origin xyz="{0.5 * length!r} 0 0" rpy="0 0 0"/>',
            f'      <geometry><box size="{length!r} {width!r} {width!r}"/></geometry>',
            '    </visual>',
            '  </link>',
        ]
        parent, offset = link, length
    out += ['  <joint name="end_effector_joint" type="fixed">',
            f'    <parent link={quoteattr(parent)}/>',
            '    <child link="end_effector"/>',
            f'    <origin xyz="{offset!r} 0 0" rpy="0 0 0"/>',
            '  </joint>',
            '  <link name="end_effector"/>',
            '</robot>', '']
    return '\n'.join(out)
