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


@pytest.fixture(scope="session")
def small_phantom_session(tmp_path_factory):
    """A 16-frame phantom session (seed 1, 60 face points, no photos or textures): the builder's
    input-error tests edit copies of its session.toml."""
    from conformation.phantom.head import make_phantom
    from conformation.phantom.session import write_phantom_session

    root = tmp_path_factory.mktemp("small_session")
    write_phantom_session(root, 1, n_frames=16, n_face=60, with_textures=False, phantom=make_phantom(1, texture_size=32),
                          photos=False)
    return root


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
