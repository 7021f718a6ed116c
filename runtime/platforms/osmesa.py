"""OSMesa backend: Mesa's off-screen rendering library, reached through ctypes.

glcontext has no OSMesa backend, but moderngl accepts any loader object that provides
``load_opengl_function(name) -> address`` and ``release()`` (plus ``__enter__``/``__exit__`` to
make the context current around a block). :class:`OSMesaLoader` is such an object: it creates
an OSMesa **core-profile** context with ``OSMesaCreateContextAttribs`` (Mesa >= 11.2; PyOpenGL
3.1.0's binding lacks this entry point, which is why this module talks to the library itself),
makes it current on a small private colour buffer — all rendering goes to framebuffer objects —
and resolves GL entry points with ``OSMesaGetProcAddress``.

On llvmpipe it renders at the same speed as EGL: both drive the same gallium rasteriser.
"""

from __future__ import annotations

import ctypes
import ctypes.util

from runtime.platforms.base import REQUIRED_GL_VERSION, Platform

# From GL/osmesa.h.
OSMESA_RGBA = 0x1908
OSMESA_FORMAT = 0x22
OSMESA_DEPTH_BITS = 0x30
OSMESA_STENCIL_BITS = 0x31
OSMESA_ACCUM_BITS = 0x32
OSMESA_PROFILE = 0x33
OSMESA_CORE_PROFILE = 0x34
OSMESA_CONTEXT_MAJOR_VERSION = 0x36
OSMESA_CONTEXT_MINOR_VERSION = 0x37
GL_UNSIGNED_BYTE = 0x1401

_LIBRARY_NAMES = ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")
# The context's own buffer is never drawn to (framebuffer objects are), so it stays tiny.
_BUFFER_SIZE = 16


def _load_library():
    errors = []
    found = ctypes.util.find_library("OSMesa")
    for name in _LIBRARY_NAMES + ((found,) if found else ()):
        try:
            lib = ctypes.CDLL(name)
        except OSError as exc:
            errors.append(str(exc))
            continue
        lib.OSMesaCreateContextAttribs.restype = ctypes.c_void_p
        lib.OSMesaCreateContextAttribs.argtypes = [ctypes.POINTER(ctypes.c_int), ctypes.c_void_p]
        lib.OSMesaMakeCurrent.restype = ctypes.c_ubyte
        lib.OSMesaMakeCurrent.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_int]
        lib.OSMesaGetCurrentContext.restype = ctypes.c_void_p
        lib.OSMesaGetCurrentContext.argtypes = []
        lib.OSMesaDestroyContext.restype = None
        lib.OSMesaDestroyContext.argtypes = [ctypes.c_void_p]
        lib.OSMesaGetProcAddress.restype = ctypes.c_void_p
        lib.OSMesaGetProcAddress.argtypes = [ctypes.c_char_p]
        return lib
    raise OSError("cannot load libOSMesa: " + "; ".join(errors))


class OSMesaLoader:
    """A core-profile OSMesa context, as the loader object moderngl's ``init`` accepts.

    Parameters
    ----------
    major, minor : int
        Requested OpenGL core-profile version.
    """

    _current_stack: list = []

    def __init__(self, major=3, minor=3):
        self._lib = _load_library()
        attributes = [
            OSMESA_FORMAT, OSMESA_RGBA,
            OSMESA_DEPTH_BITS, 24,
            OSMESA_STENCIL_BITS, 8,
            OSMESA_ACCUM_BITS, 0,
            OSMESA_PROFILE, OSMESA_CORE_PROFILE,
            OSMESA_CONTEXT_MAJOR_VERSION, major,
            OSMESA_CONTEXT_MINOR_VERSION, minor,
            0,
        ]
        attributes = (ctypes.c_int * len(attributes))(*attributes)
        self._context = self._lib.OSMesaCreateContextAttribs(attributes, None)
        if not self._context:
            raise OSError(f"OSMesaCreateContextAttribs refused an OpenGL {major}.{minor} core-profile context")
        self._buffer = (ctypes.c_ubyte * (_BUFFER_SIZE * _BUFFER_SIZE * 4))()
        self._make_current()

    def _make_current(self):
        ok = self._lib.OSMesaMakeCurrent(self._context, self._buffer, GL_UNSIGNED_BYTE, _BUFFER_SIZE, _BUFFER_SIZE)
        if not ok:
            raise OSError("OSMesaMakeCurrent failed")

    def load_opengl_function(self, name):
        """Address of a GL entry point (0 when the driver lacks it)."""
        return self._lib.OSMesaGetProcAddress(name.encode("ascii")) or 0

    def __enter__(self):
        # Remember who was current so nested contexts (ours, or another OSMesaLoader) restore.
        previous = self._lib.OSMesaGetCurrentContext()
        OSMesaLoader._current_stack.append(previous)
        self._make_current()
        return self

    def __exit__(self, *exc):
        previous = OSMesaLoader._current_stack.pop() if OSMesaLoader._current_stack else None
        for loader in _LIVE.values():
            if loader._context == previous:
                loader._make_current()
                break
        return False

    def release(self):
        """Destroy the context (idempotent)."""
        if self._context:
            _LIVE.pop(self._context, None)
            self._lib.OSMesaDestroyContext(self._context)
            self._context = None


# context pointer -> loader, so __exit__ can make a previous context current again.
_LIVE: dict = {}


class OSMesaPlatform(Platform):
    """Standalone moderngl context on an OSMesa core-profile context (``libOSMesa.so.8``)."""

    name = "osmesa"
    library = "libOSMesa.so.8 (OSMesa)"
    debian_packages = ("libosmesa6",)

    def _create(self):
        import moderngl

        major, minor = divmod(REQUIRED_GL_VERSION // 10, 10)
        loader = OSMesaLoader(major, minor)
        _LIVE[loader._context] = loader
        try:
            ctx = moderngl.create_context(require=REQUIRED_GL_VERSION, standalone=True, context=loader)
        except BaseException:
            loader.release()
            raise
        return ctx
