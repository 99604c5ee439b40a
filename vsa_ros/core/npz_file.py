"""
Read an .npz file without trusting it: sizes and shapes are checked before anything is allocated.

``numpy.load`` allocates what a member's header claims and decompresses whatever a member holds,
so a crafted model file (a (1e6, 1e6) member, a 2 GiB member compressed into a few MB) exhausted
memory at start-up, and every restart crashed again.  Here the file's size, every member's
name, its size in the archive directory and its .npy header (dtype, shape) are checked against
limits first; only then is a member read, and only as many bytes as its header says.
"""

from __future__ import annotations

from collections.abc import Callable
import io
import math
import os
import zipfile

import numpy as np

__all__ = ['read_npz']


def _header(stream, name: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    version = np.lib.format.read_magic(stream)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(stream)
    if version in ((2, 0), (3, 0)):
        return np.lib.format.read_array_header_2_0(stream)
    raise ValueError(f'member {name!r} has .npy format version {version}')


def read_npz(path: str | os.PathLike[str], *, max_file_bytes: int, max_member_bytes: int,
             max_total_bytes: int, known: Callable[[str], bool] | None = None
             ) -> dict[str, np.ndarray]:
    """
    Return the arrays of an .npz file, refusing one that exceeds the limits.

    Parameters
    ----------
    path : str or path-like
        The file.
    max_file_bytes : int
        Largest file size accepted [bytes].
    max_member_bytes : int
        Largest array accepted, as its header states it [bytes].
    max_total_bytes : int
        Largest sum of all arrays [bytes].
    known : callable, optional
        ``known(name)`` says whether a member name belongs to the format; an unknown member is
        refused without being decompressed.  None accepts every name.

    Raises
    ------
    ValueError
        Not a readable .npz, a limit exceeded, an unknown member, object arrays, or a member
        whose header disagrees with its size.  The message names the file and the member.
    OSError
        If the file cannot be read.

    """
    path = os.fspath(path)
    size = os.path.getsize(path)
    if size > max_file_bytes:
        raise ValueError(f'{path}: {size} bytes, more than the {max_file_bytes} accepted')
    with open(path, 'rb') as f:
        raw = f.read(max_file_bytes + 1)
    arrays: dict[str, np.ndarray] = {}
    total = 0
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as archive:
            infos = archive.infolist()
            for info in infos:
                if not info.filename.endswith('.npy'):
                    raise ValueError(f'member {info.filename!r} is not an .npy array')
                name = info.filename[:-len('.npy')]
                if known is not None and not known(name):
                    raise ValueError(f'unknown member {name!r}')
                if info.file_size > max_member_bytes + 4096:  # + the .npy header
                    raise ValueError(f'member {name!r} holds {info.file_size} bytes, more '
                                     f'than the {max_member_bytes} accepted')
            for info in infos:
                name = info.filename[:-len('.npy')]
                with archive.open(info) as stream:
                    shape, fortran, dtype = _header(stream, name)
                    if dtype.hasobject:
                        raise ValueError(f'member {name!r} holds Python objects')
                    nbytes = math.prod(shape) * dtype.itemsize
                    if nbytes > max_member_bytes:
                        raise ValueError(f'member {name!r} claims shape {shape} ({nbytes} '
                                         f'bytes), more than the {max_member_bytes} accepted')
                    total += nbytes
                    if total > max_total_bytes:
                        raise ValueError(f'the arrays hold more than the {max_total_bytes} '
                                         'bytes accepted')
                    if stream.tell() + nbytes != info.file_size:
                        raise ValueError(f'member {name!r}: its header claims shape {shape}, '
                                         f'which does not fit its {info.file_size} bytes')
                    data = stream.read(nbytes)
                array = np.frombuffer(data, dtype=dtype)
                order = 'F' if fortran else 'C'
                arrays[name] = array.reshape(shape, order=order).copy()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, KeyError,
            NotImplementedError, OSError) as error:
        raise ValueError(f'{path}: not a readable .npz file ({error})') from None
    except ValueError as error:
        raise ValueError(f'{path}: {error}') from None
    return arrays
