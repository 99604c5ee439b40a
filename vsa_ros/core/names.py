"""
Names from parameters that become parts of topics' joint names and of file names.

A joint (board) name is a plain identifier, ``[A-Za-z_][A-Za-z0-9_]*``: it is joined into joint
names (``<name>_motor1``) and into file names (``<model_path>/<name>.lwpr``), so a separator,
``..`` or an empty name would write outside the directory or collide.
"""

from __future__ import annotations

import re

__all__ = ['check_identifier', 'IDENTIFIER']

#: What a joint (board) name must match.
IDENTIFIER = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')


def check_identifier(name: object, what: str) -> str:
    """
    Return ``name`` if it is a plain identifier, else raise ValueError naming ``what``.

    Parameters
    ----------
    name : object
        The value to check.
    what : str
        Which parameter it came from, for the message (e.g. 'joint_names entries').

    """
    if not isinstance(name, str) or not IDENTIFIER.fullmatch(name):
        raise ValueError(f'{what} must be identifiers ([A-Za-z_][A-Za-z0-9_]*), got '
                         f'{str(name)[:80]!r}')
    return name
