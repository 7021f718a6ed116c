"""Exact vertex normals of the articulated face as a quadratic polynomial in alpha.

Positions are affine in alpha, ``p_v(alpha) = M_v + sum_k alpha_k A_kv`` (Eq. 4), so each
triangle edge is affine in alpha and each face cross product is quadratic in alpha. The
area-weighted (unnormalised) vertex normal is a sum of face cross products, hence

    n_v(alpha) = c0_v + sum_k alpha_k c_kv + sum_{k<=l} alpha_k alpha_l c_klv      (exact)

With P parameters there are ``1 + P + P(P+1)/2`` vec3 coefficients per vertex (28 for P=6).
The vertex shader evaluates this polynomial and normalises it; the result equals
``runtime.geometry.model.vertex_normals(articulate(M, A, alpha), faces)`` up to float32 rounding.
"""

from __future__ import annotations

import numpy as np


def n_normal_terms(n_parameters):
    """Number of vec3 coefficients per vertex: ``1 + P + P(P+1)/2``."""
    p = int(n_parameters)
    return 1 + p + p * (p + 1) // 2


def quadratic_pairs(n_parameters):
    """The (k, l) pairs with ``k <= l`` in coefficient order (row-major upper triangle).

    Returns
    -------
    list of (int, int)
    """
    return [(k, l) for k in range(n_parameters) for l in range(k, n_parameters)]


def normal_coefficients(mean, basis, faces):
    """Coefficients of the exact unnormalised vertex normal polynomial.

    Parameters
    ----------
    mean : (V, 3) float array
        M, millimetres.
    basis : (P, V, 3) float array
        A.
    faces : (F, 3) int array
        Counter-clockwise triangles seen from outside.

    Returns
    -------
    (V, T, 3) float64 array, ``T = n_normal_terms(P)``
        ``[:, 0]`` is c0, ``[:, 1 + k]`` is c_k, then c_kl for the pairs of
        :func:`quadratic_pairs` in order. Units mm^2 (twice an area), so that the
        polynomial equals the sum of face cross products of ``runtime.geometry.model.vertex_normals``.
    """
    mean = np.asarray(mean, dtype=np.float64)
    basis = np.asarray(basis, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n_vertices = mean.shape[0]
    n_params = basis.shape[0]
    # Edges e1 = p1 - p0, e2 = p2 - p0, each affine in alpha: e = E_0 + sum_k alpha_k E_k.
    # Index 0 of the leading axis is the constant part, 1 + k the part of alpha_k.
    stacked = np.concatenate([mean[None], basis], axis=0)[:, faces]  # (1+P, F, 3 corners, 3)
    e1 = stacked[:, :, 1] - stacked[:, :, 0]  # (1+P, F, 3)
    e2 = stacked[:, :, 2] - stacked[:, :, 0]
    terms = [np.cross(e1[0], e2[0])]
    # Linear in alpha_k: cross(E1_0, E2_k) + cross(E1_k, E2_0).
    terms += [np.cross(e1[0], e2[1 + k]) + np.cross(e1[1 + k], e2[0]) for k in range(n_params)]
    # Quadratic: alpha_k alpha_l (k < l) collects both orders; k == l appears once.
    for k, l in quadratic_pairs(n_params):
        c = np.cross(e1[1 + k], e2[1 + l])
        if k != l:
            c = c + np.cross(e1[1 + l], e2[1 + k])
        terms.append(c)
    per_face = np.stack(terms, axis=1)  # (F, T, 3)
    n_terms = per_face.shape[1]
    # Scatter-add every face's coefficients to its three corners (bincount per column: much
    # faster than np.add.at for (F, T*3) values).
    corners = faces.ravel()
    values = np.repeat(per_face.reshape(len(faces), n_terms * 3), 3, axis=0)
    out = np.empty((n_vertices, n_terms * 3))
    for column in range(n_terms * 3):
        out[:, column] = np.bincount(corners, weights=values[:, column], minlength=n_vertices)
    return out.reshape(n_vertices, n_terms, 3)


def evaluate_normals(coefficients, alpha):
    """Evaluate the normal polynomial at alpha and normalise, as the vertex shader does.

    Parameters
    ----------
    coefficients : (V, T, 3) float array
        From :func:`normal_coefficients`.
    alpha : (P,) float array

    Returns
    -------
    (V, 3) float64 array
        Unit normals; ``(0, 0, 1)`` where the polynomial vanishes (as
        ``runtime.geometry.model.vertex_normals`` does for vertices with no or only degenerate faces).
    """
    coefficients = np.asarray(coefficients, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    n_params = alpha.shape[0]
    if coefficients.shape[1] != n_normal_terms(n_params):
        raise ValueError(
            f"coefficients must have {n_normal_terms(n_params)} terms for P={n_params}, "
            f"got {coefficients.shape[1]}"
        )
    pairs = quadratic_pairs(n_params)
    # monomials: [1, alpha_k..., alpha_k alpha_l (k <= l)...]
    monomials = np.concatenate([[1.0], alpha, [alpha[k] * alpha[l] for k, l in pairs]])
    normals = np.einsum("t,vtc->vc", monomials, coefficients)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    safe = length[:, 0] > 1e-20
    normals[safe] /= length[safe]
    normals[~safe] = (0.0, 0.0, 1.0)
    return normals
