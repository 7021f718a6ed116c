"""Native libraries reached through ctypes, loaded once per process under a lock.

A :class:`NativeLibrary` is the only process-wide state the backends keep: the handle of a
shared library and the ctypes signatures declared on it. Both are written once, on first use,
while holding the instance's lock, and never change afterwards (a library that fails to load
is not looked for again); everything about a context
(what is current, what to restore) lives in per-context or per-call objects.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import threading


class NativeLibrary:
    """A shared library opened on first :meth:`get` and declared by ``declare(lib)``.

    Parameters
    ----------
    names : tuple of str
        File names to try in order (``ctypes.util.find_library(stem)`` is tried last).
    stem : str
        Library stem for ``find_library``, e.g. ``'EGL'``.
    declare : callable
        ``declare(lib)`` sets ``restype``/``argtypes`` of the entry points used.
    """

    def __init__(self, names, stem, declare):
        self._names = tuple(names)
        self._stem = stem
        self._declare = declare
        self._lock = threading.Lock()
        self._lib = None
        self._error = None              # the first failure, kept: a missing library stays missing

    def get(self):
        """The loaded library.

        Raises
        ------
        OSError
            None of the names loads (the message lists every attempt).
        """
        with self._lock:
            if self._error is not None:
                # Looking again (find_library runs a subprocess) would cost every frame that
                # asks which contexts are current on a machine without this library.
                raise OSError(str(self._error))
            if self._lib is None:
                try:
                    self._lib = self._load()
                except OSError as error:
                    self._error = error
                    raise
            return self._lib

    def available(self):
        """Whether the library loads (False instead of raising)."""
        try:
            self.get()
        except OSError:
            return False
        return True

    def _load(self):
        errors = []
        found = ctypes.util.find_library(self._stem)
        for name in self._names + ((found,) if found else ()):
            try:
                lib = ctypes.CDLL(name)
            except OSError as exc:
                errors.append(str(exc))
                continue
            self._declare(lib)
            return lib
        raise OSError(f"cannot load lib{self._stem}: " + "; ".join(errors))
