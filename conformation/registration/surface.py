"""Places on a mesh: a point as a triangle and barycentric coordinates, and back.

- :func:`locate`: the closest triangle and barycentric coordinates of points on a mesh (exact
  closest points, :class:`conformation.matching.distance.ExactSurface`);
- :func:`place`: the points at such places on any vertices in correspondence with the mesh (a
  deformed copy, a frame, a model's mean and basis at once);
- :func:`vertex_locations`: the place of a mesh's own vertex (one of its faces, a unit weight);
- :func:`weld`: coincident vertices (UV-seam copies) mapped to one representative, so an
  operator built on the mesh sees one surface;
- :func:`facing_vertices` and :func:`facing_faces`: the part of a mesh that lies on, and faces
  the same way as, another surface (the part a registration pairs with it).
"""

from __future__ import annotations

import numpy as np

__all__ = ["facing_faces", "facing_vertices", "locate", "place", "vertex_locations", "weld"]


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


def weld(vertices, *, tolerance=1e-6):
    """Map (V,) from each vertex to a representative of the vertices at its position (seam copies)."""
    scale = max(float(np.ptp(vertices, axis=0).max()), 1e-12)
    keys = np.round(np.asarray(vertices) / (tolerance * scale)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return first[inverse.ravel()]


def facing_vertices(vertices, faces, surf_points, surf_faces, within):
    """Vertices (bool mask) within ``within`` mm of the surface whose closest point is a proper
    projection (not on its border) and whose normal faces the same way."""
    from conformation.matching.distance import ExactSurface, face_normals

    # Only vertices inside the surface's box grown by ``within`` can be that close.
    lo, hi = surf_points.min(axis=0) - within, surf_points.max(axis=0) + within
    near = np.flatnonzero(((vertices >= lo) & (vertices <= hi)).all(axis=1))
    out = np.zeros(len(vertices), dtype=bool)
    if len(near) == 0:
        return out
    c = ExactSurface(surf_points, surf_faces).query(vertices[near])
    d = vertices[near] - c.points
    dist = np.linalg.norm(d, axis=1)
    along = np.abs(np.einsum("ij,ij->i", d, c.normals))
    proper = (dist < 1e-9) | (along >= 0.8 * dist)
    vn = np.zeros_like(vertices)
    fn = face_normals(vertices, faces)
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    same_way = np.einsum("ij,ij->i", vn[near], c.normals) > 0
    out[near] = (dist < within) & proper & same_way
    return out


def facing_faces(vertices, faces, surf_points, surf_faces, cos_min=0.5, among=None):
    """Faces (bool) whose normal is within arccos(cos_min) of the surface normal nearest them
    (only those of ``among``, a bool mask, are looked at when given)."""
    from conformation.matching.distance import ExactSurface, face_normals

    idx = np.arange(len(faces)) if among is None else np.flatnonzero(among)
    out = np.zeros(len(faces), dtype=bool)
    if len(idx) == 0:
        return out
    c = ExactSurface(surf_points, surf_faces).query(vertices[faces[idx]].mean(axis=1))
    out[idx] = np.einsum("ij,ij->i", face_normals(vertices, faces[idx]), c.normals) >= cos_min
    return out
