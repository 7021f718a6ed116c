"""Camera maths: look-at, projection and the presets' framing (known answers)."""

import numpy as np
import pytest

from runtime.camera import Camera, articulation_bounds, preset_camera

BOUNDS = (np.array([-80.0, -120.0, -100.0]), np.array([80.0, 100.0, 110.0]))


def corners(bounds):
    lo, hi = bounds
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def test_view_matrix_maps_eye_to_origin_and_target_to_minus_z():
    camera = Camera(eye=(10.0, 20.0, 500.0), target=(10.0, 20.0, 0.0))
    view = camera.view_matrix()
    np.testing.assert_allclose(view @ [10, 20, 500, 1], [0, 0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(view @ [10, 20, 0, 1], [0, 0, -500, 1], atol=1e-12)
    np.testing.assert_allclose(view[:3, :3] @ view[:3, :3].T, np.eye(3), atol=1e-12)


def test_project_puts_target_at_image_centre_and_up_at_the_top():
    camera = Camera(eye=(0.0, 0.0, 500.0), target=(0.0, 0.0, 0.0))
    pixels = camera.project([[0, 0, 0], [0, 50, 0], [50, 0, 0]], (200, 100))
    np.testing.assert_allclose(pixels[0], [100, 50])
    assert pixels[1, 1] < 50  # +y (up) is toward row 0
    assert pixels[2, 0] > 100  # +x is image right in the front view


@pytest.mark.parametrize("name, direction", [
    ("front", (0, 0, 1)), ("three_quarter", (np.sqrt(0.5), 0, np.sqrt(0.5))), ("profile", (1, 0, 0)),
])
def test_preset_direction_and_tight_framing(name, direction):
    size = (320, 240)
    camera = preset_camera(name, BOUNDS, aspect=size[0] / size[1], fill=0.9)
    centre = 0.5 * (BOUNDS[0] + BOUNDS[1])
    offset = np.subtract(camera.eye, centre)
    np.testing.assert_allclose(offset / np.linalg.norm(offset), direction, atol=1e-12)
    pixels = camera.project(corners(BOUNDS), size)
    # Every corner inside the image, and the box touches 90 % of the width or height.
    half = np.array(size) / 2
    reach = np.abs(pixels - half).max(axis=0) / half
    assert reach.max() == pytest.approx(0.9, abs=1e-9)
    assert np.all(reach <= 0.9 + 1e-9)
    assert camera.near < np.linalg.norm(offset) - np.linalg.norm(BOUNDS[1] - BOUNDS[0]) / 2


def test_articulation_bounds_include_the_modes():
    mean = np.zeros((2, 3))
    basis = np.array([[[0.0, -10.0, 0.0], [0.0, 0.0, 0.0]]])
    lo, hi = articulation_bounds(mean, basis, extent=2.0)
    np.testing.assert_allclose(lo, [0, -20, 0])
    np.testing.assert_allclose(hi, [0, 20, 0])


def test_bad_cameras_are_refused():
    with pytest.raises(ValueError, match="coincide"):
        Camera(eye=(0, 0, 1), target=(0, 0, 1))
    with pytest.raises(ValueError, match="parallel"):
        Camera(eye=(0, 0, 1), target=(0, 0, 0), up=(0, 0, 1))
    with pytest.raises(ValueError, match="near < far"):
        Camera(eye=(0, 0, 1), target=(0, 0, 0), near=5, far=1)
    with pytest.raises(ValueError, match="preset"):
        preset_camera("top", BOUNDS)
