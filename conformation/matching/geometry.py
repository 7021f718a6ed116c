"""Mesh measures the matching needs: vertex normals, their smoothing, open borders, the edge
length and the roughness of a surface."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from runtime.geometry.model import vertex_normals  # the one definition, re-exported here

__all__ = ["vertex_normals", "smoothed_vertex_normals", "has_border", "median_edge",
           "roughness"]


def _adjacency(n, faces):
    """Symmetric (n, n) 0/1 vertex adjacency of a triangle mesh."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    a = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return ((a + a.T) > 0).astype(np.float64)


def _area_normals(vertices, faces):
    fn = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                  vertices[faces[:, 2]] - vertices[faces[:, 0]])
    n = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    return n


def _unit(n):
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def smoothed_vertex_normals(vertices, faces, passes):
    """Vertex normals averaged ``passes`` times over each vertex and its neighbours.

    On a scan with vertex noise, face normals tilt by tens of degrees from the surface they
    sample; a point-to-plane residual along them pushes points sideways. A few rounds of
    averaging keep the normal of the underlying surface (on a sphere with 1 % radial noise,
    three rounds: 1 degree off against the face normals' 13).
    """
    n = _unit(_area_normals(vertices, faces))
    if passes > 0:
        a = _adjacency(len(vertices), faces) + sp.identity(len(vertices), format="csr")
        for _ in range(passes):
            n = _unit(a @ n)
    return n


def has_border(faces):
    """True when some edge belongs to one face only (an open border)."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    # One integer per undirected edge: sorting integers is ~10x faster than sorting rows.
    key = e[:, 0] * (int(faces.max()) + 1) + e[:, 1]
    _, counts = np.unique(key, return_counts=True)
    return bool((counts == 1).any())


def median_edge(vertices, faces):
    """Median length of the faces' first edges (a sampling scale of the mesh)."""
    return float(np.median(np.linalg.norm(vertices[faces[:, 0]] - vertices[faces[:, 1]],
                                          axis=1)))


def roughness(vertices, faces):
    """Median distance, along its normal, of a vertex from its neighbours' centroid.

    About the vertex noise on a scan; on a smooth mesh it is the small offset that curvature
    gives (a fraction of a millimetre on the head at 3 mm edges). The matching refines no
    further where its residual is down to this.
    """
    n = vertex_normals(vertices, faces)
    a = _adjacency(len(vertices), faces)
    deg = np.asarray(a.sum(axis=1)).ravel()
    ok = deg > 0
    if not ok.any():
        return 0.0
    centroid = (a @ vertices)[ok] / deg[ok, None]
    return float(np.median(np.abs(np.einsum("ij,ij->i", n[ok], vertices[ok] - centroid))))
