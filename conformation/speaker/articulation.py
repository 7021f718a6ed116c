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

Two refinements (measured on 60-frame phantom sessions with 0.2 mm noise, seeds 0-4):

- Significance: a coefficient of c_k smaller than ``significance`` (3) standard errors
  (sigma_j / |s_k|, sigma_j the noise SD of coordinate j from the residual of a first pass) is
  set to zero. Without it the still coordinates' noise coefficients (sigma / sqrt(T) each, over
  hundreds of coordinates) tilt each column by ~0.8 mm out of the true subspace: the largest
  principal angle to the truth falls from 17-19 to 8-12 degrees.
- Rotations: after a rotation DOF (jaw_open), its second-order field q = omega x c / 2 times
  (s^2 - 1, orthogonal to s) is taken out of its own points' residual (see ``guided_pca``),
  so the chin's retraction with the square of the jaw rotation does not go into jaw_advance
  (track correlation of jaw_advance 0.96-0.98 -> 0.98-0.99). ``steps`` carries q so
  :func:`guided_scores` does the same.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from runtime.errors import InputError

__all__ = [
    "DEFAULT_RECIPE",
    "OPTIONAL_DOFS",
    "PARTS",
    "SIGN_RULES",
    "ArticulationModel",
    "DofSpec",
    "RecipeError",
    "estimate_alpha",
    "guided_pca",
    "guided_scores",
]

SIGN_RULES = ("+x", "-x", "+y", "-y", "+z", "-z", "aperture")
PARTS = ("all", "upper", "lower")
LIP_GROUPS = ("lips", "lip_contour")
#: DOFs a session may lack the points of: they are skipped (with a note) instead of refused.
OPTIONAL_DOFS = ("larynx",)


class RecipeError(InputError):
    """A DOF of the recipe that the session's points cannot give (none of its points, or still)."""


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


#: The default recipe, in extraction order, signs as in docs/ARCHITECTURE.md ("Conventions").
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


#: DOFs that are rotations (the jaw opens by rotating about the condyles).
ROTATIONS = ("jaw_open",)


def _rotation_rate(points, displacement):
    """omega (3,) of the rigid motion ``displacement_i ~ omega x points_i + v`` (least squares).

    Parameters
    ----------
    points : (M, 3) millimetres; displacement : (M, 3) millimetres per SD
    """
    m = len(points)
    design = np.zeros((3 * m, 6))
    px, py, pz = points[:, 0], points[:, 1], points[:, 2]
    # omega x p = (wy pz - wz py, wz px - wx pz, wx py - wy px)
    design[0::3, 1], design[0::3, 2] = pz, -py
    design[1::3, 0], design[1::3, 2] = -pz, px
    design[2::3, 0], design[2::3, 1] = py, -px
    design[0::3, 3] = design[1::3, 4] = design[2::3, 5] = 1.0
    sol = np.linalg.lstsq(design, displacement.ravel(), rcond=None)[0]
    return sol[:3]


def _sign_value(spec, column, idx, mean, lip_y, all_idx, where):
    if spec.sign == "aperture":
        idx = all_idx
        up = idx[mean[idx, 1] > lip_y]
        lo = idx[mean[idx, 1] <= lip_y]
        if len(up) == 0 or len(lo) == 0:
            raise RecipeError(f"{where}DOF {spec.name!r}: sign 'aperture': expected points of groups "
                              f"{list(spec.groups)} above and below the mouth line, found {len(up)} above "
                              f"and {len(lo)} below")
        return column[up, 1].mean() - column[lo, 1].mean()
    axis = "xyz".index(spec.sign[1])
    value = column[idx, axis].mean()
    return value if spec.sign[0] == "+" else -value


