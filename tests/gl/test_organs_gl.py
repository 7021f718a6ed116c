"""Organs on the GPU against the numpy reference: where they are drawn, their materials, culling."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from runtime.camera import Camera
from runtime.pose import pose_matrix
from runtime.organs import organ_vertices
from runtime.package import LinearMotion, Organ, RigidMotion, RigidStep

pytestmark = pytest.mark.gl

X, Z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
CAMERA = Camera(eye=(60.0, 40.0, 700.0), target=(0.0, 0.0, 60.0), fov_y=30.0, near=50.0, far=2000.0)


def box(centre, half):
    """A closed box, outward, 12 triangles."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                      [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int32)
    return (np.asarray(centre) + half * corners).astype(np.float32), faces


def jaw(degrees=8.0, advance=6.0):
    return RigidMotion(pivot=np.array([0.0, -20.0, 40.0]), steps=[
        RigidStep("jaw_open", axis=X, degrees_per_sd=degrees, range=(0.0, 3.0)),
        RigidStep("lip_round", axis=np.array([0.0, 1.0, 0.0]), degrees_per_sd=5.0),
        RigidStep("jaw_advance", axis=X, translation_mm_per_sd=advance * Z)])


def baked(package, alpha, organs):
    """The face and the organs at alpha as one static face mesh, as numpy places them."""
    alpha = np.asarray(alpha, dtype=np.float64)
    parts = [package.articulate(alpha)] + [organ_vertices(o, alpha, package.parameter_names) for o in organs]
    faces = [package.faces]
    offset = package.n_vertices
    for organ, part in zip(organs, parts[1:]):
        faces.append(organ.faces + offset)
        offset += len(part)
    mean = np.concatenate(parts).astype(np.float32)
    return dataclasses.replace(package, mean=mean, basis=np.zeros((package.n_parameters, len(mean), 3), np.float32),
                               faces=np.concatenate(faces).astype(np.int32), uv=np.zeros((len(mean), 2), np.float32),
                               textures=None, organs=[])


def same_depth(a, b):
    both = np.isfinite(a) & np.isfinite(b)
    mismatch = np.isfinite(a) != np.isfinite(b)
    assert mismatch.mean() < 0.003, f"{mismatch.sum()} pixels covered in one image only"
    assert np.median(np.abs(a[both] - b[both])) < 0.01 and np.percentile(np.abs(a[both] - b[both]), 99) < 0.5


@pytest.mark.parametrize("alpha", [[0, 0, 0, 0, 0, 0], [2.5, 0, 0, 0, 1.0, 0], [-1.0, 1.5, 0, 0, -2.0, 0]])
def test_a_rigid_organ_is_drawn_where_numpy_puts_it(make_renderer, plain_package, alpha):
    vertices, faces = box((0.0, -30.0, 130.0), 18.0)
    organ = Organ("lower_teeth", vertices, faces, jaw(), colour=(0.9, 0.9, 0.9))
    package = dataclasses.replace(plain_package, organs=[organ])
    pose = pose_matrix(4.0, -10.0, 3.0, 5.0, -3.0, 8.0, centre=(0.0, 0.0, 0.0))
    for head_pose in (None, pose):
        got = make_renderer(package, size=(96, 96), camera=CAMERA).render_depth(alpha, head_pose=head_pose)
        want = make_renderer(baked(package, alpha, [organ]), size=(96, 96), camera=CAMERA).render_depth(
            np.zeros(6), head_pose=head_pose)
        same_depth(got, want)
        # The organ is in view and in front of the sphere (the comparison is about it).
        assert np.nanmin(got) < CAMERA.eye[2] - 130.0


def test_a_linear_organ_is_articulated_as_numpy_does(make_renderer, plain_package):
    vertices, faces = box((20.0, 10.0, 125.0), 15.0)
    rng = np.random.default_rng(1)
    basis = rng.normal(scale=3.0, size=(6, len(vertices), 3)).astype(np.float32)
    organ = Organ("tongue", vertices, faces, LinearMotion(basis=basis), colour=(0.8, 0.4, 0.4))
    package = dataclasses.replace(plain_package, organs=[organ])
    for alpha in ([0, 0, 0, 0, 0, 0], [1.5, -2.0, 0.5, 1.0, 0.0, -1.0]):
        got = make_renderer(package, size=(96, 96), camera=CAMERA).render_depth(alpha)
        want = make_renderer(baked(package, alpha, [organ]), size=(96, 96), camera=CAMERA).render_depth(np.zeros(6))
        same_depth(got, want)


def centre_pixel_of(renderer, point):
    """Image (row, column) of a head-frame point."""
    view = renderer.camera.view_matrix()
    proj = renderer.camera.projection_matrix(renderer.size[0] / renderer.size[1])
    clip = proj @ view @ np.append(point, 1.0)
    ndc = clip[:2] / clip[3]
    width, height = renderer.size
    return int((1 - ndc[1]) / 2 * height), int((ndc[0] + 1) / 2 * width)


@pytest.mark.parametrize("texture", [False, True])
def test_each_organ_has_its_own_material(make_renderer, plain_package, texture):
    vertices, faces = box((0.0, 0.0, 140.0), 20.0)
    if texture:
        organ = Organ("upper_teeth", vertices, faces, RigidMotion(pivot=np.zeros(3)),
                      uv=np.full((8, 2), 0.5, np.float32), texture=np.full((4, 4, 3), (250, 20, 20), np.uint8))
    else:
        organ = Organ("upper_teeth", vertices, faces, RigidMotion(pivot=np.zeros(3)), colour=(0.05, 0.9, 0.1))
    renderer = make_renderer(dataclasses.replace(plain_package, organs=[organ]), size=(64, 64), camera=CAMERA)
    row, col = centre_pixel_of(renderer, np.array([0.0, 0.0, 160.0]))
    r, g, b = renderer.render(np.zeros(6))[row, col].astype(int)
    assert (r > 3 * g and r > 3 * b) if texture else (g > 3 * r and g > 3 * b)
    without = make_renderer(dataclasses.replace(plain_package, organs=[organ]), size=(64, 64), camera=CAMERA,
                            organs=False).render(np.zeros(6))[row, col].astype(int)
    assert np.abs(without - [r, g, b]).sum() > 60


def test_an_inward_organ_shows_only_its_far_wall_even_without_face_culling(make_renderer, plain_package):
    from conformation.organs.meshes import ellipsoid

    cavity = ellipsoid((0.0, 0.0, 150.0), (30.0, 25.0, 35.0), segments=24, rings=14).flipped()
    organ = Organ("mouth_cavity", cavity.vertices.astype(np.float32), cavity.faces, RigidMotion(pivot=np.zeros(3)),
                  colour=(0.3, 0.1, 0.1))
    front = Camera(eye=(0.0, 0.0, 900.0), target=(0.0, 0.0, 0.0), near=50.0, far=2000.0)
    renderer = make_renderer(dataclasses.replace(plain_package, organs=[organ]), size=(65, 65), camera=front,
                             cull_back_faces=False)
    depth = renderer.render_depth(np.zeros(6))
    # On the axis, the far pole (z = 115) is drawn, not the near one (z = 185).
    assert depth[32, 32] == pytest.approx(900.0 - 115.0, abs=0.5)
