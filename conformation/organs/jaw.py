"""The jaw's kinematics from the fleshpoints: a rigid fit of the jaw and chin points' motion.

Along ``jaw_open`` the jaw turns about the condyle axis, so the jaw and chin points' displacement
per SD (their guided-PCA column) is the first-order field of a rotation::

    d_i = omega x p_i + v          (least squares over the points: 6 unknowns)

The axis runs along ``omega``, through ``c = omega x v / |omega|^2`` (the point of the axis
nearest the origin; ``v = -omega x c`` for a rotation about c), and the rotation is ``|omega|``
radians per SD. Points whose skin only partly follows the bone (near the jaw's edge, where
skinning weights fall off) fit worst: the fit drops the points whose residual is more than
three times the median and refits, until none is dropped. ``jaw_advance`` is a translation
forward: the mean of the kept points' displacement per SD. The fit residual (RMS over the kept
points, mm per SD, and as a fraction of the RMS displacement) says how rigid the motion was.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from conformation.organs.fitting import OrganFitError
from runtime.package import RigidMotion, RigidStep

__all__ = ["JawEstimate", "estimate_jaw", "jaw_from_model", "jaw_motion", "rotation_fit"]


def rotation_fit(points, displacement, weights=None):
    """Least-squares ``omega, v`` of ``displacement_i ~ omega x points_i + v``.

    Parameters
    ----------
    points, displacement : (N, 3) float arrays (mm and mm per SD)
    weights : (N,) float array, optional

    Returns
    -------
    omega : (3,) rad per SD, v : (3,) mm per SD, residual : (N,) mm per SD (per point, norm)
    """
    p = np.asarray(points, dtype=np.float64)
    d = np.asarray(displacement, dtype=np.float64)
    m = len(p)
    design = np.zeros((3 * m, 6))
    # omega x p = (wy pz - wz py, wz px - wx pz, wx py - wy px)
    design[0::3, 1], design[0::3, 2] = p[:, 2], -p[:, 1]
    design[1::3, 0], design[1::3, 2] = -p[:, 2], p[:, 0]
    design[2::3, 0], design[2::3, 1] = p[:, 1], -p[:, 0]
    design[0::3, 3] = design[1::3, 4] = design[2::3, 5] = 1.0
    w = np.ones(m) if weights is None else np.asarray(weights, dtype=np.float64)
    sw = np.repeat(np.sqrt(w), 3)
    sol = np.linalg.lstsq(design * sw[:, None], d.ravel() * sw, rcond=None)[0]
    residual = np.linalg.norm((design @ sol - d.ravel()).reshape(m, 3), axis=1)
    return sol[:3], sol[3:], residual


@dataclass
class JawEstimate:
    """The jaw's rigid motion per SD, as fitted (module docstring).

    Attributes
    ----------
    pivot : (3,) float64, mm: the point of the axis in the midsagittal plane of the points
    axis : (3,) float64, unit; jaw_open turns about it by +degrees_per_sd per SD (right-handed)
    degrees_per_sd : float
    advance_mm_per_sd : (3,) float64, jaw_advance's translation
    residual_mm : float, RMS residual of the rotation fit over the kept points, mm per SD
    residual_fraction : float, the same over the RMS displacement of those points
    points_used, points_given : int
    source : str, how the estimate was made (``"fleshpoints"``, ``"phantom truth"``, ``"lip and chin"``)
    glide_mm_per_sd : (3,) float64, jaw_open's translation (the condyles' glide forward), mm per SD
    """

    pivot: np.ndarray
    axis: np.ndarray
    degrees_per_sd: float
    advance_mm_per_sd: np.ndarray
    residual_mm: float
    residual_fraction: float
    points_used: int
    points_given: int
    source: str = "fleshpoints"
    glide_mm_per_sd: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def to_dict(self):
        return {"pivot_mm": [float(v) for v in self.pivot], "axis": [float(v) for v in self.axis],
                "degrees_per_sd": float(self.degrees_per_sd),
                "advance_mm_per_sd": [float(v) for v in self.advance_mm_per_sd],
                "residual_mm_per_sd": float(self.residual_mm), "residual_fraction": float(self.residual_fraction),
                "points_used": int(self.points_used), "points_given": int(self.points_given), "source": self.source,
                "glide_mm_per_sd": [float(v) for v in self.glide_mm_per_sd]}


def estimate_jaw(points, open_column, advance_column=None, *, max_rounds=10, cut=3.0):
    """Fit the jaw axis to the jaw and chin points' motion per SD.

    Parameters
    ----------
    points : (N, 3) float array, mm, the points at the mean pose (N >= 4)
    open_column : (N, 3) float array, mm per SD of jaw_open at those points
    advance_column : (N, 3) float array, optional, mm per SD of jaw_advance
    max_rounds : int, refits after dropping outliers
    cut : float, a point is dropped when its residual exceeds ``cut`` times the median

    Returns
    -------
    JawEstimate

    Raises
    ------
    conformation.organs.fitting.OrganFitError
        Too few points, or a motion that is no rotation (omega zero).
    """
    p = np.asarray(points, dtype=np.float64)
    d = np.asarray(open_column, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or d.shape != p.shape or len(p) < 4:
        raise OrganFitError(f"jaw fit: expected (N, 3) points and column with N >= 4, found {p.shape} and {d.shape}")
    keep = np.ones(len(p), bool)
    for _ in range(max_rounds):
        omega, v, residual = rotation_fit(p[keep], d[keep])
        med = float(np.median(residual))
        drop = residual > cut * max(med, 1e-9)
        if not drop.any() or keep.sum() - drop.sum() < 4:
            break
        keep[np.flatnonzero(keep)[drop]] = False
    omega, v, residual = rotation_fit(p[keep], d[keep])
    rate = float(np.linalg.norm(omega))
    if rate < 1e-9:
        raise OrganFitError("jaw fit: the jaw and chin points do not rotate along jaw_open")
    axis = omega / rate
    # Left-right axes point to the subject's left (+x): a right-handed turn then opens the jaw
    # for a chin in front of and below the axis; the sign of the rate follows.
    sign = 1.0 if axis[0] >= 0 else -1.0
    axis, rate = axis * sign, rate * sign
    on_axis = np.cross(omega, v) / float(omega @ omega)
    # The axis point level with the points' midline (x of their centroid).
    centre = p[keep].mean(axis=0)
    pivot = on_axis + axis * float((centre - on_axis) @ axis)
    rms = float(np.sqrt(np.mean(residual ** 2)))
    scale = float(np.sqrt(np.mean(np.sum(d[keep] ** 2, axis=1))))
    advance = np.zeros(3) if advance_column is None else np.asarray(advance_column, dtype=np.float64)[keep].mean(axis=0)
    return JawEstimate(pivot=pivot, axis=axis, degrees_per_sd=float(np.rad2deg(rate)), advance_mm_per_sd=advance,
                       residual_mm=rms, residual_fraction=rms / max(scale, 1e-12), points_used=int(keep.sum()),
                       points_given=len(p))


def jaw_motion(estimate, parameter_names, *, occlusion=None, upper=3.0):
    """The rigid motion of the mandible's organs: jaw_open about the axis, jaw_advance forward.

    Parameters
    ----------
    estimate : JawEstimate
    parameter_names : sequence of str, the package's
    occlusion : float, optional
        jaw_open (SD units) at which the teeth meet (the neutral frame's): the jaw never closes
        further (range ``[occlusion, upper]``). None: unclamped.
    upper : float, the range's top (the parameter's max)

    Returns
    -------
    runtime.package.RigidMotion
    """
    steps = []
    if "jaw_open" in parameter_names:
        steps.append(RigidStep("jaw_open", axis=np.asarray(estimate.axis, dtype=np.float64),
                               degrees_per_sd=float(estimate.degrees_per_sd),
                               translation_mm_per_sd=np.asarray(estimate.glide_mm_per_sd, dtype=np.float64),
                               range=None if occlusion is None else (float(occlusion), max(float(upper), float(occlusion)))))
    if "jaw_advance" in parameter_names:
        steps.append(RigidStep("jaw_advance", axis=np.array([1.0, 0.0, 0.0]), degrees_per_sd=0.0,
                               translation_mm_per_sd=np.asarray(estimate.advance_mm_per_sd, dtype=np.float64)))
    order = {n: i for i, n in enumerate(parameter_names)}
    steps.sort(key=lambda s: order[s.parameter])
    return RigidMotion(pivot=np.asarray(estimate.pivot, dtype=np.float64), steps=steps)


def jaw_from_model(model, groups, *, groups_used=("jaw", "chin")):
    """The jaw estimate of a guided-PCA model (``conformation.speaker.articulation``).

    The jaw and chin points' columns of ``jaw_open`` (and ``jaw_advance``) are fitted as in
    :func:`estimate_jaw`, after taking out the rotation's second-order share that the
    regression on a skewed score puts in its column (``skew / 2 * omega x (omega x (p - c))``
    with the step's ``skew``; three rounds, since it needs the axis it corrects).

    Parameters
    ----------
    model : ArticulationModel (labels, mean (N, 3), columns (P, N, 3), names, steps)
    groups : dict, group name -> labels
    groups_used : the groups whose points ride the jaw

    Returns
    -------
    JawEstimate

    Raises
    ------
    conformation.organs.fitting.OrganFitError
        No jaw_open in the model, or fewer than 4 jaw and chin points.
    """
    if "jaw_open" not in model.names:
        raise OrganFitError(f"jaw fit: the model has no jaw_open (it has {', '.join(model.names)})")
    members = set().union(*(set(groups.get(g, ())) for g in groups_used))
    idx = [i for i, label in enumerate(model.labels) if label in members]
    if len(idx) < 4:
        raise OrganFitError(f"jaw fit: expected at least 4 points in groups {list(groups_used)}, found {len(idx)}")
    k_open = model.names.index("jaw_open")
    points = np.asarray(model.mean, dtype=np.float64)[idx]
    column = np.asarray(model.columns[k_open], dtype=np.float64)[idx]
    advance = (np.asarray(model.columns[model.names.index("jaw_advance")], dtype=np.float64)[idx]
               if "jaw_advance" in model.names else None)
    skew = float(model.steps[k_open].get("skew", 0.0)) if model.steps else 0.0
    estimate = estimate_jaw(points, column, advance)
    for _ in range(3):
        omega = np.deg2rad(estimate.degrees_per_sd) * estimate.axis
        second = 0.5 * skew * np.cross(omega, np.cross(omega, points - estimate.pivot))
        estimate = estimate_jaw(points, column - second, advance)
    return estimate
