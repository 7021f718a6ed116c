"""Atomic file output: write to a temporary file beside the destination, then rename.

Every writer of the project (packages, tracks, images, videos, meshes) goes through here, so a
failed or interrupted write never leaves a half-written file, and a finished one gets the
permissions an ordinary ``open(path, "w")`` would have given it (``mkstemp`` makes 0600 files).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

# The process umask, read once (os.umask can only be read by setting it).
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def reserve(path, *, suffix=None):
    """Create an empty temporary file in ``path``'s folder and return its path.

    Parameters
    ----------
    path : str or Path
        The final destination.
    suffix : str, optional
        Suffix of the temporary name; default ``path``'s own suffix (so tools that choose a
        format by extension, such as OpenImageIO and FFmpeg, see the right one).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(
        dir=path.parent if str(path.parent) else ".", prefix=f".{path.stem}.", suffix=path.suffix if suffix is None else suffix
    )
    os.close(fd)
    return Path(tmp)


def commit(tmp, path):
    """Give ``tmp`` default permissions and rename it over ``path``."""
    os.chmod(tmp, 0o666 & ~_UMASK)
    os.replace(tmp, path)


def discard(tmp):
    """Remove a temporary file if it is still there."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)


@contextlib.contextmanager
def atomic_path(path, *, suffix=None):
    """Context manager yielding a temporary path that replaces ``path`` if the block succeeds.

    Examples
    --------
    >>> with atomic_path("out.json") as tmp:  # doctest: +SKIP
    ...     tmp.write_text("{}")
    """
    tmp = reserve(path, suffix=suffix)
    try:
        yield tmp
        commit(tmp, path)
    except BaseException:
        discard(tmp)
        raise
