"""The command line's own input error (a bad combination of options, a value out of range), and
which errors are the user's (one line, exit status 2) rather than bugs (a traceback)."""

from __future__ import annotations

import errno

from runtime.errors import InputError, OutputError

__all__ = ["UserError", "is_user_error"]


class UserError(InputError):
    """A mistake in what the user asked for on the command line: one line, exit status 2."""


# What the user (or the machine's disk) can cause; anything else is a bug and keeps its
# traceback. Every format and input error of the four packages subclasses InputError, every
# output that could not be written whole is an OutputError, so none needs naming here.
USER_ERRORS = (InputError, OutputError, FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError)
# File-system conditions that are no bug of ours, whoever raised them (a full disk on stdout).
FILE_SYSTEM_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOENT,
                                errno.ENOTDIR, errno.EISDIR, errno.EFBIG, errno.ENAMETOOLONG, errno.EEXIST,
                                errno.EIO, errno.EXDEV, errno.ETXTBSY, errno.EMFILE, errno.ENFILE})


def is_user_error(error):
    """True for an error the user caused (bad file, bad value) or a file-system condition
    (disk full, read-only folder): one line and exit 2."""
    if isinstance(error, USER_ERRORS):
        return True
    return isinstance(error, OSError) and error.errno in FILE_SYSTEM_ERRNOS
