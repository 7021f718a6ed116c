"""Another mesh drawn with the head: own vertices, own transform, own colour, depth-tested."""

from __future__ import annotations

import numpy as np
import pytest

from runtime.pose import pose_matrix
from runtime.gl.surface import RigidSurface

pytestmark = pytest.mark.gl

RED = (1.0, 0.0, 0.0)


def cube(centre, half):
    """24 vertices (4 per side, each with the side's normal), 12 CCW triangles seen from outside."""
    vertices, normals, faces = [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            normal = np.zeros(3)
            normal[axis] = sign
            u, v = np.eye(3)[(axis + 1) % 3], np.eye(3)[(axis + 2) % 3]
            if sign < 0:
                u, v = v, u  # keep (u, v, normal) right-handed: CCW from outside
            base = len(vertices)
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                vertices.append(np.asarray(centre) + half * (normal + a * u + b * v))
                normals.append(normal)
            faces += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return np.array(vertices), np.array(normals), np.array(faces, dtype=np.int32)


def follow_the_head(frame):
    return np.eye(4) if frame.head_pose is None else frame.head_pose


def attach_cube(renderer, centre, half=20.0):
    vertices, normals, faces = cube(centre, half)
    return renderer.attach(lambda ctx: RigidSurface(ctx, vertices, normals, faces, RED, follow_the_head))


def red(image):
    r, g, b = (image[..., c].astype(int) for c in range(3))
    return (r > 80) & (g < r // 3) & (b < r // 3)


def test_cube_winding_is_outward():
    vertices, normals, faces = cube((0.0, 0.0, 0.0), 1.0)
    tri = vertices[faces]
    face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.einsum("fc,fc->f", face_normals, normals[faces[:, 0]]) > 0)


def test_a_mesh_in_front_of_the_head_is_drawn_over_it(make_renderer, plain_package):
    renderer = make_renderer(plain_package, size=(96, 96))
    before = renderer.render(np.zeros(6))
    assert not red(before).any()  # the skin colour is not red
    attach_cube(renderer, (0.0, 0.0, 130.0))
    image = renderer.render(np.zeros(6))
    covered = red(image)
    # Where the cube projects (its front face, the nearest), the image is the cube's colour.
    corners, _, _ = cube((0.0, 0.0, 130.0), 20.0)
    pixels = renderer.camera.project(corners, renderer.size)
    (c0, r0), (c1, r1) = pixels.min(axis=0), pixels.max(axis=0)
    rows, cols = np.nonzero(covered)
    assert rows.min() >= r0 - 1 and rows.max() <= r1 + 1 and cols.min() >= c0 - 1 and cols.max() <= c1 + 1
    assert covered.sum() > 0.5 * (r1 - r0) * (c1 - c0)
    # Outside the cube's box the head is drawn as before.
    outside = np.ones(covered.shape, bool)
    outside[int(r0) - 2:int(r1) + 3, int(c0) - 2:int(c1) + 3] = False
    np.testing.assert_array_equal(image[outside], before[outside])


def test_a_mesh_behind_the_head_is_hidden_by_the_depth_test(make_renderer, plain_package):
    renderer = make_renderer(plain_package, size=(64, 64))
    before = renderer.render(np.zeros(6))
    attach_cube(renderer, (0.0, 0.0, -130.0))
    np.testing.assert_array_equal(renderer.render(np.zeros(6)), before)


def test_the_mesh_moves_with_its_own_transform(make_renderer, plain_package):
    renderer = make_renderer(plain_package, size=(96, 96))
    attach_cube(renderer, (0.0, 0.0, 130.0))
    rest = np.nonzero(red(renderer.render(np.zeros(6))))[1].mean()
    moved = np.nonzero(red(renderer.render(np.zeros(6), head_pose=pose_matrix(x_mm=25.0))))[1].mean()
    assert moved > rest + 5  # +x is image right in the front view: the cube follows the head
