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
