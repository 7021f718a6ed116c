"""A deformation that keeps a mesh's edge lengths: the energy of the neutral fit.

The displacement ``u`` (V, 3) of the vertices minimises::

    sum_k |B_k u - d_k|^2                         pairing: place k lands on its fleshpoint
    + strain * sum_edges (e_ij . (u_j - u_i))^2   first-order change of each edge's length
    + mu * |L u|^2 + lam * u^T S u + eps * |u|^2   bending, membrane and rest (as FrameDeformer)

``e_ij`` is the unit edge vector, so the strain term is what the edge-length ratio measures to
first order (``|e'| / |e| - 1 ~ e . (u_j - u_i) / |e|``, weighted by the edge's length squared,
about the area it stands for); rigid motions cost it nothing. With the pairing near-hard, the
scan is bent through the fleshpoints and stretched only as much as they ask, where they ask.

The strain term couples the three coordinates, so the system is (3n, 3n) for n welded vertices.
It is solved by conjugate gradients preconditioned with the per-coordinate system in which the
strain term is replaced by its isotropic part (``strain / 3`` times the edges' graph Laplacian),
factorised once per set of places; a previous solution starts the iteration.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from conformation.registration.laplacian import laplacian as mesh_laplacian
from conformation.registration.surface import weld

__all__ = ["StrainField"]


class StrainField:
    """The energy of the module docstring on one mesh; :meth:`solve` for a set of places.

    Parameters
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int
    strain, mu, lam, eps : float, weights relative to the pairing term (see the module docstring)
    laplacian : {'cotangent', 'uniform'}, of the bending and membrane terms
    bending : (V,) float64, optional, per-vertex factors of the bending weight (``mu |W^1/2 L u|^2``)
    """

    def __init__(self, vertices, faces, *, strain=1e-2, mu=1e-4, lam=1e-3, eps=1e-6, laplacian="cotangent",
                 bending=None):
        v = np.asarray(vertices, dtype=np.float64)
        rep = weld(v)
        uniq, self._unweld = np.unique(rep, return_inverse=True)
        n = len(uniq)
        f = self._unweld[np.asarray(faces)]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
        lap, stiffness = mesh_laplacian(v[uniq], f, n, laplacian)
        edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
        vec = v[uniq][edges[:, 1]] - v[uniq][edges[:, 0]]
        unit = vec / np.maximum(np.linalg.norm(vec, axis=1, keepdims=True), 1e-12)
        m = len(edges)
        # Row e: unit_e . (u_j - u_i), u flattened as 3 * vertex + coordinate.
        cols = np.concatenate([3 * edges[:, [1]] + np.arange(3), 3 * edges[:, [0]] + np.arange(3)], axis=1)
        e_op = sp.csr_matrix((np.concatenate([unit, -unit], axis=1).ravel(), (np.repeat(np.arange(m), 6),
                                                                               cols.ravel())), shape=(m, 3 * n))
        graph = sp.coo_matrix((np.ones(2 * m), (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])),
                              shape=(n, n)).tocsr()
        graph = sp.diags(np.asarray(graph.sum(axis=1)).ravel()) - graph
        weight = sp.identity(n) if bending is None else sp.diags(np.asarray(bending, dtype=np.float64)[uniq])
        iso = (mu * (lap.T @ weight @ lap) + lam * stiffness + eps * sp.identity(n)).tocsr()
        self._n = n
        self._coupled = (strain * (e_op.T @ e_op) + sp.kron(iso, sp.identity(3))).tocsr()
        self._iso = (iso + (strain / 3.0) * graph).tocsr()
        self._pre = None

    def solve(self, faces, triangles, barycentric, d, *, start=None, rtol=1e-6, refactor=True, iterate=True):
        """Vertex displacements (V, 3) taking the places (N,) / (N, 3) by ``d`` (N, 3), mm.

        Parameters
        ----------
        faces : (F, 3) int, the faces the triangles index
        start : (V, 3) float64, optional, a previous solution to start from
        rtol : float, relative residual at which the iteration stops
        refactor : bool
            False keeps the previous solve's preconditioner (places that moved a little leave
            it a good one; the solution is the same, the iteration a few steps longer).
        iterate : bool
            False returns the preconditioner's own solution: the strain term replaced by
            isotropic edge springs (a close, cheaper field, for intermediate rounds).

        Returns
        -------
        (V, 3) float64, and the number of conjugate-gradient iterations
        """
        n = self._n
        corners = self._unweld[np.asarray(faces)[np.asarray(triangles)]]
        b = sp.csr_matrix((np.asarray(barycentric, dtype=np.float64).ravel(),
                           (np.repeat(np.arange(len(corners)), 3), corners.ravel())), shape=(len(corners), n))
        btb = (b.T @ b).tocsr()
        system = self._coupled + sp.kron(btb, sp.identity(3)).tocsr()
        rhs = (b.T @ np.asarray(d, dtype=np.float64)).ravel()
        if refactor or self._pre is None:
            self._pre = spla.splu((self._iso + btb).tocsc())
        pre = self._pre
        precondition = spla.LinearOperator((3 * n, 3 * n), matvec=lambda r: pre.solve(r.reshape(n, 3)).ravel())
        if not iterate:
            return pre.solve(rhs.reshape(n, 3))[self._unweld], 0
        x0 = None
        if start is not None:
            # The welded value of a start given per vertex: its representative's.
            first = np.zeros(n, dtype=np.int64)
            first[self._unweld[::-1]] = np.arange(len(self._unweld))[::-1]
            x0 = np.asarray(start, dtype=np.float64)[first].ravel()
        count = [0]

        def step(_x):
            count[0] += 1

        x, info = spla.cg(system, rhs, x0=x0, rtol=rtol, atol=0.0, maxiter=2000, M=precondition, callback=step)
        if info < 0:
            raise RuntimeError(f"strain field: conjugate gradients broke down ({info})")
        return x.reshape(n, 3)[self._unweld], count[0]
