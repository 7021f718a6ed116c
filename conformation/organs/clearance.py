"""How far the teeth are behind the lips, along the line of sight, over a sweep of alpha.

A tooth point is behind the lips when, on the line through it along the face's forward axis
(+z), every inner surface of the face in front of the mouth lies in front of it. An inner
surface is one the line enters tissue through while going forward: a face triangle whose
outward normal points backward (n_z < 0), such as the back of a lip or the front wall of the
mouth's inside. So the clearance of a point p is ``min (z_s - z_p)`` over those surfaces s on
its line (within ``depth`` mm behind the front of the mouth): positive when the point is in the
mouth, behind the lips; negative when it is inside a lip or in front of it (a tooth through a
lip). A point whose line meets no inner surface is buried in tissue that has no mouth in front
of it (a root in the gum, a molar inside the cheek) and never seen: it does not count.

This is exact for the front view and what the eye checks in any other: a tooth never shows
through a lip. Triangles and points meet in a uniform grid over (x, y), so a sweep of a few
hundred poses over thousands of tooth points takes seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np

__all__ = ["Clearance", "FaceSweep", "box_corners", "column_clearance", "line_crossings", "ray_distance", "sweep_alphas",
           "sweep_clearance"]

CELL_MM = 2.0


def projected_hits(points, triangles):
    """Where points' (x, y) fall in triangles projected along z, and the triangles' z there.

    Parameters
    ----------
    points : (N, 3) float64
    triangles : (N, 3, 3) float64, one triangle per point (corners a, b, c)

    Returns
    -------
    inside : (N,) bool, the point's (x, y) lies in its (non-degenerate) triangle
    z : (N,) float64, the triangle's plane at that (x, y), mm
    weights : (N, 3) float64, barycentric weights of a, b, c
    """
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    d = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
    ok = np.abs(d) > 1e-12
    d = np.where(ok, d, 1.0)
    w0 = ((b[:, 1] - c[:, 1]) * (points[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (points[:, 1] - c[:, 1])) / d
    w1 = ((c[:, 1] - a[:, 1]) * (points[:, 0] - c[:, 0]) + (a[:, 0] - c[:, 0]) * (points[:, 1] - c[:, 1])) / d
    w2 = 1.0 - w0 - w1
    inside = ok & (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
    return inside, w0 * a[:, 2] + w1 * b[:, 2] + w2 * c[:, 2], np.stack([w0, w1, w2], axis=1)


def _pairs(points_xy, tri_lo, tri_hi, cell):
    """(point index, triangle index) pairs whose grid cells meet (a superset of containment)."""
    origin = np.minimum(points_xy.min(axis=0), tri_lo.min(axis=0)) - cell
    pc = np.floor((points_xy - origin) / cell).astype(np.int64)
    lo = np.floor((tri_lo - origin) / cell).astype(np.int64)
    hi = np.floor((tri_hi - origin) / cell).astype(np.int64)
    width = int(max(pc[:, 0].max(), hi[:, 0].max()) + 2)
    cells, tris = [], []
    span = hi - lo
    for dx in range(int(span[:, 0].max()) + 1):
        for dy in range(int(span[:, 1].max()) + 1):
            ok = (dx <= span[:, 0]) & (dy <= span[:, 1])
            idx = np.flatnonzero(ok)
            cells.append((lo[idx, 0] + dx) + width * (lo[idx, 1] + dy))
            tris.append(idx)
    cells, tris = np.concatenate(cells), np.concatenate(tris)
    order = np.argsort(cells, kind="stable")
    cells, tris = cells[order], tris[order]
    pid = pc[:, 0] + width * pc[:, 1]
    start = np.searchsorted(cells, pid, side="left")
    stop = np.searchsorted(cells, pid, side="right")
    count = stop - start
    point_index = np.repeat(np.arange(len(pid)), count)
    offsets = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    return point_index, tris[np.repeat(start, count) + offsets]


def column_clearance(points, vertices, faces, *, z_min=-np.inf, cell=CELL_MM):
    """Clearance of each point behind the face's inner surfaces on its line (module docstring).

    Parameters
    ----------
    points : (N, 3) float array, mm
    vertices : (V, 3) float array, the face at some alpha, mm
    faces : (F, 3) int array, counter-clockwise seen from outside
    z_min : float
        Inner surfaces behind this z are ignored (the back of the head).
    cell : float, grid cell size, mm

    Returns
    -------
    (N,) float64, mm; ``inf`` where the line meets no inner surface
    """
    points = np.asarray(points, dtype=np.float64)
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    normal_z = ((tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
                - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0]))
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    p_lo, p_hi = points.min(axis=0), points.max(axis=0)
    keep = ((normal_z < 0) & (hi[:, 2] >= z_min) & np.all(hi[:, :2] >= p_lo[:2], axis=1)
            & np.all(lo[:, :2] <= p_hi[:2], axis=1))
    out = np.full(len(points), np.inf)
    if not keep.any() or len(points) == 0:
        return out
    tri, lo, hi = tri[keep], lo[keep], hi[keep]
    pi, ti = _pairs(points[:, :2], lo[:, :2], hi[:, :2], cell)
    p = points[pi]
    inside, z, _ = projected_hits(p, tri[ti])
    inside &= z >= z_min
    np.minimum.at(out, pi[inside], z[inside] - p[inside, 2])
    return out


def line_crossings(vertices, faces, x, y):
    """Where the line through (x, y) along z crosses the face, front to back.

    Returns
    -------
    z : (K,) float64, decreasing; facing : (K,) int, -1 where the line going forward enters
        tissue there (an inner surface), +1 where it leaves it (skin facing forward)
    """
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    d = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
    ok = np.abs(d) > 1e-12
    d = np.where(ok, d, 1.0)
    w0 = ((b[:, 1] - c[:, 1]) * (x - c[:, 0]) + (c[:, 0] - b[:, 0]) * (y - c[:, 1])) / d
    w1 = ((c[:, 1] - a[:, 1]) * (x - c[:, 0]) + (a[:, 0] - c[:, 0]) * (y - c[:, 1])) / d
    w2 = 1.0 - w0 - w1
    hit = ok & (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
    z = (w0 * a[:, 2] + w1 * b[:, 2] + w2 * c[:, 2])[hit]
    normal_z = ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))[hit]
    order = np.argsort(-z)
    return z[order], np.where(normal_z[order] < 0, -1, 1)


def ray_distance(vertices, faces, origin, direction):
    """Distance along a ray to the first face triangle it meets (Moller-Trumbore), or inf."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    o = np.asarray(origin, dtype=np.float64)
    r = np.asarray(direction, dtype=np.float64)
    r = r / np.linalg.norm(r)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(r, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = o - tri[:, 0]
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ r) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    return float(t[hit].min()) if hit.any() else np.inf


