"""Atomic file output: write to a temporary file beside the destination, then rename.

Every writer of the project (packages, tracks, images, videos, meshes) goes through here, so a
failed or interrupted write never leaves a half-written file, and a finished one gets the
permissions an ordinary ``open(path, "w")`` would have given it (``mkstemp`` makes 0600 files).
A failure to write (a full disk, a read-only or missing folder) comes out as
:class:`runtime.errors.OutputError` naming the user's path, not the temporary one.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from runtime.errors import OutputError

__all__ = ["atomic_folder", "atomic_path", "commit", "discard", "ensure_space", "output_error", "reserve"]

# The process umask, read once (os.umask can only be read by setting it).
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def output_error(error, path, tmp=None):
    """``error`` (an OSError met while writing ``path``) as an :class:`OutputError` naming ``path``.

    The temporary file's name is replaced by ``path`` wherever it appears (FFmpeg and
    OpenImageIO put the file they were given into their messages).
    """
    if isinstance(error, OutputError) and (tmp is None or str(tmp) not in str(error)):
        return error
    if error.errno is not None and error.strerror:
        strerror = error.strerror if tmp is None else error.strerror.replace(str(tmp), str(path))
        if error.errno == 2 and not Path(path).parent.is_dir():
            strerror = f"{strerror} (folder {Path(path).parent} does not exist)"
        return OutputError(error.errno, strerror, str(path))
    message = str(error)
    if tmp is not None:
        message = message.replace(str(tmp), str(path)).replace(Path(tmp).name, Path(path).name)
    if not message.startswith(str(path)):
        message = f"{path}: {message}"
    return OutputError(message)


def reserve(path, *, suffix=None):
    """Create an empty temporary file in ``path``'s folder and return its path.

    Parameters
    ----------
    path : str or Path
        The final destination.
    suffix : str, optional
        Suffix of the temporary name; default ``path``'s own suffix (so tools that choose a
        format by extension, such as OpenImageIO and FFmpeg, see the right one).

    Raises
    ------
    OutputError
        The folder is missing, read-only or full (the message names ``path``).
    """
    path = Path(path)
    suffix = path.suffix if suffix is None else suffix
    try:
        fd, tmp = tempfile.mkstemp(
            dir=path.parent if str(path.parent) else ".", prefix=f".{_text_name(path.stem, 'tmp')}.",
            suffix=_text_name(suffix, ""),
        )
    except OSError as error:
        raise output_error(error, path) from error
    os.close(fd)
    return Path(tmp)


def _text_name(name, instead):
    """``name`` if it is valid Unicode, else ``instead``.

    A file name with a byte that is not UTF-8 (``img\\xff.png``) reaches Python with a lone
    surrogate, which encoders given a str (OpenImageIO, FFmpeg) cannot take: the temporary
    they write gets a plain name, and only the final rename uses the user's.
    """
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return instead
    return name


def ensure_space(tmp, nbytes, path=None):
    """Claim ``nbytes`` for the temporary file ``tmp`` now, so a full disk fails before encoding.

    Some encoders (libpng through OpenImageIO) drop write errors and leave a truncated file
    that looks complete, and libjpeg exits the process on one; asking the file system for the
    worst-case size first turns a full disk into an :class:`OutputError`. The claimed blocks are
    released when the encoder truncates the file. File systems without ``fallocate`` skip the
    check.
    """
    try:
        fd = os.open(tmp, os.O_WRONLY)
    except OSError as error:
        raise output_error(error, path or tmp, tmp) from error
    try:
        os.posix_fallocate(fd, 0, max(int(nbytes), 1))
    except OSError as error:
        if error.errno not in (95, 22):        # EOPNOTSUPP, EINVAL: no fallocate here
            raise output_error(error, path or tmp, tmp) from error
    finally:
        os.close(fd)


def commit(tmp, path):
    """Give ``tmp`` default permissions and rename it over ``path``."""
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except OSError as error:
        raise output_error(error, path, tmp) from error


def discard(tmp):
    """Remove a temporary file if it is still there."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)


@contextlib.contextmanager
def atomic_path(path, *, suffix=None):
    """Context manager yielding a temporary path that replaces ``path`` if the block succeeds.

    An ``OSError`` inside the block (a full disk, say) leaves nothing behind and comes out as
    an :class:`OutputError` naming ``path``.

    Examples
    --------
    >>> with atomic_path("out.json") as tmp:  # doctest: +SKIP
    ...     tmp.write_text("{}")
    """
    tmp = reserve(path, suffix=suffix)
    try:
        yield tmp
        commit(tmp, path)
    except OSError as error:
        discard(tmp)
        if not _about(error, path, tmp):
            raise                        # another file's error (an input read inside the block)
        raise output_error(error, path, tmp) from error
    except BaseException:
        discard(tmp)
        raise


def _about(error, path, tmp):
    """Whether an OSError concerns the output being written (or names no file at all)."""
    names = {str(path), str(tmp)}
    if error.filename is not None:
        return str(error.filename) in names
    return not any(sep in str(error) for sep in ("/", "\\")) or any(n in str(error) for n in names)


@contextlib.contextmanager
def atomic_folder(path, *, marker):
    """Context manager yielding a temporary folder that becomes ``path`` if the block succeeds.

    The folder is written beside its destination and renamed into place at the end, so an
    interrupted or failed write leaves no half-written folder, and a reader never takes one for
    a whole one. An existing ``path`` is replaced only if it is empty or holds ``marker`` (a file
    that an earlier write of the same kind left there); anything else is refused rather than
    deleted.

    Parameters
    ----------
    path : str or Path, the folder to make
    marker : str, a file name every complete folder of this kind contains (e.g. ``session.toml``)

    Raises
    ------
    OutputError
        ``path`` is a file, or a folder of something else, or cannot be written.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise OutputError(f"{path}: expected a folder to write (new, empty, or an earlier one with "
                              f"{marker}), found a file")
        if any(path.iterdir()) and not (path / marker).is_file():
            raise OutputError(f"{path}: the folder is not empty and holds no {marker}: it is not an earlier output "
                              "of this command, so it is left alone; choose a new folder")
    parent = path.parent if str(path.parent) else Path(".")
    try:
        tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{path.name}."))
    except OSError as error:
        raise output_error(error, path) from error
    old = None
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_UMASK)
        if path.exists():
            old = Path(tempfile.mkdtemp(dir=parent, prefix=f".{path.name}.old."))
            os.replace(path, old / path.name)
        os.replace(tmp, path)
    except BaseException as error:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and not path.exists():
            os.replace(old / path.name, path)        # the earlier output goes back in place
        if isinstance(error, OSError) and _about(error, path, tmp):
            raise output_error(error, path, tmp) from error
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
