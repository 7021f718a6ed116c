"""The phantom turned by a head pose on the GPU against pyrender drawing the numpy-posed mesh."""

import dataclasses

import numpy as np
import pytest

from render.reference import ReferenceRenderer, depth_agreement, silhouette_iou
from runtime.camera import preset_camera
from runtime.pose import apply_pose, pose_matrix
from runtime.renderer import Renderer

pytestmark = [pytest.mark.render, pytest.mark.gl]

POSES = [(20.0, 35.0, -10.0, 5.0, -8.0, 12.0), (-25.0, -50.0, 15.0, 0.0, 0.0, 0.0)]


def posed(package, pose):
    rotation = pose[:3, :3]
    return dataclasses.replace(package, mean=apply_pose(package.mean, pose).astype(np.float32),
                               basis=(package.basis @ rotation.T).astype(np.float32))


@pytest.mark.parametrize("angles", POSES)
def test_a_posed_head_matches_pyrender_on_the_numpy_posed_mesh(phantom, backend, angles):
    size = (160, 160)
    # The face alone: pyrender draws the package's face mesh (the organs have their own tests).
    with Renderer(phantom, size=size, camera="three_quarter", backend=backend, organs=False) as ours:
        pose = pose_matrix(*angles, centre=ours.pose_centre)
        alpha = phantom.alpha_vector({"jaw_open": 1.5, "lip_round": -1.0})
        depth = ours.render_depth(alpha, head_pose=pose)
        camera = ours.camera
    assert camera == preset_camera("three_quarter", ours.bounds)  # framing from the unposed bounds
    # One pyrender renderer at a time: deleting one terminates the EGL display they share.
    with ReferenceRenderer(posed(phantom, pose), size=size, camera=camera) as reference:
        _, expected = reference.render(alpha)
    # Guard: the inverse rotation (a convention flipped somewhere) must not agree.
    with ReferenceRenderer(posed(phantom, np.linalg.inv(pose)), size=size, camera=camera) as wrong:
        _, flipped = wrong.render(alpha)
    assert silhouette_iou(depth, expected) >= 0.99
    assert depth_agreement(depth, expected) <= 0.005
    assert silhouette_iou(depth, flipped) < 0.99 or depth_agreement(depth, flipped) > 0.005
