"""The neutral fit's deformation: places land on their targets, rigid motions cost no strain."""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from conformation.registration import StrainField
from conformation.registration import locate, place


def _dome(n=14):
    """A shallow dome over an n x n grid of (x, y) in mm, triangulated in the plane."""
    from scipy.spatial import Delaunay

    x, y = (a.ravel() for a in np.meshgrid(np.linspace(-40, 40, n), np.linspace(-40, 40, n)))
    return np.stack([x, y, 80 - 0.01 * (x ** 2 + y ** 2)], axis=1), Delaunay(np.stack([x, y], axis=1)).simplices


def _edge_ratios(a, b, f):
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    return np.linalg.norm(a[e[:, 0]] - a[e[:, 1]], axis=1) / np.linalg.norm(b[e[:, 0]] - b[e[:, 1]], axis=1)


def test_a_small_rotation_is_followed_without_stretching():
    v, f = _dome()
    field = StrainField(v, f)
    tri, bary, _ = locate(v, f, v[::9])
    theta = 0.01
    rot = np.array([[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]])
    d = place(v, f, tri, bary) @ rot.T + [1.0, -2.0, 0.5] - place(v, f, tri, bary)
    u, _ = field.solve(f, tri, bary, d)
    moved = v + u
    np.testing.assert_allclose(place(moved, f, tri, bary) - place(v, f, tri, bary), d, atol=0.02)
    # The whole dome turns and shifts as one: edge lengths kept within 0.3 % (the membrane and
    # rest terms resist the rotation a little).
    assert np.abs(np.log(_edge_ratios(moved, v, f))).max() < 3e-3


def test_conjugate_gradients_solve_the_full_system():
    v, f = _dome(8)
    field = StrainField(v, f, strain=1e-2, mu=1e-3, lam=1e-3, eps=1e-4)
    tri, bary, _ = locate(v, f, v[::5] + [0.0, 0.0, 0.3])
    d = np.random.default_rng(1).normal(scale=0.5, size=(len(tri), 3))
    u, steps = field.solve(f, tri, bary, d, rtol=1e-12)
    # The same energy assembled directly: (B3^T B3 + A) u = B3^T d.
    n = len(v)
    b = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(len(tri)), 3), f[tri].ravel())), shape=(len(tri), n))
    b3 = sp.kron(b, sp.identity(3)).tocsr()
    direct = spla.spsolve((field._coupled + b3.T @ b3).tocsc(), b3.T @ d.ravel()).reshape(n, 3)
    np.testing.assert_allclose(u, direct, atol=1e-6)
    assert steps > 0
    # Started from the answer it stops at once; the isotropic field is near it.
    _, again = field.solve(f, tri, bary, d, start=u)
    assert again <= 1
    near, _ = field.solve(f, tri, bary, d, iterate=False)
    assert np.abs(near - u).max() < 0.5 * np.abs(u).max()


def test_stretch_goes_where_the_places_ask_for_it():
    # Two places pulled apart along x on one side of the dome: the far side keeps its shape.
    v, f = _dome()
    tri, bary, _ = locate(v, f, np.array([[-30.0, -30.0, 80.0], [-10.0, -30.0, 80.0], [30.0, 30.0, 80.0]]))
    d = np.array([[-2.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    u, _ = StrainField(v, f).solve(f, tri, bary, d)
    moved = v + u
    np.testing.assert_allclose(place(moved, f, tri, bary) - place(v, f, tri, bary), d, atol=0.1)
    ratio = np.abs(np.log(_edge_ratios(moved, v, f)))
    centre = v[f].mean(axis=1)
    far = (centre[:, 0] > 10) & (centre[:, 1] > 10)
    near = (centre[:, 0] < -10) & (centre[:, 1] < -20)
    assert ratio.reshape(3, -1).T[far].max() < 0.25 * ratio.reshape(3, -1).T[near].max()
