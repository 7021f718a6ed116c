"""EGL backend: headless contexts on Mesa (llvmpipe, GPU drivers) and NVIDIA's driver."""

from __future__ import annotations

from runtime.platforms.base import REQUIRED_GL_VERSION, Platform


class EGLPlatform(Platform):
    """Standalone moderngl context through glcontext's EGL backend (``libEGL.so.1``)."""

    name = "egl"
    library = "libEGL.so.1 (EGL)"
    debian_packages = ("libegl1", "libegl-mesa0")

    def _create(self):
        # Imported here so that `import runtime` never needs moderngl or libEGL.
        import moderngl

        return moderngl.create_context(standalone=True, backend="egl", require=REQUIRED_GL_VERSION)
