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

__all__ = ['write_bytes_atomically', 'write_text_atomically']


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
    fd, tmp = tempfile.mkstemp(prefix='.' + os.path.basename(path) + '-', suffix='.tmp',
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
