"""The renderer's framing: ``view`` (head, upper, full), ``zoom``, ``orbit`` and ``frame_poses``
on the shipped example speaker (a real head and shoulders with landmarks)."""

import numpy as np
import pytest

from runtime.camera import box_corners, posed_corners, preset_camera
from runtime.gl.inputs import RendererError
from runtime.package import load_package
from runtime.pose import pose_matrix

SIZE = (128, 128)


@pytest.fixture(scope="module")
def example():
    return load_package("example")


def _drawn_rows(image):
    rows = np.flatnonzero(image[..., :3].max(axis=2).any(axis=1))  # black background
    return rows.min(), rows.max()


def test_the_head_view_fills_the_frame_with_the_head_and_full_keeps_the_whole_mesh(make_renderer, example):
    full = make_renderer(example, size=SIZE)
    head = make_renderer(example, size=SIZE, view="head")
    assert full.view == "full" and head.view == "head"
    # full is the preset as before: the articulation bounds of the whole mesh.
    legacy = preset_camera("front", full.bounds)
    assert full.camera == legacy
    chin = example.mean[[example.landmarks["gnathion"]]]
    top, _ = _drawn_rows(head.render({}))
    chin_row = head.camera.project(chin, SIZE)[0, 1]
    assert (chin_row - top) / SIZE[1] >= 0.6
    top_full, _ = _drawn_rows(full.render({}))
    assert (full.camera.project(chin, SIZE)[0, 1] - top_full) / SIZE[1] < 0.5
    # the head's box lies inside the frame; the whole mesh's does not
    assert np.all((head.camera.project(box_corners(head.view_region), SIZE) >= 0)
                  & (head.camera.project(box_corners(head.view_region), SIZE) <= 128))
    assert head.camera.project(box_corners(full.bounds), SIZE)[:, 1].max() > 128


def test_frame_poses_keeps_the_turned_head_whole_and_none_restores_the_still_framing(make_renderer, example):
    renderer = make_renderer(example, size=SIZE, view="head")
    still = renderer.camera
    centre = renderer.pose_centre
    poses = [pose_matrix(-20, yaw, 0, centre=centre) for yaw in (-35, 0, 35)]
    unposed_fit = renderer.camera.project(posed_corners(renderer.view_region, np.stack(poses)), SIZE)
    assert unposed_fit.min() < 0 or unposed_fit.max() > 128  # the still framing would cut it
    camera = renderer.frame_poses(poses)
    assert camera is renderer.camera and camera != still
    fitted = camera.project(posed_corners(renderer.view_region, np.stack(poses)), SIZE)
    assert fitted.min() >= 0 and fitted.max() <= 128
    top, _ = _drawn_rows(renderer.render({}, head_pose=poses[0]))
    assert top > 0  # the top of the skull is not cut
    assert renderer.frame_poses(None) == still and renderer.frame_poses([None]) == still


def test_zoom_and_orbit_move_the_preset_and_a_camera_is_used_as_given(make_renderer, example):
    plain = make_renderer(example, size=SIZE, view="head")
    zoomed = make_renderer(example, size=SIZE, view="head", zoom=2.0)
    assert zoomed.camera.eye == plain.camera.eye and zoomed.camera.fov_y < plain.camera.fov_y
    turned = make_renderer(example, size=SIZE, view="head", orbit=(45, 0))
    offset = np.subtract(turned.camera.eye, turned.camera.target)
    np.testing.assert_allclose(offset / np.linalg.norm(offset), [np.sqrt(0.5), 0, np.sqrt(0.5)], atol=1e-9)
    full = make_renderer(example, size=SIZE)
    assert full.frame_poses([pose_matrix(0, 30, 0, centre=full.pose_centre)]) == full.camera  # full keeps its fit
    with pytest.raises(RendererError, match="explicit Camera"):
        make_renderer(example, size=SIZE, camera=plain.camera, view="head")
    with pytest.raises(RendererError, match="view must be one of"):
        make_renderer(example, size=SIZE, view="face")
    with pytest.raises(RendererError, match="zoom"):
        make_renderer(example, size=SIZE, zoom=0.0)