#: Above this many parameters the corners of the box are sampled, not all visited (2^P grows
#: without bound): ``CORNER_SAMPLES`` corners drawn with a fixed seed.
MAX_ALL_CORNERS = 8
CORNER_SAMPLES = 256
CORNER_SEED = 20240612


def box_corners(lo, hi):
    """Corners of the box ``[lo, hi]``: all ``2^P`` for ``P <= MAX_ALL_CORNERS``, else
    ``CORNER_SAMPLES`` distinct ones drawn with the seed ``CORNER_SEED`` (the same every call).

    Parameters
    ----------
    lo, hi : (P,) float arrays

    Returns
    -------
    (C, P) float64, each row taking every coordinate from ``lo`` or ``hi``
    """
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    n = len(lo)
    if n <= MAX_ALL_CORNERS:
        bits = np.array(list(product((0, 1), repeat=n)), dtype=bool).reshape(-1, n)
    else:
        rng = np.random.default_rng(CORNER_SEED)
        bits = np.unique(rng.integers(0, 2, size=(CORNER_SAMPLES, n)).astype(bool), axis=0)
        while len(bits) < CORNER_SAMPLES:                # duplicates are rare above 8 parameters
            more = rng.integers(0, 2, size=(CORNER_SAMPLES - len(bits), n)).astype(bool)
            bits = np.unique(np.concatenate([bits, more]), axis=0)
    return np.where(bits, hi, lo)


def sweep_alphas(parameters, *, steps=13, corners=True, floor=None, reach=3.0):
    """The poses a clearance sweep visits: alpha = 0, each parameter alone over its range, and
    the corners of the box (:func:`box_corners`: every one up to 8 parameters, 256 seeded ones
    beyond).

    Parameters
    ----------
    parameters : list of runtime.package.Parameter (ranges clipped to [-3, 3], SD units)
    steps : int, values per parameter on its own
    corners : bool, also the corners of the box
    floor : dict, optional, parameter name -> lowest value visited (jaw_open: the occlusion
        pose, which the jaw never closes past)
    reach : float, SD: the ranges are clipped to [-reach, reach]

    Returns
    -------
    (N, P) float64, SD units; N = 1 + P steps (+ the corners)
    """
    floor = floor or {}
    lo = np.array([max(p.min, -reach, floor.get(p.name, -np.inf)) for p in parameters])
    hi = np.maximum(np.array([min(p.max, reach) for p in parameters]), lo)
    out = [np.zeros(len(parameters))]
    for k in range(len(parameters)):
        for value in np.linspace(lo[k], hi[k], steps):
            alpha = np.zeros(len(parameters))
            alpha[k] = value
            out.append(alpha)
    if corners:
        out += list(box_corners(lo, hi))
    return np.array(out)


@dataclass
class Clearance:
    """The clearance sweep's result.

    Attributes
    ----------
    minimum_mm : float, the smallest clearance of any tooth point over the sweep
    alpha : (P,) float64, the pose where it is smallest
    organ : str, the organ holding that point
    poses : int, the poses visited
    per_organ_mm : dict of str -> float, the smallest clearance of each organ checked
    """

    minimum_mm: float
    alpha: np.ndarray
    organ: str
    poses: int
    per_organ_mm: dict

    def to_dict(self):
        """JSON-ready; a clearance no inner surface bounds (inf) is None."""
        return {"minimum_mm": _finite(self.minimum_mm), "alpha": [float(a) for a in self.alpha],
                "organ": self.organ, "poses": int(self.poses),
                "per_organ_mm": {k: _finite(v) for k, v in self.per_organ_mm.items()}}


