"""The articulated face model in pure numpy: the reference for the GPU path.

Every function here is the specification that the shaders in ``runtime/shaders`` are tested
against (``tests/gl``). Conventions follow docs/ARCHITECTURE.md ("Conventions"): millimetres,
float32 storage, alpha in units of the speaker's standard deviation.
"""

from __future__ import annotations

import numpy as np

TEXTURE_MODES = ("none", "linear", "convex")


def articulate(mean, basis, alpha):
    """Shape of the face at one or many parameter vectors (Eq. 4 of the method).

    ``P(alpha) = M + sum_k alpha_k A_k``

    Parameters
    ----------
    mean : (V, 3) float array
        Neutral (mean) shape M, millimetres.
    basis : (P, V, 3) float array
        Articulation basis A; ``basis[k]`` is the displacement for ``alpha_k = 1``.
    alpha : (P,) or (N, P) float array
        Parameter values in SD units.

    Returns
    -------
    (V, 3) or (N, V, 3) float64 array
        Articulated vertex positions, millimetres.
    """
    mean = np.asarray(mean, dtype=np.float64)
    basis = np.asarray(basis, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    if basis.ndim != 3 or basis.shape[1:] != mean.shape:
        raise ValueError(f"basis must be (P, {mean.shape[0]}, 3), got {basis.shape}")
    if alpha.shape[-1] != basis.shape[0]:
        raise ValueError(f"alpha must end in P={basis.shape[0]} values, got {alpha.shape}")
    # out[..., v, c] = M[v, c] + sum_k alpha[..., k] * A[k, v, c]
    return mean + np.einsum("...k,kvc->...vc", alpha, basis)


def vertex_normals(vertices, faces):
    """Area-weighted unit vertex normals.

    The GPU evaluates the same quantity at any alpha as a polynomial in alpha
    (:func:`runtime.geometry.normals.normal_coefficients`, ``runtime/shaders/articulation.glsl``), so
    normals follow the deformation exactly.

    Parameters
    ----------
    vertices : (V, 3) float array
    faces : (F, 3) int array
        Counter-clockwise triangles seen from outside.

    Returns
    -------
    (V, 3) float64 array
        Unit normals; a vertex that belongs to no face (or only to degenerate ones) gets
        ``(0, 0, 1)``.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    tri = vertices[faces]
    # The cross product's length is twice the triangle area: summing it weights by area.
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], face_n)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    safe = length[:, 0] > 1e-20
    normals[safe] /= length[safe]
    normals[~safe] = (0.0, 0.0, 1.0)
    return normals


def texture_weights(weight_matrix, alpha, mode):
    """Blend weights of the package textures at ``alpha``.

    ``w = Wt @ [1, alpha]``; ``mode='linear'`` uses w as is (T0 + sum alpha_k T_k),
    ``mode='convex'`` clamps w at 0 and normalises it to sum 1 (key textures).

    Parameters
    ----------
    weight_matrix : (K, P + 1) float array
        Affine weights ``Wt`` from the package manifest.
    alpha : (P,) or (N, P) float array
    mode : {'linear', 'convex', 'none'}

    Returns
    -------
    (K,) or (N, K) float64 array
    """
    if mode not in TEXTURE_MODES:
        raise ValueError(f"texture mode must be one of {TEXTURE_MODES}, got {mode!r}")
    weight_matrix = np.asarray(weight_matrix, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    if mode == "none":
        return np.zeros(alpha.shape[:-1] + (0,))
    ones = np.ones(alpha.shape[:-1] + (1,))
    w = np.concatenate([ones, alpha], axis=-1) @ weight_matrix.T
    if mode == "convex":
        w = np.maximum(w, 0.0)
        total = w.sum(axis=-1, keepdims=True)
        # All weights clamped away: fall back to the first key texture rather than divide by 0.
        fallback = np.zeros_like(w)
        fallback[..., 0] = 1.0
        w = np.where(total > 1e-12, w / np.where(total > 1e-12, total, 1.0), fallback)
    return w


def blend_textures(textures, weights):
    """Blend textures with weights, as the fragment shader does, in float.

    Parameters
    ----------
    textures : (K, H, W, C) uint8 or float array
        uint8 textures are taken as ``value / 255``.
    weights : (K,) float array

    Returns
    -------
    (H, W, C) float64 array, clipped to [0, 1].
    """
    textures = np.asarray(textures)
    scale = 1.0 / 255.0 if textures.dtype == np.uint8 else 1.0
    out = np.tensordot(np.asarray(weights, dtype=np.float64), textures.astype(np.float64) * scale, axes=1)
    return np.clip(out, 0.0, 1.0)