def _extract(r, labels, groups, recipe, mean, lip_y, sigma, k_sig, rotations=(), where=""):
    """One guided-PCA pass over the centred frames ``r`` (T, 3N); see :func:`guided_pca`.

    ``sigma`` (3N,) is the noise SD per coordinate used by the significance test (None: keep
    every coefficient); ``where`` ("file: " or "") starts every error message.
    """
    n = len(labels)
    total = float((r ** 2).sum())
    names, cols, scores, table, notes, steps = [], [], [], [], [], []
    remaining = total

    def significant(coef, regressor):
        # Coefficient c_j of the regression on a regressor u has standard error sigma_j / |u|:
        # keep it only where |c_j| > k_sig standard errors.
        if sigma is None:
            return coef
        se = sigma / np.sqrt(float(regressor @ regressor))
        return np.where(np.abs(coef) > k_sig * se, coef, 0.0)

    for spec in recipe:
        idx = _points_of(spec, groups, labels, mean, lip_y)
        if len(idx) == 0:
            if spec.name in OPTIONAL_DOFS:
                notes.append(f"{spec.name} skipped: the session has no points in {list(spec.groups)}")
                continue
            raise RecipeError(f"{where}groups: DOF {spec.name!r}: expected model points (not skull markers) "
                              f"in groups {list(spec.groups)} (part {spec.part!r}), found none; "
                              f"groups present: {sorted(groups)}")
        axes = np.array(["xyz".index(c) for c in spec.coords])
        coords = (3 * idx[:, None] + axes).ravel()
        sub = r[:, coords]
        _, _, vt = np.linalg.svd(sub, full_matrices=False)
        s = sub @ vt[0]             # the first PC's score (left singular vector times sigma)
        sd = float(s.std())
        if sd <= 1e-12:
            raise RecipeError(f"{where}DOF {spec.name!r}: expected its points in groups {list(spec.groups)} to "
                              f"move, found them still once the earlier DOFs are removed")
        s = s / sd
        c = significant(r.T @ s / float(s @ s), s)
        every = _points_of(DofSpec(spec.name, spec.groups, spec.sign), groups, labels, mean, lip_y)
        sign = 1.0
        if _sign_value(spec, c.reshape(n, 3), idx, mean, lip_y, every, where) < 0:
            s, c, sign = -s, -c, -1.0
        step = {"name": spec.name, "coords": coords.tolist(), "direction": (sign * vt[0]).tolist(), "sd": sd}
        r = r - np.outer(s, c)
        if spec.name in rotations:
            # A rotation's second-order motion (the chin moving back toward the condyle as the
            # jaw opens: |p - axis| theta^2 / 2, ~0.1 mm per SD^2 at the chin, the square of a
            # heavy-tailed score) would otherwise go into a later DOF of the same points (the
            # advance). It follows from the first-order field: for any rotation, and for
            # skinning-weighted rotation too, d = theta K x + theta^2/2 K^2 x, so per SD^2 it is
            # q = omega x c / 2, with omega (rad per SD) the rotation fitted to the column on the
            # DOF's points. Taken out of the residual with s^2 (centred, orthogonal to s), not
            # fitted: a fit would take whatever of a later DOF the square happens to correlate
            # with in a short session. The model itself stays linear.
            own = _points_of(DofSpec(spec.name, spec.groups, spec.sign), groups, labels, mean, lip_y)
            omega = _rotation_rate(mean[own], c.reshape(n, 3)[own])
            q = np.zeros((n, 3))
            q[own] = 0.5 * np.cross(omega, c.reshape(n, 3)[own])
            q = q.ravel()
            skew = float(np.mean(s ** 3))
            r = r - np.outer(s ** 2 - 1.0 - skew * s, q)
            step.update(skew=skew, quadratic=q.tolist(), rotation_rad_per_sd=omega.tolist())
        steps.append(step)
        now = float((r ** 2).sum())
        table.append({"name": spec.name, "points": len(idx), "explained": (remaining - now) / total,
                      "cumulative": 1.0 - now / total, "coefficients": int(np.count_nonzero(c))})
        remaining = now
        names.append(spec.name)
        cols.append(c.reshape(n, 3))
        scores.append(s)
    return names, cols, scores, table, notes, steps, r


