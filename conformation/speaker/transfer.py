"""High-definition transfer: fleshpoints on the generic mesh and the per-frame deformation (method 5).

The pieces :func:`conformation.speaker.pipeline.build_session` composes once the neutral fit
(:mod:`conformation.speaker.neutral`) has deformed the generic onto the neutral frame:

- :func:`triangulate_fleshpoints`: the fleshpoints' low-resolution surface, a Delaunay
  triangulation of the neutral frame's points in a cylindrical projection about the vertical
  axis (the face looks toward +z), without the triangles whose longest edge exceeds
  ``max_edge_ratio`` times the median (the surface the optional lattice match and the neutral
  fit's facing test use).
- :func:`locate`, :func:`vertex_locations` and :func:`place`: a point's place on a mesh as a
  triangle and barycentric coordinates, and the points at such places on any vertices (a
  frame's mesh, the mean, the basis), so fleshpoints without a vertex of their own follow the
  mesh.
- :class:`FrameDeformer`: the fitted neutral deformed so that each placed fleshpoint follows its
  measured displacement (all fleshpoints paired), by the smooth deformation minimising::

       sum_k |B_k u - d_k|^2 + mu * |L u|^2 + lam * sum_ij w_ij |u_i - u_j|^2 + eps * |u|^2

  with ``u`` (V, 3) the vertex displacements, ``B_k`` fleshpoint k's barycentric row, ``L``
  the graph Laplacian of the mesh (coincident UV-seam copies welded by :func:`weld`), ``mu`` a
  bending weight, ``lam`` a membrane weight (``w_ij`` the Laplacian's edge weights) and ``eps``
  a small pull to rest far from every fleshpoint. The mesh's own connectivity carries the
  deformation, so the upper and lower lips move apart where the mesh is open between them (a
  trilinear lattice is continuous across the mouth slit and would drag the upper lip with the
  lower one). The system is linear and the same for every frame: one sparse factorisation
  serves all frames, and the pipeline applies it to the regression of the fleshpoint
  displacements on alpha, which gives the regression of the frames' meshes, ``[1, alpha] @
  [M; A]`` (Eq. 4), in P + 1 solves instead of T.
- :func:`extend_displacements`: the same energy extending displacements known at some vertices
  (the part of the mesh the lattice match moved) smoothly to the whole mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import Delaunay

__all__ = [
    "FrameDeformer",
    "extend_displacements",
    "locate",
    "place",
    "regress_model",
    "triangulate_fleshpoints",
    "vertex_locations",
    "weld",
]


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


def locate(vertices, faces, points):
    """Closest triangle and barycentric coordinates of ``points`` (N, 3) on a mesh.

    Returns
    -------
    triangles : (N,) int64
    barycentric : (N, 3) float64
    distances : (N,) float64, millimetres
    """
    from conformation.matching.distance import ExactSurface

    c = ExactSurface(vertices, faces).query(points)
    return c.triangles.astype(np.int64), c.barycentric, np.linalg.norm(np.asarray(points) - c.points, axis=1)


def place(vertices, faces, triangles, barycentric):
    """Points at barycentric locations on vertices (..., V, 3): (..., N, 3)."""
    corners = np.asarray(faces)[np.asarray(triangles)]
    return np.einsum("nk,...nkc->...nc", np.asarray(barycentric), np.asarray(vertices)[..., corners, :])


def vertex_locations(faces, vertices):
    """(triangles, barycentric) placing each of ``vertices`` (K,) exactly on one of its faces."""
    faces = np.asarray(faces)
    first = np.full(int(faces.max()) + 1, -1, dtype=np.int64)
    for k in (2, 1, 0):
        first[faces[:, k]] = np.arange(len(faces))
    tri = first[np.asarray(vertices)]
    if (tri < 0).any():
        raise ValueError("vertex_locations: some vertices belong to no face")
    bary = (faces[tri] == np.asarray(vertices)[:, None]).astype(np.float64)
    return tri, bary


def extend_displacements(vertices, faces, known, displacement, *, mu=0.5, eps=1e-3, laplacian="cotangent"):
    """Smooth extension of displacements known at vertices ``known`` (K,) to the whole mesh.

    The known vertices keep (nearly) their displacement (K, 3); the others follow the same
    bending-plus-rest energy as :class:`FrameDeformer`, so the field fades smoothly instead of
    stopping at the border of the known part.

    Returns
    -------
    (V, 3) float64
    """
    tri, bary = vertex_locations(faces, known)
    return FrameDeformer(vertices, faces, tri, bary, mu=mu, eps=eps, laplacian=laplacian).displacements(
        np.asarray(displacement)[None])[0]


def weld(vertices, *, tolerance=1e-6):
    """Map (V,) from each vertex to a representative of the vertices at its position (seam copies)."""
    scale = max(float(np.ptp(vertices, axis=0).max()), 1e-12)
    keys = np.round(np.asarray(vertices) / (tolerance * scale)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return first[inverse.ravel()]


def _laplacian(v, f, n, kind):
    """Laplacians of the welded mesh, both dimensionless (see FrameDeformer).

    Returns
    -------
    lap : (n, n) sparse, the (area-normalised) Laplacian whose square is the bending energy
    stiffness : (n, n) sparse, symmetric ``D - W``: ``u^T S u = sum_edges w_ij |u_i - u_j|^2``,
        the membrane energy
    """
    if kind == "uniform":
        edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        adj = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
        adj = ((adj + adj.T) > 0).astype(np.float64)
        deg = np.asarray(adj.sum(axis=1)).ravel()
        deg[deg == 0] = 1.0
        return sp.identity(n) - sp.diags(1.0 / deg) @ adj, sp.diags(deg) - adj
    if kind != "cotangent":
        raise ValueError(f"laplacian: expected 'cotangent' or 'uniform', found {kind!r}")
    rows, cols, vals = [], [], []
    area = np.zeros(n)
    for a, b, c in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        # The angle at corner c weighs the edge (a, b): w = cot(c) / 2.
        u, w = v[f[:, a]] - v[f[:, c]], v[f[:, b]] - v[f[:, c]]
        cross = np.linalg.norm(np.cross(u, w), axis=1)
        cot = np.einsum("ij,ij->i", u, w) / np.maximum(cross, 1e-12)
        # Obtuse angles give negative weights; clipping keeps the operator a proper smoother.
        wt = 0.5 * np.clip(cot, 1e-3, 1e3)
        rows += [f[:, a], f[:, b]]
        cols += [f[:, b], f[:, a]]
        vals += [wt, wt]
        np.add.at(area, f[:, c], cross / 6.0)
    w = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    deg = np.asarray(w.sum(axis=1)).ravel()
    area = np.maximum(area, 1e-12 * max(area.max(), 1e-12))
    # Area-normalised (M^-1 (D - W)), times the mean vertex area: dimensionless like the uniform one.
    stiffness = sp.diags(deg) - w
    return sp.diags(area.mean() / area) @ stiffness, stiffness


@dataclass
class FrameDeformer:
    """The per-frame paired deformation of a mesh (see the module docstring).

    Parameters
    ----------
    vertices : (V, 3) float64, the matched neutral mesh, millimetres
    faces : (F, 3) int
    triangles, barycentric : the fleshpoints' locations on it, (N,) and (N, 3)
    mu : float, bending weight (relative to the pairing term)
    eps : float, pull toward rest
    lam : float, membrane weight: where no fleshpoint is (the mouth's inside, the neck) the
        membrane term keeps the field between the values around it instead of extrapolating
        the bending term's linear growth
    laplacian : {'cotangent', 'uniform'}
        The cotangent Laplacian (area-normalised, in units of the mean edge length) follows the
        surface's geometry on irregular scans; the uniform (umbrella) one only its graph.
    """

    vertices: np.ndarray
    faces: np.ndarray
    triangles: np.ndarray
    barycentric: np.ndarray
    mu: float = 0.5
    eps: float = 1e-3
    laplacian: str = "cotangent"
    lam: float = 0.0

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=np.float64)
        rep = weld(v)
        uniq, self._unweld = np.unique(rep, return_inverse=True)
        n = len(uniq)
        f = self._unweld[np.asarray(self.faces)]
        lap, stiffness = _laplacian(v[uniq], f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])],
                                    n, self.laplacian)
        corners = self._unweld[np.asarray(self.faces)[self.triangles]]
        rows = np.repeat(np.arange(len(corners)), 3)
        self._b = sp.csr_matrix((np.asarray(self.barycentric).ravel(), (rows, corners.ravel())),
                                shape=(len(corners), n))
        system = (self._b.T @ self._b + self.mu * (lap.T @ lap) + self.lam * stiffness
                  + self.eps * sp.identity(n)).tocsc()
        self._solve = spla.factorized(system)

    def displacements(self, d):
        """Vertex displacements (T, V, 3) for fleshpoint displacements ``d`` (T, N, 3), mm."""
        d = np.asarray(d, dtype=np.float64)
        t_n = d.shape[0]
        rhs = self._b.T @ np.transpose(d, (1, 0, 2)).reshape(d.shape[1], 3 * t_n)
        u = self._solve(np.asarray(rhs))                               # (n, 3T)
        u = u.reshape(-1, t_n, 3)[self._unweld]                        # (V, T, 3)
        return np.transpose(u, (1, 0, 2))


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
