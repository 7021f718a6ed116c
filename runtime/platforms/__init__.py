"""Headless OpenGL backends behind one tiny interface (see :mod:`runtime.platforms.base`).

Adding a backend is one module with a :class:`~runtime.platforms.base.Platform` subclass plus
one entry in ``_BACKENDS``; ``'auto'`` tries them in ``_AUTO_ORDER``.
"""

from __future__ import annotations

import importlib

from runtime.platforms.base import BackendUnavailableError, Binding, Platform

__all__ = ["BACKENDS", "BackendUnavailableError", "Binding", "Platform", "current_bindings", "get_platform"]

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
    :meth:`current` notes every backend's API in ``order`` (whichever a host uses).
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

    def current(self):
        return current_bindings(self.order)

    def created_binding(self):
        return self.chosen.created_binding() if self.chosen is not None else super().created_binding()


def current_bindings(names=_AUTO_ORDER):
    """What is current on the calling thread for every backend's API, as one restorable note.

    A renderer with its own context notes this before making its context current and restores
    it after, so a host's context of any of these APIs stays current around the renderer's
    work. Costs a few library calls (microseconds).

    Parameters
    ----------
    names : tuple of str
        Backend names.

    Returns
    -------
    Binding
    """
    return _Bindings(tuple(get_platform(name).current() for name in names))


class _Bindings(Binding):
    """Several APIs' notes: the null ones are restored first, so that making none current on
    one API (which may share Mesa's dispatch with another) cannot undo a context restored on
    another."""

    def __init__(self, bindings):
        self.bindings = bindings

    @property
    def is_null(self):
        return all(b.is_null for b in self.bindings)

    def restore(self):
        for binding in sorted(self.bindings, key=lambda b: not b.is_null):
            binding.restore()

    def without(self, own):
        return _Bindings(tuple(binding.without(own) for binding in self.bindings))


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
