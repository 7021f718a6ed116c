"""The Laplacians of a mesh that the registration's deformers are built on."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["laplacian"]


def laplacian(v, f, n, kind):
    """Laplacians of a (welded) mesh, both dimensionless (see :class:`~.deform.FrameDeformer`).

    Parameters
    ----------
    v : (n, 3) float64, vertices (seam copies welded by :func:`~.surface.weld`)
    f : (F, 3) int, faces without degenerate (repeated-index) triangles
    n : int, the vertex count
    kind : {'cotangent', 'uniform'}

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
