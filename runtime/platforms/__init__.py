"""Headless OpenGL backends behind one tiny interface (see :mod:`runtime.platforms.base`).

Adding a backend is one module with a :class:`~runtime.platforms.base.Platform` subclass plus
one entry in ``_BACKENDS``; ``'auto'`` tries them in ``_AUTO_ORDER``.
"""

from __future__ import annotations

import importlib

from runtime.platforms.base import BackendUnavailableError, Platform

__all__ = ["BACKENDS", "BackendUnavailableError", "Platform", "get_platform"]

# name -> (module, class); a module is imported only when its backend is asked for.
_BACKENDS = {
    "egl": ("runtime.platforms.egl", "EGLPlatform"),
    "osmesa": ("runtime.platforms.osmesa", "OSMesaPlatform"),
}
# 'auto' tries these in order.
_AUTO_ORDER = ("egl", "osmesa")

#: Names accepted by :func:`get_platform`.
BACKENDS = tuple(_BACKENDS) + ("auto",)


class AutoPlatform(Platform):
    """Tries each backend of ``order`` in turn; the first context that succeeds is returned.

    After a successful :meth:`create_context`, :attr:`chosen` is the platform that made it.
    """

    name = "auto"

    def __init__(self, order=_AUTO_ORDER):
        self.order = tuple(order)
        self.chosen = None

    def create_context(self):
        errors = []
        for name in self.order:
            platform = get_platform(name)
            try:
                ctx = platform.create_context()
            except BackendUnavailableError as exc:
                errors.append(str(exc))
                continue
            self.chosen = platform
            return ctx
        raise BackendUnavailableError(
            f"no headless OpenGL backend works (tried {', '.join(self.order)}):\n" + "\n".join(errors)
        )


def get_platform(backend="auto"):
    """The platform object for one backend name; creates no context.

    Parameters
    ----------
    backend : {'egl', 'osmesa', 'auto'}
        ``'auto'`` tries EGL first, then OSMesa, when a context is created.

    Returns
    -------
    Platform
        Call ``create_context()`` on it; failures raise
        :class:`~runtime.platforms.base.BackendUnavailableError` naming the library and the
        Debian package to install.

    Raises
    ------
    ValueError
        Unknown backend name.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        return AutoPlatform()
    module_name, class_name = _BACKENDS[backend]
    return getattr(importlib.import_module(module_name), class_name)()