def guided_pca(frames, labels, groups, *, recipe=DEFAULT_RECIPE, significance=3.0, rotations=ROTATIONS,
               where=None):
    """Extract the recipe's DOFs from frames of model points.

    Parameters
    ----------
    frames : (T, N, 3) float64, millimetres, head motion removed, no gaps
    labels : list of str, length N
    groups : dict of str -> list of str
    recipe : sequence of DofSpec
    significance : float or None
        Regression coefficients (of the columns and of the second-order terms) smaller than
        ``significance`` standard errors are set to zero. A coordinate the DOF does not move
        gets a coefficient of pure noise, ``sigma / sqrt(T)`` per SD; summed over the hundreds
        of still coordinates that noise would turn every column out of the true subspace (on
        60-frame phantom sessions with 0.2 mm noise, 10-12 degrees for the lip DOFs). The noise
        SD per coordinate comes from the residual of a first pass without the test
        (``T - P - 1`` degrees of freedom). None: keep every coefficient (one pass).
    rotations : sequence of str
        DOFs that are rotations: after each, its second-order motion, predicted from its column
        (``q = omega x c / 2`` on the DOF's points, omega fitted as a rigid rotation rate to the
        column there), times its centred square is taken out of the residual. A regression of
        the residual on the square was tried instead and rejected: in a 60-frame session the
        square correlates by chance (up to 0.2-0.3) with later DOFs and takes part of them.
    where : str, optional
        The session's file, named in :class:`RecipeError` messages.

    Returns
    -------
    ArticulationModel

    Raises
    ------
    RecipeError
        When a DOF not in :data:`OPTIONAL_DOFS` finds none of its points, or they do not move.
    ValueError
        When the frames are malformed or do not vary.
    """
    x = np.asarray(frames, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != (len(labels), 3):
        raise ValueError(f"frames must be (T, {len(labels)}, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("frames contain NaN or inf (fill the gaps first)")
    if significance is not None and not (np.isfinite(significance) and significance >= 0):
        raise ValueError(f"significance: expected a number >= 0 or None, found {significance!r}")
    t_n, n = x.shape[:2]
    if t_n < 3:
        raise ValueError(f"guided PCA needs at least 3 frames, found {t_n}")
    mean = x.mean(axis=0)
    r = (x - mean).reshape(t_n, 3 * n)
    if float((r ** 2).sum()) <= 0:
        raise ValueError("the frames do not vary: nothing to extract")
    pos = {s: i for i, s in enumerate(labels)}
    # The mouth line: the corners' height where the session names them, else the lip points'.
    corners = [pos[s] for s in ("cheilion_l", "cheilion_r") if s in pos]
    lips = corners or [pos[s] for g in LIP_GROUPS for s in groups.get(g, ()) if s in pos]
    lip_y = float(mean[lips, 1].mean()) if lips else float(mean[:, 1].mean())

    at = f"{where}: " if where else ""
    out = _extract(r, labels, groups, recipe, mean, lip_y, None, None, rotations, at)
    if significance is not None:
        # The noise per coordinate: what the first pass leaves, over its residual degrees of
        # freedom (the mean and a score per DOF).
        dof = max(t_n - 1 - len(out[0]), 1)
        sigma = np.sqrt((out[-1] ** 2).sum(axis=0) / dof)
        out = _extract(r, labels, groups, recipe, mean, lip_y, sigma, float(significance), rotations, at)
    names, cols, scores, table, notes, steps, res = out
    return ArticulationModel(labels=list(labels), mean=mean, columns=np.array(cols), scores=np.stack(scores, axis=1),
                             names=names, variance=table, notes=notes, residual=res.reshape(t_n, n, 3), steps=steps)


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
        s = r[:, st["coords"]] @ np.asarray(st["direction"]) / st["sd"]
        out[:, k] = s
        r = r - np.outer(s, cols[k])
        if "quadratic" in st:               # the DOF's second-order term, as guided_pca took it out
            r = r - np.outer(s ** 2 - 1.0 - st["skew"] * s, np.asarray(st["quadratic"]))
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
