"""The exact normal polynomial (runtime.geometry.normals) against runtime.geometry.model.vertex_normals."""

import numpy as np
import pytest

from runtime.geometry import model
from runtime.geometry.normals import evaluate_normals, n_normal_terms, normal_coefficients


def random_mesh(rng, n_vertices=60, n_faces=100, n_params=6):
    mean = rng.normal(size=(n_vertices, 3)) * 50.0
    basis = rng.normal(size=(n_params, n_vertices, 3)) * 5.0
    faces = np.array([rng.choice(n_vertices, 3, replace=False) for _ in range(n_faces)])
    return mean, basis, faces


def test_term_count():
    assert [n_normal_terms(p) for p in (0, 1, 2, 6)] == [1, 3, 6, 28]


@pytest.mark.parametrize("n_params", [1, 2, 6])
def test_polynomial_equals_vertex_normals(n_params):
    rng = np.random.default_rng(n_params)
    mean, basis, faces = random_mesh(rng, n_params=n_params)
    coefficients = normal_coefficients(mean, basis, faces)
    assert coefficients.shape == (60, n_normal_terms(n_params), 3)
    for _ in range(5):
        alpha = rng.uniform(-3, 3, size=n_params)
        expected = model.vertex_normals(model.articulate(mean, basis, alpha), faces)
        np.testing.assert_allclose(evaluate_normals(coefficients, alpha), expected, atol=1e-9)


def test_unnormalised_polynomial_is_the_face_cross_product_sum():
    # One triangle: the polynomial at alpha must be exactly cross(e1, e2) at every corner.
    rng = np.random.default_rng(3)
    mean = rng.normal(size=(3, 3))
    basis = rng.normal(size=(2, 3, 3))
    faces = np.array([[0, 1, 2]])
    coefficients = normal_coefficients(mean, basis, faces)
    alpha = np.array([0.7, -1.3])
    p = model.articulate(mean, basis, alpha)
    cross = np.cross(p[1] - p[0], p[2] - p[0])
    monomials = np.array([1.0, alpha[0], alpha[1], alpha[0] ** 2, alpha[0] * alpha[1], alpha[1] ** 2])
    for corner in range(3):
        np.testing.assert_allclose(monomials @ coefficients[corner], cross, atol=1e-12)


def test_isolated_vertex_gets_the_fallback_normal():
    rng = np.random.default_rng(4)
    mean, basis, faces = random_mesh(rng, n_vertices=10, n_faces=5, n_params=2)
    mean = np.vstack([mean, [[0.0, 0.0, 0.0]]])
    basis = np.concatenate([basis, np.zeros((2, 1, 3))], axis=1)
    normals = evaluate_normals(normal_coefficients(mean, basis, faces), np.array([1.0, 2.0]))
    np.testing.assert_array_equal(normals[-1], [0.0, 0.0, 1.0])
