"""Smooth deformations of a mesh through places on it: the frame deformer and its extension.

:class:`FrameDeformer` deforms a mesh so that each place on it (a triangle and barycentric
coordinates, :func:`~.surface.locate`) follows its given displacement, by the smooth
deformation minimising::

     sum_k |B_k u - d_k|^2 + mu * |L u|^2 + lam * sum_ij w_ij |u_i - u_j|^2 + eps * |u|^2

with ``u`` (V, 3) the vertex displacements, ``B_k`` place k's barycentric row, ``L`` the
Laplacian of the mesh (:func:`~.laplacian.laplacian`; coincident UV-seam copies welded by
:func:`~.surface.weld`), ``mu`` a bending weight, ``lam`` a membrane weight (``w_ij`` the
Laplacian's edge weights) and ``eps`` a small pull to rest far from every place. The mesh's own
connectivity carries the deformation, so the upper and lower lips move apart where the mesh is
open between them (a trilinear lattice is continuous across the mouth slit and would drag the
upper lip with the lower one). The system is linear and the same for every set of
displacements: one sparse factorisation serves them all (a build's frames, a model's columns).

:func:`extend_displacements` uses the same energy to extend displacements known at some vertices
(the part of a mesh a match moved) smoothly to the whole mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from conformation.registration.laplacian import laplacian as mesh_laplacian
from conformation.registration.surface import vertex_locations, weld

__all__ = ["FrameDeformer", "extend_displacements"]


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
        lap, stiffness = mesh_laplacian(v[uniq], f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])],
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
