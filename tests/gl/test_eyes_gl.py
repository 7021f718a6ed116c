"""Eye organs on the GPU against the numpy reference: gaze and blink move them where numpy puts them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from runtime.organs import organ_vertices
from runtime.package import Organ, RigidMotion, RigidStep
from runtime.camera import Camera
from runtime.pose import pose_matrix

pytestmark = pytest.mark.gl

X, Y = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
CAMERA = Camera(eye=(60.0, 40.0, 700.0), target=(0.0, 0.0, 60.0), fov_y=30.0, near=50.0, far=2000.0)


def box(centre, half):
    """A closed box, outward, 12 triangles."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                      [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int32)
    return (np.asarray(centre) + half * corners).astype(np.float32), faces


def same_depth(a, b):
    both = np.isfinite(a) & np.isfinite(b)
    mismatch = np.isfinite(a) != np.isfinite(b)
    assert mismatch.mean() < 0.003, f"{mismatch.sum()} pixels covered in one image only"
    assert np.median(np.abs(a[both] - b[both])) < 0.01 and np.percentile(np.abs(a[both] - b[both]), 99) < 0.5


def baked(package, alpha, organs, eyes):
    """The face and the organs at alpha and the eye channels as one static mesh, placed by numpy."""
    parts = [package.articulate(alpha)] + [organ_vertices(o, alpha, package.parameter_names, eyes) for o in organs]
    faces, offset = [package.faces], package.n_vertices
    for organ, part in zip(organs, parts[1:]):
        faces.append(organ.faces + offset)
        offset += len(part)
    mean = np.concatenate(parts).astype(np.float32)
    return dataclasses.replace(package, mean=mean, basis=np.zeros((package.n_parameters, len(mean), 3), np.float32),
                               faces=np.concatenate(faces).astype(np.int32), uv=np.zeros((len(mean), 2), np.float32),
                               textures=None, organs=[])


@pytest.mark.parametrize("eyes", [None, {"gaze_yaw": 20.0}, {"gaze_pitch": -15.0, "gaze_yaw": -10.0},
                                  {"blink": 1.0}, {"blink": 0.4, "gaze_yaw": 30.0}])
def test_organs_that_follow_eye_channels_are_drawn_where_numpy_puts_them(make_renderer, plain_package, eyes):
    # A box away from the mouth (not scissored to it), turned by gaze about a centre in front of
    # it, and a second one by blink: what the phantom's eyeballs and lids are.
    centre = np.array([30.0, 40.0, 110.0])
    vertices, faces = box(centre + (0.0, 0.0, 14.0), 9.0)
    eyeball = Organ("eye_l", vertices, faces, RigidMotion(pivot=centre, steps=[
        RigidStep("gaze_pitch", axis=X, degrees_per_sd=1.0), RigidStep("gaze_yaw", axis=Y, degrees_per_sd=1.0)]),
        colour=(0.9, 0.9, 0.9))
    vertices, faces = box(centre + (-25.0, 0.0, 18.0), 7.0)
    lid = Organ("upper_lid_l", vertices, faces, RigidMotion(pivot=centre + (-25.0, 0.0, 0.0), steps=[
        RigidStep("blink", axis=X, degrees_per_sd=40.0, range=(0.0, 1.0))]), colour=(0.8, 0.6, 0.5))
    package = dataclasses.replace(plain_package, organs=[eyeball, lid])
    alpha = np.zeros(package.n_parameters)
    pose = pose_matrix(4.0, -10.0, 3.0, 5.0, -3.0, 8.0, centre=(0.0, 0.0, 0.0))
    for head_pose in (None, pose):
        got = make_renderer(package, size=(96, 96), camera=CAMERA).render_depth(alpha, head_pose=head_pose, eyes=eyes)
        want = make_renderer(baked(package, alpha, [eyeball, lid], eyes), size=(96, 96), camera=CAMERA).render_depth(
            alpha, head_pose=head_pose)
        same_depth(got, want)
    # The channels moved something: gaze or blink changes the picture.
    if eyes:
        rest = make_renderer(package, size=(96, 96), camera=CAMERA).render_depth(alpha)
        moved = make_renderer(package, size=(96, 96), camera=CAMERA).render_depth(alpha, eyes=eyes)
        both = np.isfinite(rest) & np.isfinite(moved)
        assert np.sum(np.isfinite(rest) != np.isfinite(moved)) + np.sum(np.abs(rest[both] - moved[both]) > 0.5) > 10


def test_an_unknown_eye_channel_is_refused(make_renderer, plain_package):
    from runtime.pose import PoseError

    renderer = make_renderer(plain_package, size=(32, 32))
    with pytest.raises(PoseError, match="unknown eye channel 'wink'"):
        renderer.render(np.zeros(plain_package.n_parameters), eyes={"wink": 1.0})
    with pytest.raises(PoseError, match="finite"):
        renderer.render(np.zeros(plain_package.n_parameters), eyes={"blink": float("nan")})
