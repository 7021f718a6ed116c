"""High-definition transfer: fleshpoints on the generic mesh and the per-frame model (method 5).

The pieces :func:`conformation.speaker.pipeline.build_session` composes once the neutral fit
(:mod:`conformation.speaker.neutral`) has deformed the generic onto the neutral frame:

- :func:`triangulate_fleshpoints`: the fleshpoints' low-resolution surface, a Delaunay
  triangulation of the neutral frame's points in a cylindrical projection about the vertical
  axis (the face looks toward +z), without the triangles whose longest edge exceeds
  ``max_edge_ratio`` times the median (the surface the optional lattice match and the neutral
  fit's facing test use);
- :func:`regress_model`: the least-squares regression of frames' meshes on alpha.

The general mesh tools the build uses with them (places on a mesh, the frame deformer, the
Laplacian) are the registration's: :mod:`conformation.registration`. The pipeline applies the
:class:`~conformation.registration.FrameDeformer` to the regression of the fleshpoint
displacements on alpha, which gives the regression of the frames' meshes, ``[1, alpha] @
[M; A]`` (Eq. 4), in P + 1 solves instead of T.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay

__all__ = ["regress_model", "triangulate_fleshpoints"]


def triangulate_fleshpoints(points, *, max_edge_ratio=3.0):
    """Low-resolution surface of fleshpoints (N, 3): faces (F, 3) int64.

    Delaunay in the cylindrical projection (arc length about a vertical axis behind the face,
    height); triangles with an edge longer than ``max_edge_ratio`` times the median edge are
    dropped (they bridge concavities or the border).
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 4:
        raise ValueError(f"need at least 4 fleshpoints to triangulate, found {len(p)}")
    cx = p[:, 0].mean()
    cz = p[:, 2].mean() - 0.8 * np.ptp(p[:, 2]) - 30.0
    radius = float(np.median(np.hypot(p[:, 0] - cx, p[:, 2] - cz)))
    uv = np.stack([radius * np.arctan2(p[:, 0] - cx, p[:, 2] - cz), p[:, 1]], axis=1)
    tri = Delaunay(uv).simplices.astype(np.int64)
    e = np.stack([np.linalg.norm(p[tri[:, a]] - p[tri[:, b]], axis=1) for a, b in ((0, 1), (1, 2), (2, 0))], axis=1)
    keep = e.max(axis=1) <= max_edge_ratio * np.median(e)
    faces = tri[keep]
    # Orient toward the outside (away from the axis), as the matching's normals expect.
    n = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    c = p[faces].mean(axis=1)
    out = np.stack([c[:, 0] - cx, np.zeros(len(c)), c[:, 2] - cz], axis=1)
    flip = np.einsum("ij,ij->i", n, out) < 0
    faces[flip] = faces[flip][:, ::-1]
    return faces


def regress_model(frames, alpha):
    """Least squares ``frames ~ [1, alpha] @ [M; A]``.

    Parameters
    ----------
    frames : (T, V, 3) float64
    alpha : (T, P) float64

    Returns
    -------
    mean : (V, 3), basis : (P, V, 3), rms : float (residual RMS per vertex, mm)
    """
    t_n, n_v = frames.shape[:2]
    design = np.concatenate([np.ones((t_n, 1)), alpha], axis=1)
    coef, *_ = np.linalg.lstsq(design, frames.reshape(t_n, -1), rcond=None)
    fit = design @ coef
    rms = float(np.sqrt(np.mean(np.sum((fit - frames.reshape(t_n, -1)).reshape(t_n, n_v, 3) ** 2, axis=-1))))
    return coef[0].reshape(n_v, 3), coef[1:].reshape(alpha.shape[1], n_v, 3), rms
