"""Transfer: the per-frame deformation follows the fleshpoints; regression recovers M and A."""

import numpy as np

from conformation.registration import FrameDeformer, locate, place
from conformation.speaker.transfer import regress_model, triangulate_fleshpoints


def _grid(n=12):
    x, y = np.meshgrid(np.linspace(-50, 50, n), np.linspace(-50, 50, n))
    v = np.stack([x.ravel(), y.ravel(), 100 - 0.005 * (x.ravel() ** 2 + y.ravel() ** 2)], axis=1)
    f = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            f += [[a, a + 1, a + n], [a + 1, a + n + 1, a + n]]
    return v, np.array(f)


def test_deformer_follows_a_translation_and_regression_is_exact():
    v, f = _grid()
    pts = v[::7] + [0.3, -0.2, 0.0]
    tri, bary, dist = locate(v, f, pts)
    assert dist.max() < 1.0
    deformer = FrameDeformer(v, f, tri, bary, mu=0.5, eps=1e-6)
    alpha = np.array([[0.0], [1.0], [-2.0]])
    d = alpha[:, :, None] * np.array([0.0, 2.0, 0.0])        # every point up 2 mm per unit
    u = deformer.displacements(np.broadcast_to(d, (3, len(pts), 3)))
    np.testing.assert_allclose(place(v + u, f, tri, bary) - place(v, f, tri, bary),
                               np.broadcast_to(d, (3, len(pts), 3)), atol=0.02)
    mean, basis, _rms = regress_model(v + u, alpha)
    np.testing.assert_allclose(mean, v, atol=1e-6)
    np.testing.assert_allclose(basis[0, :, 1], 2.0, atol=0.05)


def test_triangulation_covers_the_points():
    v, _ = _grid(8)
    faces = triangulate_fleshpoints(v)
    assert len(np.unique(faces)) == len(v) and len(faces) >= len(v)
