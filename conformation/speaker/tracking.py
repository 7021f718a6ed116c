"""Alpha per frame from new marker frames, with a built package's fleshpoints.

The default estimator (``fit``) is regularised least squares of the package's own model at its
fleshpoints: with ``m_k`` and ``C_k`` the mean and the basis placed at fleshpoint k (its
barycentric location on M and on each A_j) and ``x_k`` the marker, head motion removed::

    alpha = argmin  sum_k |(x_k - m_k - C_k alpha) / sigma_k|^2  +  |alpha|^2

``sigma_k`` (per coordinate) is the model's residual at the point over the build's frames (the
package's provenance ``tracking.residual_sd_mm``; 1 mm everywhere when absent), so points the
model explains well count more, and ``|alpha|^2`` is the Gaussian prior of alpha in SD units: a
direction the markers hardly constrain stays near the session's mean instead of running off to
many SD. A rotation DOF's second-order motion (the chin drawn back as the jaw opens wide, which
the guided PCA took out before the later DOFs: the package's marker model) is part of the fitted
model, so it is not read as jaw advance. Occluded markers (NaN) weigh nothing in their frame. Each frame's fit RMS is returned;
frames that fit worse than twice the build's own 99th percentile, or whose alpha leaves the
session's range by more than 2 SD, are reported and warned about (:class:`TrackWarning`).
"""

from __future__ import annotations

import warnings

import numpy as np

from conformation.speaker.articulation import guided_scores
from conformation.speaker.sessions import fill_gaps, remove_head_motion
from conformation.speaker.settings import BuildError
from conformation.registration import place

__all__ = ["TrackWarning", "quadratic_terms", "regularised_alpha", "track_mocap", "tracking_statistics"]

#: A frame is unexplained when its fit RMS exceeds this many times the build's 99th percentile.
UNEXPLAINED_RATIO = 2.0
#: Alpha this many SD beyond the session's range (its training frames' min and max) is flagged.
RANGE_MARGIN_SD = 2.0


class TrackWarning(UserWarning):
    """Frames the package's model cannot explain, or alpha far outside the session's range."""


