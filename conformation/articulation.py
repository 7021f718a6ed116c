"""The low-definition articulatory model: guided PCA of the fleshpoint frames (method section 4).

For frames X (T, 3N) of the N non-skull fleshpoints, head motion removed::

    R_0 = X - mean(X)
    for each DOF k in recipe order:
        s_k = R_{k-1}[:, G_k] v_k          v_k: first right singular vector of R_{k-1}[:, G_k]
        s_k <- sign_k * s_k / std(s_k)     unit variance over the frames, sign fixed by rule
        c_k = R_{k-1}^T s_k / (s_k . s_k)  least-squares regression of the whole residual on s_k
        R_k = R_{k-1} - s_k c_k^T

G_k are the coordinates of the DOF's point groups. The scores s_k are the frames' alpha in SD
units; the columns c_k (mm per SD) are the low-definition articulation basis. The sign rule
compares the mean displacement of the DOF's points along an axis (``"+y"``: up, ``"-y"``: down,
``"+z"``: forward) or, for ``"aperture"``, the upper points' mean dy minus the lower points'
(upper and lower of the mouth line, the mean height of the lip points at the mean shape).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "DEFAULT_RECIPE",
    "PARTS",
    "SIGN_RULES",
    "ArticulationModel",
    "DofSpec",
    "estimate_alpha",
    "guided_pca",
    "guided_scores",
]

SIGN_RULES = ("+x", "-x", "+y", "-y", "+z", "-z", "aperture")
PARTS = ("all", "upper", "lower")
LIP_GROUPS = ("lips", "lip_contour")


@dataclass(frozen=True)
class DofSpec:
    """One DOF of the recipe: extracted from ``groups`` (``part`` of them), sign by ``sign``."""

    name: str
    groups: tuple
    sign: str
    part: str = "all"
    coords: str = "xyz"

    def __post_init__(self):
        if not self.coords or set(self.coords) - set("xyz") or len(set(self.coords)) != len(self.coords):
            raise ValueError(f"DOF {self.name!r}: coords: expected distinct letters of 'xyz', found {self.coords!r}")
        if self.sign not in SIGN_RULES:
            raise ValueError(f"DOF {self.name!r}: sign: expected one of {SIGN_RULES}, found {self.sign!r}")
        if self.part not in PARTS:
            raise ValueError(f"DOF {self.name!r}: part: expected one of {PARTS}, found {self.part!r}")
        if not self.groups:
            raise ValueError(f"DOF {self.name!r}: groups: expected at least one group")


#: The default recipe, in extraction order (DESIGN.md "Parameters"; the issue's signs).
#: jaw_open is the jaw *height* (y of the jaw and chin points) and jaw_advance their z: on all
#: three coordinates the first PC of the chin mixes the two (a rotation about the condyle moves
#: the chin down *and back*). lip_round is taken from the upper lip, which the jaw's advance
#: does not carry forward; lip_open from the lower lip, whose residual after the jaw is lip
#: opening alone (the upper lip's is shared with lip_raise); lip_raise from the upper lip's
#: heights. Measured on 60-frame phantom sessions (seed 3, trajectories 3 and 5), correlation
#: of the extracted alpha with the truth: with all coordinates of both lips 0.95/0.97/0.91 for
#: lip_round/lip_raise/jaw_advance; with this recipe 0.99/0.99/0.98.
DEFAULT_RECIPE = (
    DofSpec("jaw_open", ("jaw", "chin"), "-y", coords="y"),
    DofSpec("lip_round", LIP_GROUPS, "+z", part="upper"),
    DofSpec("lip_open", LIP_GROUPS, "aperture", part="lower", coords="y"),
    DofSpec("lip_raise", LIP_GROUPS, "+y", part="upper", coords="y"),
    DofSpec("jaw_advance", ("jaw", "chin"), "+z", coords="z"),
    DofSpec("larynx", ("throat",), "+y", coords="y"),
)


@dataclass
class ArticulationModel:
    """Guided-PCA result on the model points.

    Attributes
    ----------
    labels : list of str, the N model points (skull markers excluded)
    mean : (N, 3) float64, millimetres
    columns : (P, N, 3) float64, millimetres per SD
    scores : (T, P) float64, SD units (alpha of the training frames)
    names : list of str, the P extracted DOFs in order
    variance : list of dict, per DOF: name, explained, cumulative (fractions of the total)
    notes : list of str, DOFs skipped and why
    residual : (T, N, 3) float64, what the P DOFs leave
    steps : list of dict, per DOF the coordinates it was extracted from (``coords``: flat
        indices into the (N * 3) frame), its first-PC direction (``direction``, sign included)
        and ``sd``, so :func:`guided_scores` gives new frames the same alpha
    """

    labels: list
    mean: np.ndarray
    columns: np.ndarray
    scores: np.ndarray
    names: list
    variance: list
    notes: list = field(default_factory=list)
    residual: np.ndarray | None = None
    steps: list = field(default_factory=list)

    @property
    def explained(self):
        """Fraction of the total variance the P DOFs explain."""
        return self.variance[-1]["cumulative"] if self.variance else 0.0

    def reconstruct(self, alpha):
        """(T, N, 3) model points at alpha (T, P)."""
        return self.mean + np.einsum("tp,pnc->tnc", np.atleast_2d(alpha), self.columns)


def _points_of(spec, groups, labels, mean, lip_y):
    pos = {s: i for i, s in enumerate(labels)}
    idx = sorted({pos[s] for g in spec.groups for s in groups.get(g, ()) if s in pos})
    idx = np.array(idx, dtype=np.int64)
    if spec.part != "all" and len(idx):
        above = mean[idx, 1] > lip_y
        idx = idx[above] if spec.part == "upper" else idx[~above]
    return idx


def _sign_value(spec, column, idx, mean, lip_y, all_idx):
    if spec.sign == "aperture":
        idx = all_idx
        up = idx[mean[idx, 1] > lip_y]
        lo = idx[mean[idx, 1] <= lip_y]
        if len(up) == 0 or len(lo) == 0:
            raise ValueError(f"DOF {spec.name!r}: sign 'aperture' needs points above and below the mouth line")
        return column[up, 1].mean() - column[lo, 1].mean()
    axis = "xyz".index(spec.sign[1])
    value = column[idx, axis].mean()
    return value if spec.sign[0] == "+" else -value


def guided_pca(frames, labels, groups, *, recipe=DEFAULT_RECIPE):
    """Extract the recipe's DOFs from frames of model points.

    Parameters
    ----------
    frames : (T, N, 3) float64, millimetres, head motion removed, no gaps
    labels : list of str, length N
    groups : dict of str -> list of str
    recipe : sequence of DofSpec

    Returns
    -------
    ArticulationModel

    Raises
    ------
    ValueError
        When a DOF other than ``larynx`` finds none of its points, or the frames do not vary.
    """
    x = np.asarray(frames, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != (len(labels), 3):
        raise ValueError(f"frames must be (T, {len(labels)}, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("frames contain NaN or inf (fill the gaps first)")
    t_n, n = x.shape[:2]
    if t_n < 3:
        raise ValueError(f"guided PCA needs at least 3 frames, found {t_n}")
    mean = x.mean(axis=0)
    r = (x - mean).reshape(t_n, 3 * n)
    total = float((r ** 2).sum())
    if total <= 0:
        raise ValueError("the frames do not vary: nothing to extract")
    pos = {s: i for i, s in enumerate(labels)}
    # The mouth line: the corners' height where the session names them, else the lip points'.
    corners = [pos[s] for s in ("cheilion_l", "cheilion_r") if s in pos]
    lips = corners or [pos[s] for g in LIP_GROUPS for s in groups.get(g, ()) if s in pos]
    lip_y = float(mean[lips, 1].mean()) if lips else float(mean[:, 1].mean())

    names, cols, scores, table, notes, steps = [], [], [], [], [], []
    remaining = total
    for spec in recipe:
        idx = _points_of(spec, groups, labels, mean, lip_y)
        if len(idx) == 0:
            if spec.name == "larynx":
                notes.append(f"larynx skipped: the session has no points in {list(spec.groups)}")
                continue
            raise ValueError(f"DOF {spec.name!r}: no model points in groups {list(spec.groups)} "
                             f"(part {spec.part!r}); groups present: {sorted(groups)}")
        axes = np.array(["xyz".index(c) for c in spec.coords])
        coords = (3 * idx[:, None] + axes).ravel()
        sub = r[:, coords]
        _, _, vt = np.linalg.svd(sub, full_matrices=False)
        s = sub @ vt[0]             # the first PC's score (left singular vector times sigma)
        sd = float(s.std())
        if sd <= 1e-12:
            raise ValueError(f"DOF {spec.name!r}: its points do not move once earlier DOFs are removed")
        s = s / sd
        c = r.T @ s / float(s @ s)
        every = _points_of(DofSpec(spec.name, spec.groups, spec.sign), groups, labels, mean, lip_y)
        sign = 1.0
        if _sign_value(spec, c.reshape(n, 3), idx, mean, lip_y, every) < 0:
            s, c, sign = -s, -c, -1.0
        steps.append({"name": spec.name, "coords": coords.tolist(), "direction": (sign * vt[0]).tolist(), "sd": sd})
        r = r - np.outer(s, c)
        now = float((r ** 2).sum())
        table.append({"name": spec.name, "points": len(idx), "explained": (remaining - now) / total,
                      "cumulative": 1.0 - now / total})
        remaining = now
        names.append(spec.name)
        cols.append(c.reshape(n, 3))
        scores.append(s)
    return ArticulationModel(labels=list(labels), mean=mean, columns=np.array(cols), scores=np.stack(scores, axis=1),
                             names=names, variance=table, notes=notes, residual=r.reshape(t_n, n, 3), steps=steps)


def guided_scores(mean, columns, steps, points):
    """Alpha of new frames by the guided-PCA steps themselves (the training frames get their
    training scores back exactly).

    Parameters
    ----------
    mean : (N, 3), columns : (P, N, 3), steps : list of dict (``ArticulationModel.steps``)
    points : (T, N, 3) float64, same frame and points as the model

    Returns
    -------
    (T, P) float64
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[1:] != np.shape(mean):
        raise ValueError(f"points must be (T, {np.shape(mean)[0]}, 3), got {pts.shape}")
    r = (pts - mean).reshape(len(pts), -1)
    cols = np.asarray(columns, dtype=np.float64).reshape(len(columns), -1)
    out = np.empty((len(pts), len(steps)))
    for k, st in enumerate(steps):
        out[:, k] = r[:, st["coords"]] @ np.asarray(st["direction"]) / st["sd"]
        r = r - np.outer(out[:, k], cols[k])
    return out


def estimate_alpha(mean, columns, points):
    """Least-squares alpha of frames given a linear point model.

    Solves ``min_alpha || points - mean - sum_k alpha_k columns_k ||^2`` per frame over every
    point and coordinate.

    Parameters
    ----------
    mean : (N, 3) float64
    columns : (P, N, 3) float64
    points : (T, N, 3) or (N, 3) float64, same frame as the model

    Returns
    -------
    (T, P) or (P,) float64
    """
    mean = np.asarray(mean, dtype=np.float64)
    columns = np.asarray(columns, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64)
    single = pts.ndim == 2
    pts = np.atleast_3d(pts) if not single else pts[None]
    if pts.shape[1:] != mean.shape or columns.shape[1:] != mean.shape:
        raise ValueError(f"points must be (T, {mean.shape[0]}, 3) and columns (P, {mean.shape[0]}, 3), "
                         f"got {pts.shape} and {columns.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points contain NaN or inf")
    design = columns.reshape(len(columns), -1).T                 # (3N, P)
    alpha = np.linalg.lstsq(design, (pts - mean).reshape(len(pts), -1).T, rcond=None)[0].T
    return alpha[0] if single else alpha
