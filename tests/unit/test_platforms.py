"""Backend selection and the install hint of BackendUnavailableError (no GL needed)."""

import pytest

from runtime.platforms import BACKENDS, BackendUnavailableError, Platform, get_platform
from runtime.platforms.egl import EGLPlatform


class _BrokenLibrary(Platform):
    name = "broken"
    library = "libbroken.so.1"
    debian_packages = ("libbroken1",)

    def _create(self):
        raise OSError("libbroken.so.1: cannot open shared object file")


def test_unavailable_backend_names_library_and_debian_package():
    with pytest.raises(BackendUnavailableError) as info:
        _BrokenLibrary().create_context()
    message = str(info.value)
    assert "'broken'" in message and "libbroken.so.1" in message and "apt-get install libbroken1" in message
    assert isinstance(info.value.__cause__, OSError)


def test_get_platform_names():
    assert set(BACKENDS) == {"egl", "osmesa", "auto"}
    assert isinstance(get_platform("egl"), EGLPlatform)
    assert get_platform("osmesa").debian_packages == ("libosmesa6",)
    assert get_platform("auto").order == ("egl", "osmesa")
    assert EGLPlatform.debian_packages == ("libegl1", "libegl-mesa0")
    with pytest.raises(ValueError, match="backend must be one of"):
        get_platform("vulkan")


def test_platform_modules_do_not_import_moderngl():
    import subprocess
    import sys

    code = "import runtime.platforms, runtime.platforms.egl, runtime.renderer, sys; print('moderngl' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"