def regularised_alpha(mean, columns, points, *, sigma=None, quadratic=(), iterations=4):
    """Alpha per frame by weighted least squares with a unit Gaussian prior (module docstring).

    Parameters
    ----------
    mean : (N, 3) float64, the model at the points, mm
    columns : (P, N, 3) float64, mm per SD
    points : (T, N, 3) float64, mm; NaN where a marker was not seen
    sigma : (N, 3) float64, optional, the model's residual SD per coordinate, mm (default 1)
    quadratic : sequence of (k, skew, (N, 3) float64)
        Second-order terms of rotation DOFs (the guided PCA's, see
        :mod:`conformation.speaker.articulation`): the model adds ``q_k (alpha_k^2 - 1 - skew_k
        alpha_k)``; the fit then takes a few Gauss-Newton steps from the linear solution.
    iterations : int, Gauss-Newton steps when there are quadratic terms

    Returns
    -------
    alpha : (T, P) float64
    residual : (T, N, 3) float64, the points less the model at alpha (NaN where unseen)
    """
    m = np.asarray(mean, dtype=np.float64)
    c = np.asarray(columns, dtype=np.float64)
    x = np.asarray(points, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != m.shape or c.shape[1:] != m.shape:
        raise ValueError(f"points must be (T, {m.shape[0]}, 3) and columns (P, {m.shape[0]}, 3), "
                         f"got {x.shape} and {c.shape}")
    s = np.ones_like(m) if sigma is None else np.asarray(sigma, dtype=np.float64)
    t_n, p = len(x), len(c)
    w = np.isfinite(x).reshape(t_n, -1).astype(np.float64)               # (T, 3N) seen coordinates
    target = (np.where(np.isfinite(x), x, 0.0) - m) / s                   # (T, N, 3) whitened
    q = [(k, skew, np.asarray(qk, dtype=np.float64) / s) for k, skew, qk in quadratic]

    def model(alpha):
        out = np.einsum("tp,pnc->tnc", alpha, c / s)
        for k, skew, qk in q:
            out += (alpha[:, k] ** 2 - 1.0 - skew * alpha[:, k])[:, None, None] * qk
        return out

    def step(alpha, jac):
        # (J^T W J + I) delta = J^T W r - alpha: one Gauss-Newton step of the prior-regularised fit.
        r = (target - model(alpha)).reshape(t_n, -1)
        normal = np.einsum("tpj,tj,tqj->tpq", jac, w, jac) + np.eye(p)[None]
        rhs = np.einsum("tpj,tj->tp", jac, w * r) - alpha
        return alpha + np.linalg.solve(normal, rhs[..., None])[..., 0]

    base = np.broadcast_to((c / s).reshape(p, -1), (t_n, p, c[0].size))
    alpha = step(np.zeros((t_n, p)), base)
    for _ in range(iterations if q else 0):
        jac = base.copy()
        for k, skew, qk in q:
            jac[:, k] += (2.0 * alpha[:, k] - skew)[:, None] * qk.ravel()[None]
        alpha = step(alpha, jac)
    residual = x - m[None] - model(alpha) * s
    return alpha, residual


def _frame_rms(residual):
    """(T,) RMS of the residual's seen point distances per frame, mm."""
    d2 = np.nansum(residual ** 2, axis=-1)
    seen = np.isfinite(residual).all(axis=-1)
    return np.sqrt(np.where(seen, d2, 0.0).sum(axis=1) / np.maximum(seen.sum(axis=1), 1))


def tracking_statistics(labels, placed, measured, names, *, scores):
    """What the tracker needs from a build: residual SD per point, the fit RMS and alpha range.

    Parameters
    ----------
    labels : list of N str, the modelled (non-skull) fleshpoints
    placed : (T, N, 3) float64, the model at the training frames' alpha, at the fleshpoints
    measured : (T, N, 3) float64, the training frames' markers (head motion removed)
    names : list of P str, the parameters
    scores : (T, P) float64, the training alpha

    Returns
    -------
    dict for the provenance's ``tracking``: ``residual_sd_mm`` {label: [sx, sy, sz]} (floored at
    a quarter of the median, so no point weighs without bound), ``alpha_range`` {name: [min,
    max]}; the fit RMS percentiles are added by the build (:func:`track_mocap` on its frames).
    """
    sd = np.sqrt(np.mean((measured - placed) ** 2, axis=0))             # (N, 3)
    sd = np.maximum(sd, 0.25 * float(np.median(sd)))
    return {"residual_sd_mm": {s: [round(float(v), 5) for v in row] for s, row in zip(labels, sd)},
            "alpha_range": {n: [float(scores[:, k].min()), float(scores[:, k].max())] for k, n in enumerate(names)}}


def track_mocap(package, mocap, *, max_gap=8, method="auto", warn=True, head_pose=False):
    """Alpha per frame from marker positions labelled as the package's fleshpoints.

    Parameters
    ----------
    package : ConformationPackage
    mocap : conformation.speaker.mocap.Mocap
    max_gap : int, longest gap (frames) interpolated (``guided`` only: ``fit`` leaves unseen
        markers out of their frames)
    method : {'auto', 'fit', 'guided'}
        ``fit`` (and ``auto``): regularised least squares of ``M + A alpha`` at the fleshpoints
        (module docstring), head motion removed by fitting the skull markers onto their places
        on M. ``guided``: the build's own guided-PCA steps (the package's marker model), head
        motion removed by fitting the skull markers onto their neutral-frame positions; the
        training frames get their training alpha back.
    warn : bool, warn (:class:`TrackWarning`) about unexplained and out-of-range frames
    head_pose : bool
        Add the head motion that the skull markers' rigid fit removed as head-pose channels
        (:data:`runtime.pose.HEAD_CHANNELS`), so a replay moves the head as the capture did.

    Returns
    -------
    runtime.tracks.Track, and a dict: ``method``, ``frames``, ``points``, ``skull_markers``,
    ``fit_rms_mm`` (all frames), ``frame_fit_rms_mm`` (T,), ``unexplained_frames`` and
    ``outside_range_frames`` (frame indices), ``head_residual_rms_mm``, ``gaps``
    """
    from runtime.pose import HEAD_CHANNELS, head_pose_centre, head_pose_channels
    from runtime.tracks.timeline import Track

    flesh = package.fleshpoints
    if not flesh:
        raise BuildError(f"package {package.speaker!r}: no fleshpoints in the manifest: it cannot track markers")
    low = package.markers
    if method not in ("auto", "guided", "fit"):
        raise ValueError(f"method: expected 'auto', 'guided' or 'fit', found {method!r}")
    if method == "guided" and not low:
        raise BuildError(f"package {package.speaker!r}: no marker model (format 1.1 'markers'); use method='fit'")
    guided = method == "guided"
    skull = list(low.skull) if guided else list(package.provenance.get("session", {}).get("skull_markers", []))
    model_labels = low.labels if guided else [s for s in flesh if s not in set(skull)]
    need = set(model_labels) if guided else set()
    missing = sorted(need - set(mocap.labels))
    if missing:
        raise BuildError(f"{mocap.source}: expected the package's fleshpoints, missing {missing[:8]} ({len(missing)})")
    common = [s for s in mocap.labels if s in flesh]
    skull = [s for s in skull if s in common]
    if len(skull) < 3:
        raise BuildError(f"{mocap.source}: expected at least 3 of the package's skull markers, found {skull}")
    others = model_labels if guided else [s for s in common if s not in set(skull)]
    if len(others) < package.n_parameters:
        raise BuildError(f"{mocap.source}: expected at least {package.n_parameters} of the package's fleshpoints, "
                         f"found {len(others)}")
    pos = {s: i for i, s in enumerate(mocap.labels)}
    used = skull + others
    pts = mocap.points[:, [pos[s] for s in used]]
    if guided:
        ref_skull = np.array([low.skull[s] for s in skull])
    else:
        loc = np.array([flesh[s] for s in skull], dtype=np.float64)
        ref_skull = place(np.asarray(package.mean, np.float64), package.faces, loc[:, 0].astype(np.int64), loc[:, 1:])
    ref = np.zeros((1,) + pts.shape[1:])
    ref[0, :len(skull)] = ref_skull
    stab, head = remove_head_motion(np.concatenate([pts, ref]), np.arange(len(skull)), len(pts))
    stab = stab[:-1, len(skull):]
    stats = package.provenance.get("tracking", {})
    if guided:
        gaps = fill_gaps(stab, others, max_gap=max_gap, where=mocap.source)
        mean = np.asarray(low.mean, dtype=np.float64)
        cols = np.asarray(low.columns, dtype=np.float64)
        alpha = guided_scores(mean, cols, low.steps, stab)
        residual = stab - mean - np.einsum("tp,pnc->tnc", alpha, cols)
    else:
        gaps = []
        loc = np.array([flesh[s] for s in others], dtype=np.float64)
        tri, bary = loc[:, 0].astype(np.int64), loc[:, 1:]
        mean = place(np.asarray(package.mean, np.float64), package.faces, tri, bary)
        cols = place(np.asarray(package.basis, np.float64), package.faces, tri, bary)
        sd = stats.get("residual_sd_mm", {})
        sigma = np.array([sd.get(s, [1.0, 1.0, 1.0]) for s in others], dtype=np.float64)
        alpha, residual = regularised_alpha(mean, cols, stab, sigma=sigma, quadratic=quadratic_terms(low, others))
    rms = _frame_rms(residual)
    unexplained, outside = _flags(rms, alpha, stats, package.parameter_names)
    if warn:
        _warn(mocap.source, rms, alpha, unexplained, outside, stats, package.parameter_names)
    rate = mocap.rate or 25.0
    # The fit maps each frame onto the package: p_package = R p_room + t. The capture's head
    # motion, applied to the package, is its inverse: p -> R^T p - R^T t.
    rots = head.rotations[:-1].transpose(0, 2, 1)
    pose = head_pose_channels(rots, -np.einsum("tij,tj->ti", rots, head.translations[:-1]), head_pose_centre(package))
    values, names = (np.concatenate([alpha, pose], axis=1), HEAD_CHANNELS) if head_pose else (alpha, ())
    track = Track(times=np.arange(len(alpha)) / rate, values=values, parameters=package.parameter_names + names)
    return track, {"method": "guided" if guided else "fit", "frames": len(alpha), "points": len(others),
                   "skull_markers": len(skull), "fit_rms_mm": float(np.sqrt(np.mean(rms ** 2))),
                   "frame_fit_rms_mm": rms, "unexplained_frames": unexplained, "outside_range_frames": outside,
                   "head_residual_rms_mm": head.summary()["residual_rms_mm"], "gaps": len(gaps)}


def quadratic_terms(low, labels):
    """The guided PCA's second-order terms (k, skew, (N, 3)) at ``labels`` (zero where absent)."""
    if low is None:
        return []
    pos = {s: i for i, s in enumerate(low.labels)}
    rows = [pos.get(s, -1) for s in labels]
    out = []
    for k, st in enumerate(low.steps):
        if "quadratic" in st:
            q = np.asarray(st["quadratic"], dtype=np.float64).reshape(-1, 3)
            out.append((k, float(st["skew"]), np.array([q[r] if r >= 0 else np.zeros(3) for r in rows])))
    return out


def _flags(rms, alpha, stats, names):
    """Frames (lists of int) that fit worse than the build's own, and that leave its alpha range."""
    p99 = stats.get("fit_rms_mm", {}).get("p99")
    unexplained = [] if p99 is None else np.flatnonzero(rms > UNEXPLAINED_RATIO * p99).tolist()
    ranges = stats.get("alpha_range", {})
    out = np.zeros(len(alpha), dtype=bool)
    for k, name in enumerate(names):
        if name in ranges:
            lo, hi = ranges[name]
            out |= (alpha[:, k] < lo - RANGE_MARGIN_SD) | (alpha[:, k] > hi + RANGE_MARGIN_SD)
    return unexplained, np.flatnonzero(out).tolist()


def _listed(frames, limit=8):
    return ", ".join(str(f) for f in frames[:limit]) + (" ..." if len(frames) > limit else "")


def _warn(source, rms, alpha, unexplained, outside, stats, names):
    if unexplained:
        p99 = stats["fit_rms_mm"]["p99"]
        warnings.warn(TrackWarning(
            f"{source}: {len(unexplained)} of {len(rms)} frames fit worse than {UNEXPLAINED_RATIO:g} x the build's "
            f"own 99th percentile ({p99:.2f} mm): the model cannot explain them (worst {rms.max():.2f} mm; frames "
            f"{_listed(unexplained)})"), stacklevel=3)
    if outside:
        worst = np.abs(alpha[outside]).max()
        warnings.warn(TrackWarning(
            f"{source}: {len(outside)} of {len(rms)} frames have alpha more than {RANGE_MARGIN_SD:g} SD outside the "
            f"session's range (up to |alpha| {worst:.1f} SD; frames {_listed(outside)})"), stacklevel=3)
