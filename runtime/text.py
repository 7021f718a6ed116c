"""Text files of the user's: read as UTF-8, with bytes that are not text named as a format error."""

from __future__ import annotations

import os
import stat

__all__ = ["not_a_file", "read_text"]

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def not_a_file(path, *, pipes=False):
    """What ``path`` is when it is there but is no regular file (``"a folder"``), else None.

    Checked before opening: a device such as ``/dev/zero`` would be read until memory ran out,
    and a reader that must seek (a zip archive) cannot read a named pipe. ``pipes=True`` lets a
    named pipe through, for readers of a stream of text (``convert <(make-track) out.csv``).
    """
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return None                 # missing (or unnameable): ``open`` says so in its own words
    if stat.S_ISREG(mode) or (pipes and stat.S_ISFIFO(mode)):
        return None
    return next((kind for test, kind in _KINDS if test(mode)), "not a regular file")


def read_text(path, error, *, newline=None):
    """The whole file as text (a UTF-8 byte-order mark, as spreadsheets write, is dropped).

    Parameters
    ----------
    path : str or Path
    error : callable, ``error(path, message)`` returns the format's own error (an InputError)
    newline : passed to ``open`` (``""`` for the csv module)

    Raises
    ------
    The format's error, for bytes that are not UTF-8 or a path that is neither a regular file nor
    a named pipe (a folder, a device); FileNotFoundError and the like as ``open``.
    """
    kind = not_a_file(path, pipes=True)
    if kind is not None:
        raise error(path, f"expected a text file, found {kind}")
    try:
        with open(path, newline=newline, encoding="utf-8-sig") as f:
            return f.read()
    except UnicodeDecodeError as exc:
        raise error(path, f"expected UTF-8 text, found byte 0x{exc.object[exc.start]:02x} at offset "
                          f"{exc.start}") from None