def _finite(value):
    return float(value) if np.isfinite(value) else None


class FaceSweep:
    """The face near the mouth at every pose of a sweep, computed once for many clearance checks.

    The placement rounds of :func:`conformation.organs.build.build_organs` check the teeth
    against the same face poses each round; only the teeth move. The faces kept are those whose
    vertices all lie within ``reach`` mm of the box ``[lo, hi]`` at alpha = 0 (the face moves
    less than that near the mouth within the sweep's poses).

    Parameters
    ----------
    mean : (V, 3), basis : (P, V, 3), faces : (F, 3), the face model (mm, mm per SD)
    alphas : (N, P) float array, the poses (:func:`sweep_alphas`), SD units
    lo, hi : (3,) float arrays, mm, the box the organs checked lie in
    reach : float, mm

    Attributes
    ----------
    alphas : (N, P) float64
    faces : (F', 3) int64, the kept faces, indexing ``mean``, ``basis`` and ``posed``' vertices
    mean : (V', 3) float64, basis : (P, V', 3) float64, the kept vertices' M and A (mm, mm per SD)
    posed : (N, V', 3) float64, the kept vertices at each pose, mm
    """

    def __init__(self, mean, basis, faces, alphas, *, lo=-np.inf, hi=np.inf, reach=40.0):
        mean = np.asarray(mean, dtype=np.float64)
        basis = np.asarray(basis, dtype=np.float64)
        faces = np.asarray(faces)
        lo, hi = np.asarray(lo, dtype=np.float64) - reach, np.asarray(hi, dtype=np.float64) + reach
        near = np.all((mean >= lo) & (mean <= hi), axis=1)
        faces = faces[near[faces].all(axis=1)]
        used = np.unique(faces)
        index = np.zeros(len(mean), dtype=np.int64)
        index[used] = np.arange(len(used))
        self.alphas = np.asarray(alphas, dtype=np.float64).reshape(-1, basis.shape[0])
        self.faces = index[faces]
        self.mean, self.basis = mean[used], basis[:, used]
        self.posed = self.mean[None] + np.einsum("nk,kvc->nvc", self.alphas, self.basis)

    @classmethod
    def around(cls, mean, basis, faces, alphas, organs, *, reach=40.0):
        """The sweep around the organs' rest vertices' box (``reach`` mm beyond it)."""
        rest = np.concatenate([np.asarray(o.vertices, dtype=np.float64) for o in organs])
        return cls(mean, basis, faces, alphas, lo=rest.min(axis=0), hi=rest.max(axis=0), reach=reach)

    def clearance(self, organs, parameter_names, *, z_min=-np.inf):
        """The smallest clearance of the organs' points over the poses (face and organs posed
        at each alpha; :func:`column_clearance`).

        Parameters
        ----------
        organs : list of runtime.package.Organ, the ones to check (the teeth, the gums)
        parameter_names : sequence of str
        z_min : float, mm, inner surfaces behind this z are ignored

        Returns
        -------
        Clearance
        """
        from runtime.organs import organ_vertices

        best = {o.name: np.inf for o in organs}
        worst = (np.inf, np.zeros(self.alphas.shape[1]), organs[0].name)
        for alpha, face in zip(self.alphas, self.posed):
            points = [organ_vertices(o, alpha, parameter_names) for o in organs]
            sizes = np.cumsum([0] + [len(p) for p in points])
            clear = column_clearance(np.concatenate(points), face, self.faces, z_min=z_min)
            for k, organ in enumerate(organs):
                value = float(clear[sizes[k]:sizes[k + 1]].min())
                best[organ.name] = min(best[organ.name], value)
                if value < worst[0]:
                    worst = (value, alpha.copy(), organ.name)
        return Clearance(minimum_mm=worst[0], alpha=worst[1], organ=worst[2], poses=len(self.alphas),
                         per_organ_mm=best)


def sweep_clearance(mean, basis, faces, parameter_names, organs, alphas, *, z_min=-np.inf, reach=40.0):
    """The smallest clearance of the organs' points over poses (face and organs at each alpha).

    One check; :class:`FaceSweep` keeps the posed face for several.

    Parameters
    ----------
    mean : (V, 3), basis : (P, V, 3), faces : (F, 3), the face model (mm)
    parameter_names : sequence of str
    organs : list of runtime.package.Organ, the ones to check (the teeth)
    alphas : (N, P) float array, the poses (:func:`sweep_alphas`), SD units
    z_min : float, inner surfaces behind this z are ignored
    reach : float, mm: only face triangles this close to the organs' box at alpha = 0 are
        looked at (the face moves less than this within the sweep's poses near the mouth)

    Returns
    -------
    Clearance
    """
    return FaceSweep.around(mean, basis, faces, alphas, organs, reach=reach).clearance(organs, parameter_names,
                                                                                       z_min=z_min)
