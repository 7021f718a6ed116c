"""The mouth cavity kept behind the lips: its front pressed back to the face's mouth boundary.

The generic cavity (:func:`conformation.organs.soft.cavity`) is an ellipsoid round the arches,
deeper in z than any mouth, so that it covers the lips' opening from every side. Its front
would stand out in front of the lips (drawn beside them in profile and three-quarter views), so
each of its vertices is moved back along z until, at every pose of a sweep, it lies ``margin`` mm
behind the face's **front limit** on its line of sight along z:

- on a line through tissue that opens onto the mouth's air (a lip), the limit is the first inner
  surface the line meets going back (a face triangle whose outward normal points backward,
  n_z < 0: the lip's inner surface, a cheek's inside);
- on a line through tissue with no mouth air behind it before ``z_min`` (a cheek, the chin),
  the limit is the skin there (the frontmost crossing): the cavity stays inside the head;
- on a line through the lips' opening (no crossing in front of ``z_min``), the limit is the
  deeper of the nearest limits above and below it on the same column (the two lips' inner
  surfaces), so the cavity never bulges through the opening.

Limits are taken on a grid of lines ``cell`` mm apart and read at a vertex as the smallest of
the four grid lines round it (conservative between lines). Only z changes: the cavity's
outline seen from the front, which covers the opening, stays. The sweep's poses move both the
face (its M + A alpha) and the cavity's lower half (its linear motion, which depends on the
vertices it moves, so the push is repeated until nothing moves).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FOLLOW_MM", "FRONT_DEPTH", "FrontLimits", "front_excess", "front_limits", "pressed_back"]

#: How deep behind the stomion the front limit looks, in mouth widths: the lips and the cheeks
#: round the mouth lie in front of it, the mouth's far walls (a throat, what is left of a scan's
#: mouth inside) behind it.
FRONT_DEPTH = 0.6
#: A cavity vertex this close behind the front limit moves with the face there (mm).
FOLLOW_MM = 12.0
#: Spacing of the grid of lines the front limit is taken on (mm).
LIMIT_CELL_MM = 1.0


@dataclass
class FrontLimits:
    """The front limit on a grid of lines along z, and the face point that sets it.

    Attributes
    ----------
    xs : (nx,) float64, ys : (ny,) float64, the lines' x and y, mm (evenly spaced, increasing)
    z : (ny, nx) float64, mm; NaN on a column no crossing bounds at all (beyond the face)
    corners : (ny, nx, 3) int64, the face vertices of the triangle the limit lies on (-1: none)
    weights : (ny, nx, 3) float64, the limit point's barycentric weights in that triangle
    """

    xs: np.ndarray
    ys: np.ndarray
    z: np.ndarray
    corners: np.ndarray
    weights: np.ndarray

    def at(self, points):
        """The limit at points: the grid line round each (of four) with the smallest limit.

        Parameters
        ----------
        points : (N, 2+) float array, mm (x, y used)

        Returns
        -------
        z : (N,) float64, mm (+inf where no line round the point has a limit);
        node : (N, 2) int64, (row, column) of the line chosen
        """
        p = np.asarray(points, dtype=np.float64)
        nx, ny = len(self.xs), len(self.ys)
        fx = (p[:, 0] - self.xs[0]) / (self.xs[1] - self.xs[0])
        fy = (p[:, 1] - self.ys[0]) / (self.ys[1] - self.ys[0])
        i0 = np.clip(np.floor(fx).astype(np.int64), 0, nx - 2)
        j0 = np.clip(np.floor(fy).astype(np.int64), 0, ny - 2)
        rows = np.stack([j0, j0, j0 + 1, j0 + 1], axis=1)
        cols = np.stack([i0, i0 + 1, i0, i0 + 1], axis=1)
        four = self.z[rows, cols]
        four = np.where(np.isfinite(four), four, np.inf)
        k = np.argmin(four, axis=1)
        pick = np.arange(len(p))
        return four[pick, k], np.stack([rows[pick, k], cols[pick, k]], axis=1)

    def motion(self, node, basis):
        """The face's motion at the limit points of grid lines (zero where there is none).

        Parameters
        ----------
        node : (N, 2) int array, (row, column) (:meth:`at`)
        basis : (P, V, 3) float array, the face's A (mm per SD), indexed as ``corners``

        Returns
        -------
        (P, N, 3) float64, mm per SD
        """
        corners = self.corners[node[:, 0], node[:, 1]]
        weights = np.where(corners >= 0, self.weights[node[:, 0], node[:, 1]], 0.0)
        return np.einsum("nk,pnkc->pnc", weights, np.asarray(basis, dtype=np.float64)[:, np.maximum(corners, 0)])


def front_limits(vertices, faces, xs, ys, *, z_min):
    """The face's front limit (module docstring) on a grid of lines along z.

    Parameters
    ----------
    vertices : (V, 3) float array, the face at one pose, mm
    faces : (F, 3) int array, counter-clockwise seen from outside
    xs : (nx,) float array, ys : (ny,) float array, the grid lines' x and y, mm, evenly spaced
        and increasing
    z_min : float, mm, crossings behind this z (the mouth's far walls) are ignored

    Returns
    -------
    FrontLimits
    """
    from conformation.organs.clearance import _pairs, projected_hits

    xs, ys = np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    gx, gy = np.meshgrid(xs, ys)
    nodes = np.stack([gx.ravel(), gy.ravel()], axis=1)
    faces = np.asarray(faces)
    tri = np.asarray(vertices, dtype=np.float64)[faces]
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    keep = np.flatnonzero((hi[:, 2] >= z_min) & (hi[:, 0] >= xs[0]) & (lo[:, 0] <= xs[-1]) & (hi[:, 1] >= ys[0])
                          & (lo[:, 1] <= ys[-1]))
    n = len(nodes)
    z_out = np.full(n, np.nan)
    corners = np.full((n, 3), -1, dtype=np.int64)
    weights = np.zeros((n, 3))
    if len(keep):
        tri, lo, hi = tri[keep], lo[keep], hi[keep]
        ni, ti = _pairs(nodes, lo[:, :2], hi[:, :2], float(min(xs[1] - xs[0], ys[1] - ys[0])))
        a, b, c = tri[ti, 0], tri[ti, 1], tri[ti, 2]
        inside, z, w = projected_hits(nodes[ni], tri[ti])
        hit = inside & (z >= z_min)
        normal_z = ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
        # Skin facing forward first; an inner surface counts only behind it (a line that meets
        # an inner surface first came in through a hole the mouth's inside left: an opening).
        skin = _front_pair(ni, z, hit & (normal_z > 0), n)
        skin_z = np.where(skin >= 0, z[np.maximum(skin, 0)], -np.inf)
        inner = _front_pair(ni, z, hit & (normal_z < 0) & (z < skin_z[ni]), n)
        best = np.where(inner >= 0, inner, skin)
        found = best >= 0
        pair = best[found]
        z_out[found] = z[pair]
        corners[found] = faces[keep[ti[pair]]]
        weights[found] = w[pair]
    shape = (len(ys), len(xs))
    source = _fill_openings(z_out.reshape(shape))
    flat = source.ravel()
    has = flat >= 0
    z_all = np.full(n, np.nan)
    z_all[has] = z_out[flat[has]]
    c_all = np.full((n, 3), -1, dtype=np.int64)
    c_all[has] = corners[flat[has]]
    w_all = np.zeros((n, 3))
    w_all[has] = weights[flat[has]]
    return FrontLimits(xs=xs, ys=ys, z=z_all.reshape(shape), corners=c_all.reshape(shape + (3,)),
                       weights=w_all.reshape(shape + (3,)))


def _front_pair(node, z, mask, n):
    """Per node, the index of the pair with the largest z among ``mask`` (-1 where none)."""
    idx = np.flatnonzero(mask)
    out = np.full(n, -1, dtype=np.int64)
    if len(idx):
        order = idx[np.lexsort((z[idx], node[idx]))]
        last = np.r_[node[order][1:] != node[order][:-1], True]
        out[node[order][last]] = order[last]
    return out


def _fill_openings(limit):
    """Flat index of the grid line whose limit each line takes: its own where it has one; on a
    line through the opening (NaN), the deeper of the nearest limited lines above and below in
    its column; -1 where its column has none."""
    ny, nx = limit.shape
    rows = np.arange(ny)[:, None]
    cols = np.broadcast_to(np.arange(nx), limit.shape)
    valid = np.isfinite(limit)
    below = np.maximum.accumulate(np.where(valid, rows, -1), axis=0)        # nearest at or below (y)
    above = np.minimum.accumulate(np.where(valid, rows, ny)[::-1], axis=0)[::-1]
    z_below = np.where(below >= 0, limit[np.clip(below, 0, ny - 1), cols], np.nan)
    z_above = np.where(above < ny, limit[np.clip(above, 0, ny - 1), cols], np.nan)
    use_above = np.isnan(z_below) | (np.isfinite(z_above) & (z_above < z_below))
    row = np.where(use_above, above, below)
    row = np.where(valid, rows, row)
    none = (row < 0) | (row >= ny)
    return np.where(none, -1, np.clip(row, 0, ny - 1) * nx + cols)


def pressed_back(head, basis_of, sweep, *, occlusion, margin, z_min, cell=LIMIT_CELL_MM, follow_mm=FOLLOW_MM,
                 rounds=4):
    """The cavity's vertices moved back along z behind the face's front limit at every pose, its
    front following the face's motion there.

    Parameters
    ----------
    head : (V, 3) float array, the cavity at the occlusion pose in the head frame, mm
    basis_of : callable, (V, 3) vertices -> (P, V, 3) their motion per SD from the jaw (mm per SD)
    sweep : conformation.organs.clearance.FaceSweep, the face at the sweep's poses
    occlusion : (P,) float array, the pose ``head`` is at (SD units)
    margin : float, mm the cavity keeps behind the limit
    z_min : float, mm, crossings behind this z are ignored
    cell : float, mm between the grid's lines
    follow_mm : float, mm: a vertex this close behind the limit at the occlusion pose moves with
        the face's point there (the lips' inner surface), one further back with the jaw alone,
        smoothly between
    rounds : int, pushes at most (the motion follows the pushed vertices)

    Returns
    -------
    head : (V, 3) float64, pushed; basis : (P, V, 3) float64, its motion (mm per SD);
    before_mm, after_mm : float, the largest ``z - limit`` of any vertex over the poses before
        the first push and after the last (mm; positive: in front of the limit)
    """
    from conformation.organs.meshes import smoothstep

    head = np.array(head, dtype=np.float64)
    occlusion = np.asarray(occlusion, dtype=np.float64)
    delta = sweep.alphas - occlusion[None]
    rest_face = sweep.mean + np.einsum("k,kvc->vc", occlusion, sweep.basis)
    before = None
    for round_ in range(rounds + 1):
        rest = _grid(head[None], cell, front_limits, rest_face, sweep.faces, z_min)
        limit, node = rest.at(head)
        follow = smoothstep(-follow_mm, -margin, np.where(np.isfinite(limit), head[:, 2] - limit, -np.inf))
        basis = ((1.0 - follow)[None, :, None] * basis_of(head)
                 + follow[None, :, None] * rest.motion(node, sweep.basis))
        excess = _excess(head, basis, delta, sweep, z_min=z_min, cell=cell)
        worst = float(excess.max())
        before = worst if before is None else before
        if worst <= -margin + 1e-6 or round_ == rounds:
            break
        # A hair more than the excess, so that a vertex pushed lands strictly behind.
        push = excess + margin
        head[:, 2] -= np.where(push > 0, push + 1e-3, 0.0)
    return head, basis, before, worst


def _grid(posed, cell, limits_of, face, faces, z_min):
    """The front limits on a grid covering the points ``posed`` (..., 3)."""
    flat = posed.reshape(-1, 3)
    lo, hi = flat.min(axis=0) - cell, flat.max(axis=0) + cell
    xs = np.arange(lo[0], hi[0] + cell, cell)
    ys = np.arange(lo[1], hi[1] + cell, cell)
    return limits_of(face, faces, xs, ys, z_min=z_min)


def front_excess(head, basis, sweep, *, occlusion, z_min, cell=LIMIT_CELL_MM):
    """How far the cavity stands in front of the face's front limit over a sweep's poses.

    Parameters
    ----------
    head : (V, 3) float array, the cavity at the occlusion pose, mm
    basis : (P, V, 3) float array, its motion, mm per SD
    sweep : conformation.organs.clearance.FaceSweep
    occlusion : (P,) float array, SD units
    z_min : float, mm, crossings behind this z are ignored

    Returns
    -------
    float, mm: the largest ``z - limit`` of any vertex at any pose (negative: behind)
    """
    delta = sweep.alphas - np.asarray(occlusion, dtype=np.float64)[None]
    return float(_excess(np.asarray(head, dtype=np.float64), np.asarray(basis, dtype=np.float64), delta, sweep,
                         z_min=z_min, cell=cell).max())


def _excess(head, basis, delta, sweep, *, z_min, cell):
    """``z - limit`` of each vertex, the largest over the sweep's poses (mm)."""
    posed = head[None] + np.einsum("nk,kvc->nvc", delta, basis)
    excess = np.full(len(head), -np.inf)
    for face, points in zip(sweep.posed, posed):
        limits = _grid(posed, cell, front_limits, face, sweep.faces, z_min)
        excess = np.maximum(excess, points[:, 2] - limits.at(points)[0])
    return excess
