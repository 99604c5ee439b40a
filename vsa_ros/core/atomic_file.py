"""
Atomic file writes: a reader sees the old file or the new one, never a half-written one.

The data goes to a temporary file in the target's directory, is flushed to disk, and is renamed
over the target (rename is atomic within one file system); the directory is synced too so the
rename survives a power cut. On any error the temporary file is removed and the target is left
as it was.
"""

from __future__ import annotations

import os
import tempfile

__all__ = ['remove_stale_temporaries', 'write_bytes_atomically', 'write_text_atomically']


_TEMPORARY_SUFFIX = '.tmp'


def _temporary_prefix(path: str) -> str:
    return '.' + os.path.basename(path) + '-'


def remove_stale_temporaries(path: str | os.PathLike[str]) -> list[str]:
    """
    Remove the temporary files that saves of ``path`` killed mid-write left behind.

    Only the owner of ``path`` should call this, at start, before it saves: a save running in
    another process at that moment would lose its temporary file (and fail cleanly).

    Parameters
    ----------
    path : str or path-like
        The target file (it need not exist).

    Returns
    -------
    list of str
        The files removed.

    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    prefix = _temporary_prefix(path)
    removed = []
    try:
        names = os.listdir(directory)
    except OSError:
        return removed
    for name in names:
        if name.startswith(prefix) and name.endswith(_TEMPORARY_SUFFIX):
            candidate = os.path.join(directory, name)
            try:
                if os.path.isfile(candidate) and not os.path.islink(candidate):
                    os.unlink(candidate)
                    removed.append(candidate)
            except OSError:
                pass
    return removed


def write_bytes_atomically(path: str | os.PathLike[str], data: bytes) -> None:
    """
    Replace the file at ``path`` by ``data`` atomically.

    Parameters
    ----------
    path : str or path-like
        Target file; its directory must exist.
    data : bytes
        The whole new content.

    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=_temporary_prefix(path), suffix=_TEMPORARY_SUFFIX,
                               dir=directory)
    try:
        with os.fdopen(fd, 'wb') as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:
        directory_fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(directory_fd)
    except OSError:
        pass
    finally:
        os.close(directory_fd)


def write_text_atomically(path: str | os.PathLike[str], text: str) -> None:
    """Replace the file at ``path`` by UTF-8 ``text`` atomically (see write_bytes_atomically)."""
    write_bytes_atomically(path, text.encode('utf-8'))
