"""Test-wide options and fixtures: the shared data folder and golden-image regeneration."""

from pathlib import Path

import pytest

# ../shared/data beside the repository root (CI has it; a bare clone may not).
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def pytest_addoption(parser):
    parser.addoption(
        "--update-goldens",
        action="store_true",
        default=False,
        help="rewrite the golden images in tests/render/ref instead of comparing against them",
    )


@pytest.fixture
def shared_data():
    """Path of ../shared/data; skips the test when the folder is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data folder {SHARED_DATA} is absent (CI provides it)")
    return SHARED_DATA


def pytest_report_header(config):
    """Name the headless GL backends this machine offers, so a log says what the GL tiers ran on."""
    from runtime.platforms import get_platform
    from runtime.platforms.base import BackendUnavailableError

    found = []
    for name in ("egl", "osmesa"):
        platform = get_platform(name)
        try:
            ctx = platform.create_context()
        except BackendUnavailableError as exc:
            found.append(f"{name}: unavailable ({str(exc).splitlines()[0][:80]})")
            continue
        found.append(f"{name}: {ctx.info['GL_RENDERER']}, {ctx.info['GL_VERSION']}")
        platform.release(ctx)
    return "GL backends: " + "; ".join(found)
