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


# ------------------------------------------------------------------------------- views, orbit, zoom

def _bust():
    """A head (a 100 x 200 x 100 mm box of points above the chin at y = 0) on shoulders (400 mm
    wide, below the chin), with a chin landmark: known regions for each view."""
    rng = np.random.default_rng(0)
    head = rng.uniform([-50, 0, -50], [50, 200, 50], size=(400, 3))
    shoulders = rng.uniform([-200, -150, -60], [200, -40, 60], size=(400, 3))
    chin = np.array([[0.0, 0.0, 50.0]])
    mean = np.r_[chin, head, shoulders]
    return mean, np.zeros((1, len(mean), 3)), {"gnathion": 0}


def test_head_view_frames_the_head_above_the_chin_and_full_the_whole_mesh():
    from runtime.camera import view_bounds

    mean, basis, landmarks = _bust()
    lo, hi = view_bounds("head", mean, basis, landmarks=landmarks)
    assert lo[1] >= -0.05 * 200 - 1e-9 and hi[1] <= 200 and abs(lo[0]) <= 50 and hi[0] <= 50  # no shoulder point
    full = view_bounds("full", mean, basis, landmarks=landmarks)
    np.testing.assert_allclose(full, articulation_bounds(mean, basis))
    upper = view_bounds("upper", mean, basis, landmarks=landmarks)
    assert upper[0][1] < -40 and upper[0][0] < -190      # the shoulders' top is in, the wide ones too
    # FDP 2.1 finds the chin as well; without any chin point the head view frames the whole mesh.
    np.testing.assert_allclose(view_bounds("head", mean, basis, fdp={"2.1": 0}), (lo, hi))
    np.testing.assert_allclose(view_bounds("head", mean, basis), full)


def test_the_head_region_grows_with_the_articulation():
    from runtime.camera import view_bounds

    mean, basis, landmarks = _bust()
    basis = np.zeros((1, len(mean), 3))
    basis[0, 0, 1] = -20.0  # the chin moves 20 mm down per SD
    lo, _ = view_bounds("head", mean, basis, landmarks=landmarks)
    assert lo[1] == pytest.approx(-40.0)  # +-2 SD


def test_orbit_turns_the_front_into_the_three_quarter_and_pitch_looks_from_above():
    from runtime.camera import orbit_direction

    np.testing.assert_allclose(orbit_direction("front", (45, 0)), orbit_direction("three_quarter"), atol=1e-12)
    np.testing.assert_allclose(orbit_direction("three_quarter", (45, 0)), orbit_direction("profile"), atol=1e-12)
    up = orbit_direction("front", (0, 30))
    np.testing.assert_allclose(up, [0, 0.5, np.sqrt(0.75)], atol=1e-12)
    camera = preset_camera("front", BOUNDS, orbit=(0, 30))
    assert camera.eye[1] > camera.target[1]  # above, looking down
    with pytest.raises(ValueError, match="pitch"):
        orbit_direction("front", (0, 85))


@pytest.mark.parametrize("orbit", [(0, 0), (30, 20), (-60, -10)])
def test_every_framed_point_projects_inside_the_fill_from_any_orbit(orbit):
    size = (320, 240)
    camera = preset_camera("front", BOUNDS, aspect=size[0] / size[1], orbit=orbit, fill=0.9)
    pixels = camera.project(corners(BOUNDS), size)
    assert pixels[:, 0].min() >= 0.05 * size[0] - 1e-6 and pixels[:, 0].max() <= 0.95 * size[0] + 1e-6
    assert pixels[:, 1].min() >= 0.05 * size[1] - 1e-6 and pixels[:, 1].max() <= 0.95 * size[1] + 1e-6
    # tight: some corner touches the fill's edge
    spread = np.abs(pixels - np.array(size) / 2) / (np.array(size) / 2)
    assert spread.max() == pytest.approx(0.9, abs=1e-6)


def test_zoom_two_doubles_the_image_of_the_box_and_keeps_the_eye():
    size = (256, 256)
    plain = preset_camera("front", BOUNDS)
    zoomed = preset_camera("front", BOUNDS, zoom=2.0)
    assert zoomed.eye == plain.eye and zoomed.fov_y < plain.fov_y
    centre = np.array(size) / 2
    ratio = (zoomed.project(corners(BOUNDS), size) - centre) / (plain.project(corners(BOUNDS), size) - centre)
    np.testing.assert_allclose(ratio, 2.0, rtol=1e-9)
    with pytest.raises(ValueError, match="zoom"):
        preset_camera("front", BOUNDS, zoom=20.0)


def test_a_box_turned_by_head_poses_stays_inside_the_frame_fitted_to_those_poses():
    from runtime.camera import posed_corners
    from runtime.pose import pose_matrix

    size = (256, 256)
    centre = 0.5 * (BOUNDS[0] + BOUNDS[1])
    poses = np.stack([pose_matrix(0, yaw, 0, 0, 0, 0, centre=centre) for yaw in (-40, 0, 40)]
                     + [pose_matrix(25, 0, 0, 0, 30, 0, centre=centre)])
    unposed = preset_camera("front", BOUNDS)
    posed = preset_camera("front", BOUNDS, poses=poses)
    points = posed_corners(BOUNDS, poses)
    assert points.shape == (32, 3)
    inside = posed.project(points, size)
    assert inside.min() >= 0.05 * 256 - 1e-6 and inside.max() <= 0.95 * 256 + 1e-6
    outside = unposed.project(points, size)
    assert outside.min() < 0.05 * 256 or outside.max() > 0.95 * 256  # the unposed fit would cut the head
