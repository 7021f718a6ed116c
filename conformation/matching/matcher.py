"""3D-to-3D matching: deform a generic source mesh onto a target surface or point set.

The method (docs/ARCHITECTURE.md, "Matching"; octree-spline matching in
the spirit of Szeliski & Lavallée) composes a global linear map with a hierarchy of trilinear
lattices::

    T(x) = a + sum_l u_l(a),   a = M x    (M: 4x4 rigid, similarity or affine)

and minimises, stage by stage with Levenberg-Marquardt on a sparse Jacobian
(:mod:`conformation.matching.solver`)::

    E = mean_i d(T(s_i), S_target)^2                          source points to target surface
      + rw * mean_k |T(p_k) - q_k|^2                          paired feature points
      + [symmetric] mean_j d(t_j, T(S_source))^2              target points to matched source
      + sum_l lambda_l * mean_edges |d_a - d_b|^2 / h_l^2     membrane on node displacements

Stages: rigid (6 parameters), then optionally similarity (7) or affine (12), then lattice
levels with ``cells * 2**l`` cells along the longest side of the source's box. Level 0 is
active over every cell holding a source point; level l > 0 only over the cells where the
residual after level l - 1 stayed above its median (octree-style refinement). The terms and
which points take part: :mod:`conformation.matching.terms`; the stages and the regulariser,
which scales with the source points that support each node: :mod:`conformation.matching.stages`.

Defaults, chosen by measurement on ``benchmarks/matching.py``'s family of cases (sparse and
dense sources, open meshes with holes, noisy partial scans, small and large warps; the figures
are in docs/ARCHITECTURE.md, "Matching"):

- three full lattice levels (4, 8, 16 cells along the source's longest side), then
  *normal-only* levels (each node moves along one normal; ``normal_levels="auto"``) while a
  level's cells are at least a quarter of the source's median edge and the median residual is
  still above the target's roughness (its vertex noise, for a scan): a sparse source follows
  the surface between its vertices, a dense or noisy one stops after the full levels;
- a regulariser that grows as fewer source points support each lattice node
  (:mod:`conformation.matching.stages`);
- landmark weight ``rw = 10`` in the global stages (the pairs place the source), then
  ``rw_lattice = 3`` at lattice level 0, lowered in proportion below 200 source points per
  pair (with few points around it, a pair outweighs the surface and its own placement error
  spreads to its neighbours), and ``rw_final = 0.3`` from level 1 on;
- on a noisy target, normals averaged over their neighbours (noisy face normals push points
  sideways), and everywhere, source points whose normal disagrees with the target's by more
  than 60 degrees left out (the side of the head onto the edge of a face scan);
- no symmetric term: it lowers the error on every case of the benchmark, by 3 to 30 %, but
  costs 2 to 19 times the time, more than trimesh's whole match on small meshes.

Distances are point-to-plane, linearised with the closest point's normal; closest points are
exact by default (see :mod:`conformation.matching.distance` for the measured comparison with a
precomputed distance field). Points whose closest point lies on an open border of the other
surface are left out of that term, so a whole head can be matched onto a face-only scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from conformation.matching.distance import ExactSurface, PointSet
from conformation.matching.geometry import median_edge
from conformation.matching.stages import (StageReport, global_stage, lattice_box,
                                          lattice_stage)
from conformation.matching.stages import rotation as _rotation  # noqa: F401  (tests use it)
from conformation.matching.terms import Problem, border_mask
from runtime.errors import InputError

__all__ = ["MatchingError", "MatchResult", "MatchReport", "StageReport", "Transform", "match",
           "similarity_from_pairs"]

_LINEAR = (None, "similarity", "affine")
#: Normal-only levels that ``normal_levels="auto"`` adds at most.
AUTO_NORMAL_LEVELS = 5
#: A normal-only level is added while its cells are at least this fraction of the source's
#: median edge.
AUTO_EDGE_FRACTION = 0.25
#: Source points per landmark pair below which ``rw_lattice`` is lowered in proportion.
POINTS_PER_PAIR = 200.0


class MatchingError(InputError):
    """Matching input that cannot be used as given (shapes, indices, values, an alignment
    with no overlap)."""


# ----------------------------------------------------------------------------- results


class MatchReport:
    """Distances after matching, in the units of the inputs.

    Attributes
    ----------
    source_distances : (Ns,) float64
        Distance of every transformed source vertex to the target.
    source_used : (Ns,) bool
        Source points whose closest target point is a proper projection (not on an open
        border) with a compatible normal; the summary figures are over these.
    target_distances : (Nt,) float64
        Distance of every target point to the transformed source surface. Computed on first
        access (on a 35k-point target, 0.4 s: a third of a whole match).
    target_used : (Nt,) bool
        Target points whose closest point on the matched source is not on its open border.
    landmark_errors : dict[str, float]
        |T(p_k) - q_k| per paired feature point.
    stages : list[StageReport]
    """

    def __init__(self, source_distances, source_used, landmark_errors, target_side,
                 stages=None):
        self.source_distances = source_distances
        self.source_used = source_used
        self.landmark_errors = landmark_errors
        self.stages = list(stages or [])
        self._target_side = target_side
        self._target = None

    def _target_pair(self):
        if self._target is None:
            self._target = self._target_side()
        return self._target

    @property
    def target_distances(self):
        return self._target_pair()[0]

    @property
    def target_used(self):
        return self._target_pair()[1]

    @property
    def source_to_target_mean(self):
        return float(self.source_distances[self.source_used].mean())

    @property
    def source_to_target_max(self):
        return float(self.source_distances[self.source_used].max())

    @property
    def target_to_source_mean(self):
        return float(self.target_distances[self.target_used].mean())

    @property
    def target_to_source_max(self):
        return float(self.target_distances[self.target_used].max())

    def to_dict(self):
        """JSON-ready summary (no per-point arrays)."""
        lm = list(self.landmark_errors.values())
        return {
            "source_to_target": {"mean": self.source_to_target_mean,
                                 "max": self.source_to_target_max,
                                 "points": int(self.source_used.sum()),
                                 "left_out": int((~self.source_used).sum())},
            "target_to_source": {"mean": self.target_to_source_mean,
                                 "max": self.target_to_source_max,
                                 "points": int(self.target_used.sum()),
                                 "left_out": int((~self.target_used).sum())},
            "landmarks": {"errors": {k: float(v) for k, v in self.landmark_errors.items()},
                          "mean": float(np.mean(lm)) if lm else None,
                          "max": float(np.max(lm)) if lm else None},
            "stages": [vars(s).copy() for s in self.stages],
            "seconds": float(sum(s.seconds for s in self.stages)),
        }


@dataclass
class Transform:
    """The matching transform ``T(x) = a + sum_l u_l(a)``, ``a = matrix @ [x, 1]``.

    Attributes
    ----------
    matrix : (4, 4) float64
        Global rigid / similarity / affine part.
    lattices : list[Lattice]
        Free-form levels, coarse to fine.
    """

    matrix: np.ndarray
    lattices: list

    def linear(self, points):
        """Global part only: (N, 3) -> (N, 3)."""
        points = np.asarray(points, dtype=np.float64)
        return points @ self.matrix[:3, :3].T + self.matrix[:3, 3]

    def displacement(self, a):
        """Sum of lattice displacements at globally mapped points ``a`` (N, 3)."""
        out = np.zeros_like(a)
        for lat in self.lattices:
            out += lat.displace(a)
        return out

    def __call__(self, points):
        """Map any points (N, 3) the way the source was mapped (helper points, other meshes)."""
        a = self.linear(points)
        return a + self.displacement(a)

    def inverse(self, points, *, iterations=100, tol=1e-10):
        """Pseudo-inverse: ``x`` with ``T(x) = y`` for each ``y`` in ``points`` (N, 3).

        The lattice part is inverted by the fixed-point iteration ``a <- y - u(a)``, which
        converges where the field's Lipschitz constant is below 1 (no folding); the global
        part by its matrix inverse. Points where the iteration has not reached ``tol``
        (relative to the lattice box) after ``iterations`` steps raise ``ArithmeticError``;
        inside the converged region ``T(inverse(y))`` equals ``y`` to ``tol``.
        """
        y = np.asarray(points, dtype=np.float64)
        a = y.copy()
        scale = max((lat.h for lat in self.lattices), default=1.0)
        for _ in range(iterations):
            new = y - self.displacement(a)
            change = np.abs(new - a).max() if len(a) else 0.0
            a = new
            if change <= tol * scale:
                break
        else:
            if self.lattices:
                raise ArithmeticError(
                    f"Transform.inverse: fixed point not reached in {iterations} iterations "
                    f"(last change {change:.3g}); the deformation may fold")
        lin = np.linalg.inv(self.matrix)
        return a @ lin[:3, :3].T + lin[:3, 3]


@dataclass
class MatchResult:
    """Matching output.

    Attributes
    ----------
    vertices : (Ns, 3) float64
        Transformed source vertices.
    faces : (F, 3) int64 or None
        Source faces (unchanged topology).
    transform : Transform
        Callable mapping any points; ``transform.inverse`` is its pseudo-inverse.
    report : MatchReport
    """

    vertices: np.ndarray
    faces: np.ndarray | None
    transform: Transform
    report: MatchReport

    def inverse(self, points):
        """Shorthand for ``transform.inverse(points)``."""
        return self.transform.inverse(points)


# ----------------------------------------------------------------------------- inputs


def _as_geometry(obj, what):
    """(vertices (N, 3) float64, faces (F, 3) int64 or None) from a mesh, a (V, F) pair or an
    (N, 3) array."""
    if hasattr(obj, "vertices"):
        v = np.asarray(obj.vertices, dtype=np.float64)
        f = getattr(obj, "faces", None)
    elif isinstance(obj, tuple) and len(obj) == 2:
        v, f = np.asarray(obj[0], dtype=np.float64), obj[1]
    else:
        v, f = np.asarray(obj, dtype=np.float64), None
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
        raise MatchingError(f"{what}: expected vertices of shape (N >= 3, 3), found {v.shape}")
    if not np.all(np.isfinite(v)):
        raise MatchingError(f"{what}: vertices contain NaN or inf")
    if f is not None:
        f = np.asarray(f, dtype=np.int64)
        if f.size == 0:
            f = None
        elif f.ndim != 2 or f.shape[1] != 3:
            raise MatchingError(f"{what}: expected faces of shape (F, 3), found {f.shape}")
        elif f.min() < 0 or f.max() >= len(v):
            raise MatchingError(f"{what}: face index out of range [0, {len(v)}): "
                             f"found {f.min()}..{f.max()}")
    return v, f


def _landmark_points(marks, vertices, what):
    """Dict name -> (3,) point from a dict of vertex indices / points, or None."""
    if marks is None:
        return {}
    if not isinstance(marks, dict):
        arr = np.asarray(marks)
        marks = {str(i): m for i, m in enumerate(arr)}
    out = {}
    for name, m in marks.items():
        m = np.asarray(m)
        if m.ndim == 0:
            i = int(m)
            if not 0 <= i < len(vertices):
                raise MatchingError(f"{what}[{name!r}]: vertex index {i} out of range "
                                 f"[0, {len(vertices)})")
            out[name] = vertices[i]
        elif m.shape == (3,):
            if not np.all(np.isfinite(m)):
                raise MatchingError(f"{what}[{name!r}]: point is not finite: {m.tolist()}")
            out[name] = m.astype(np.float64)
        else:
            raise MatchingError(f"{what}[{name!r}]: expected a vertex index or [x, y, z], "
                             f"found shape {m.shape}")
    return out


def similarity_from_pairs(p, q, *, scale=True):
    """Least-squares similarity (Umeyama 1991) mapping points p onto q.

    Parameters
    ----------
    p, q : (K, 3) float64, K >= 3
    scale : bool
        False gives the rigid (Kabsch) solution.

    Returns
    -------
    (4, 4) float64 matrix M with ``q ~ M @ [p, 1]``.
    """
    p = np.asarray(p, float)
    q = np.asarray(q, float)
    mp, mq = p.mean(axis=0), q.mean(axis=0)
    pc, qc = p - mp, q - mq
    u, s, vt = np.linalg.svd(qc.T @ pc)
    d = np.ones(3)
    d[2] = np.sign(np.linalg.det(u @ vt)) or 1.0
    r = u @ np.diag(d) @ vt
    c = float((s * d).sum() / (pc ** 2).sum()) if scale else 1.0
    m = np.eye(4)
    m[:3, :3] = c * r
    m[:3, 3] = mq - c * r @ mp
    return m


# ----------------------------------------------------------------------------- matching


def _transform(prob):
    return Transform(prob.matrix.copy(), list(prob.lattices))


def _refine_points(prob, transform):
    """Points whose cells the next level refines, in globally mapped coordinates: source
    points above the median residual, the source corners under target points above theirs
    (symmetric term), and the landmarks; and the median residual of the source points."""
    ys = transform(prob.src_v)
    a_now = transform.linear(prob.src_v)
    c = prob.closest(ys)
    ds = np.abs(c.residuals(ys))
    used = prob.usable(c, ys)
    median = float(np.median(ds[used])) if used.any() else 0.0
    pts = [a_now[used & (ds > median)]] if used.any() else []
    if prob.symmetric:
        cs = ExactSurface(ys, prob.src_f).query(prob.sym_points)
        dt = np.abs(cs.residuals(prob.sym_points))
        used_t = border_mask(cs, prob.sym_points, prob.border_cos) if prob.trim_source \
            else np.ones(len(dt), bool)
        if used_t.any():
            hi_t = used_t & (dt > np.median(dt[used_t]))
            pts.append(a_now[prob.src_f[cs.triangles[hi_t]].ravel()])
    if len(prob.lm_src):
        pts.append(transform.linear(prob.lm_src))
    return (np.concatenate(pts) if pts else np.zeros((0, 3))), median


def _report(prob, transform, names):
    """Matched vertices and the report: source side now, target side on first access."""
    ys = transform(prob.src_v)
    c = prob.closest(ys) if prob.target_exact is prob.target else prob.target_exact.query(ys)
    ds = np.linalg.norm(ys - c.points, axis=1)
    used_s = prob.usable(c, ys)
    if not used_s.any():
        raise MatchingError("matching: no source point projects onto the target surface; "
                            "check the initial alignment or give landmarks")

    def target_side():
        if prob.src_f is not None:
            cs = ExactSurface(ys, prob.src_f).query(prob.tgt_v)
        else:
            cs = PointSet(ys).query(prob.tgt_v)
        dt = np.linalg.norm(prob.tgt_v - cs.points, axis=1)
        used_t = border_mask(cs, prob.tgt_v, prob.border_cos) if prob.trim_source else \
            np.ones(len(dt), bool)
        if not used_t.any():
            raise MatchingError("matching: no target point projects onto the matched source "
                                "surface; check the initial alignment or give landmarks")
        return dt, used_t

    lm = transform(prob.lm_src) if len(names) else np.zeros((0, 3))
    errors = {n: float(e) for n, e in zip(names, np.linalg.norm(lm - prob.lm_tgt, axis=1))}
    return ys, MatchReport(ds, used_s, errors, target_side)


def lattice_landmark_weight(rw_lattice, points, pairs):
    """The landmark weight at lattice level 0: ``rw_lattice`` for ``POINTS_PER_PAIR`` or more
    source points per pair, in proportion below."""
    return float(rw_lattice) * min(1.0, points / max(pairs, 1) / POINTS_PER_PAIR)


def _count(value):
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 0


def _check(levels, normal_levels, linear, rw, rw_lattice, rw_final, stiffness, normal_cos):
    if linear not in _LINEAR:
        raise MatchingError(f"linear: expected one of {_LINEAR}, found {linear!r}")
    if not _count(levels):
        raise MatchingError(f"levels: expected an integer >= 0, found {levels!r}")
    if not (normal_levels == "auto" or _count(normal_levels)):
        raise MatchingError(f"normal_levels: expected 'auto' or an integer >= 0, found "
                            f"{normal_levels!r}")
    for name, value in (("rw", rw), ("rw_lattice", rw_lattice), ("rw_final", rw_final),
                        ("stiffness", stiffness)):
        if value is not None and (not np.isfinite(value) or value < 0):
            raise MatchingError(f"{name}: expected a finite value >= 0, found {value!r}")
    if normal_cos is not None and not -1.0 <= normal_cos <= 1.0:
        raise MatchingError(f"normal_cos: expected a value in [-1, 1] or None, found "
                            f"{normal_cos!r}")


def match(source, target, *, source_landmarks=None, target_landmarks=None, symmetric=False,
          rw=10.0, rw_lattice=3.0, rw_final=0.3, linear=None, levels=3, normal_levels="auto",
          cells=4, stiffness=1e-3, distance="exact", iterations=20, border_cos=0.8, normal_cos=0.5,
          symmetric_points=8000, initial=None):
    """Match a source mesh onto a target mesh or point set.

    Parameters
    ----------
    source : mesh-like
        Object with ``vertices`` (Ns, 3) and ``faces`` (F, 3) (e.g. ``trimesh.Trimesh``), a
        ``(vertices, faces)`` pair, or an (Ns, 3) array (no symmetric term then).
    target : mesh-like or (Nt, 3) array
        Target surface, or point set with or without triangles.
    source_landmarks, target_landmarks : dict or None
        ``{name: vertex index}`` or ``{name: [x, y, z]}``; pairs are the names in both. Source
        points need not be vertices: they follow the transform.
    symmetric : bool
        Add the target-to-transformed-source term.
    rw : float
        Weight of the feature-point term relative to the surface term (both are means over
        their points) in the global stages.
    rw_lattice : float
        The same at lattice level 0, for 200 or more source points per pair; lowered in
        proportion below that.
    rw_final : float
        Weight from lattice level 1 on.
    linear : {None, 'similarity', 'affine'}
        Optional stage after the rigid one.
    levels : int
        Full lattice levels (three unknowns per node; 0: global stages only).
    normal_levels : 'auto' or int
        Normal-only levels after the full ones (one unknown per node, along the surface
        normal). ``'auto'``: added while a level's cells are at least a quarter of the
        source's median edge and the median residual is above the target's roughness (at
        most 5); an integer: that many.
    cells : int
        Cells along the longest side of the source's box at level 0; doubled per level.
    stiffness : float
        Membrane weight at level 0, relative to the squared box diagonal, for nodes that see
        8 source points each (scaled by 8 / points per node; divided by 4 per level).
    distance : {'exact', 'field'}
        Closest-point method for the target (see :mod:`conformation.matching.distance`).
    iterations : int
        Accepted LM steps at most per stage.
    border_cos : float
        A closest point counts as a proper projection when the direction to it is within
        ``arccos(border_cos)`` of its triangle's normal; other points are left out (open
        borders only).
    normal_cos : float or None
        Source points whose vertex normal is farther than ``arccos(normal_cos)`` from the
        target's normal at their closest point are left out; None keeps them.
    symmetric_points : int
        Target points used by the symmetric term at most (a fixed random subset of larger
        targets; the report still measures all of them).
    initial : (4, 4) float64 or None
        Starting global matrix. Default: the landmark similarity (rigid if ``linear`` is
        None) when 3 or more pairs exist, else centroid alignment.

    Returns
    -------
    MatchResult

    Raises
    ------
    MatchingError
        Malformed geometry, landmarks or settings, or no overlap after the match.
    """
    _check(levels, normal_levels, linear, rw, rw_lattice, rw_final, stiffness, normal_cos)
    if distance not in ("exact", "field"):
        raise MatchingError(f"distance: expected 'exact' or 'field', found {distance!r}")
    src_v, src_f = _as_geometry(source, "source")
    tgt_v, tgt_f = _as_geometry(target, "target")
    src_lm = _landmark_points(source_landmarks, src_v, "source_landmarks")
    tgt_lm = _landmark_points(target_landmarks, tgt_v, "target_landmarks")
    names = sorted(set(src_lm) & set(tgt_lm))
    prob = Problem(src_v, src_f, tgt_v, tgt_f,
                   np.array([src_lm[n] for n in names]).reshape(-1, 3),
                   np.array([tgt_lm[n] for n in names]).reshape(-1, 3),
                   symmetric=symmetric, distance=distance, border_cos=border_cos,
                   normal_cos=normal_cos, symmetric_points=int(symmetric_points))
    if initial is not None:
        prob.matrix = np.asarray(initial, dtype=np.float64).reshape(4, 4).copy()
    elif len(names) >= 3:
        prob.matrix = similarity_from_pairs(prob.lm_src, prob.lm_tgt, scale=linear is not None)
    else:
        prob.matrix[:3, 3] = tgt_v.mean(axis=0) - src_v.mean(axis=0)

    stages = []
    prob.rw = rw
    stages.append(global_stage(prob, "rigid", iterations))
    if linear is not None:
        stages.append(global_stage(prob, linear, iterations))
    full = int(levels)
    most = full + (AUTO_NORMAL_LEVELS if normal_levels == "auto" else int(normal_levels)) \
        if full > 0 else 0
    if most > 0:
        tr = _transform(prob)
        box = lattice_box(tr.linear(src_v), cells)
        refine = tr.linear(src_v)
        lattice0 = lattice_landmark_weight(rw_lattice, len(src_v), len(names))
        later = rw_final
        scale = float(np.cbrt(abs(np.linalg.det(prob.matrix[:3, :3]))))
        edge = median_edge(src_v, src_f) * scale if src_f is not None else 0.0
        for level in range(most):
            prob.rw = lattice0 if level == 0 else later
            report, lat = lattice_stage(prob, level, box, stiffness, refine, iterations,
                                        normal_only=level >= full)
            prob.lattices.append(lat)
            stages.append(report)
            if level == most - 1:
                break
            # With normal_levels="auto", a normal-only level is worth adding while its cells
            # are not much finer than the source's vertex spacing and the residual is still
            # above the target's own roughness.
            auto_next = level + 1 >= full and normal_levels == "auto"
            if auto_next and lat.h / 2 < AUTO_EDGE_FRACTION * edge:
                break
            refine, median = _refine_points(prob, _transform(prob))
            if auto_next and median <= prob.noise:
                break
            if len(refine) == 0:
                break
    transform = _transform(prob)
    vertices, report = _report(prob, transform, names)
    report.stages = stages
    return MatchResult(vertices=vertices, faces=src_f, transform=transform, report=report)
