"""The head pose on the GPU against the numpy-posed mesh (runtime.pose.pose_matrix)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from runtime.pose import PoseError, apply_pose, pose_matrix

pytestmark = pytest.mark.gl

ALPHA = np.array([2.5, -1.0, 0.5, 1.0, -0.5, 0.3])  # jaw open: the sphere is no longer symmetric


def posed_package(package, pose):
    """The package with M and every A_k posed in numpy: P'(alpha) = pose(P(alpha))."""
    rotation = pose[:3, :3]
    return dataclasses.replace(package, mean=apply_pose(package.mean, pose).astype(np.float32),
                               basis=(package.basis @ rotation.T).astype(np.float32))


@pytest.mark.parametrize("angles", [(25.0, -35.0, 10.0, 6.0, -4.0, 9.0), (-15.0, 60.0, -20.0, 0.0, 0.0, 0.0)])
def test_gpu_pose_equals_the_numpy_posed_mesh(make_renderer, package, angles):
    gpu = make_renderer(package, size=(96, 96), samples=0)
    pose = pose_matrix(*angles, centre=gpu.pose_centre)
    # The same camera (fitted to the unposed mesh) looking at the mesh posed in numpy.
    cpu = make_renderer(posed_package(package, pose), size=(96, 96), samples=0, camera=gpu.camera)
    depth, expected = gpu.render_depth(ALPHA, head_pose=pose), cpu.render_depth(ALPHA)
    covered = np.isfinite(depth) & np.isfinite(expected)
    assert np.mean(np.isfinite(depth) != np.isfinite(expected)) < 0.002  # edge pixels at most
    assert np.abs(depth[covered] - expected[covered]).max() < 0.05  # mm, float32 rounding
    # Colours too: normals rotate with the pose, the light stays with the camera.
    image, reference = gpu.render(ALPHA, head_pose=pose), cpu.render(ALPHA)
    difference = np.abs(image.astype(int) - reference.astype(int)).max(axis=-1)
    assert np.mean(difference > 2) < 0.005
    # Not vacuous: the pose moves the head in the image.
    assert np.mean(np.any(gpu.render(ALPHA) != image, axis=-1)) > 0.2


def test_identity_pose_is_no_pose(make_renderer, package):
    renderer = make_renderer(package, size=(64, 64))
    np.testing.assert_array_equal(renderer.render(ALPHA, head_pose=np.eye(4)), renderer.render(ALPHA))
    np.testing.assert_array_equal(renderer.render_depth(ALPHA, head_pose=np.eye(4)), renderer.render_depth(ALPHA))


def test_the_camera_stays_and_sees_the_head_moved(make_renderer, plain_package):
    renderer = make_renderer(plain_package, size=(64, 64), camera="front")
    camera = renderer.camera
    rest = renderer.render_depth(np.zeros(6))
    moved = renderer.render_depth(np.zeros(6), head_pose=pose_matrix(x_mm=30.0, y_mm=20.0))
    assert renderer.camera == camera
    cols = lambda depth: np.nonzero(np.isfinite(depth).any(axis=0))[0]  # noqa: E731
    rows = lambda depth: np.nonzero(np.isfinite(depth).any(axis=1))[0]  # noqa: E731
    # Front camera: +x (the subject's left) is image right, +y is up (toward row 0).
    assert cols(moved).mean() > cols(rest).mean() + 3
    assert rows(moved).mean() < rows(rest).mean() - 2
    # Toward the camera (+z): nearer.
    closer = renderer.render_depth(np.zeros(6), head_pose=pose_matrix(z_mm=25.0))
    assert np.nanmin(np.where(np.isfinite(closer), closer, np.nan)) < np.nanmin(np.where(np.isfinite(rest), rest, np.nan)) - 20


def test_draw_into_a_host_framebuffer_with_a_pose_equals_render(gl_context, make_renderer, package):
    renderer = make_renderer(package, size=(48, 40), samples=0)
    pose = pose_matrix(10.0, 20.0, -5.0, 3.0, 0.0, 0.0, centre=renderer.pose_centre)
    expected = renderer.render(ALPHA, head_pose=pose)
    host = gl_context.simple_framebuffer((48, 40), components=3)
    try:
        renderer.draw(ALPHA, framebuffer=host, head_pose=pose)
        image = np.frombuffer(host.read(components=3), dtype=np.uint8).reshape(40, 48, 3)[::-1]
    finally:
        for attachment in (*host.color_attachments, host.depth_attachment):
            attachment.release()
        host.release()
    np.testing.assert_array_equal(image, expected)


def test_a_non_rigid_pose_is_refused(make_renderer, package):
    renderer = make_renderer(package, size=(16, 16))
    with pytest.raises(PoseError, match="head_pose"):
        renderer.render(ALPHA, head_pose=np.diag([2.0, 2.0, 2.0, 1.0]))
    with pytest.raises(PoseError, match="shape"):
        renderer.render_depth(ALPHA, head_pose=np.eye(3))
    with pytest.raises(PoseError):
        renderer.draw(ALPHA, head_pose=np.full((4, 4), np.inf))
