"""How well rig weights made from tracks drive the rig: head and mouth distance and jawOpen
correlation, and the cross-validation that makes them honest (build and calibrate on some frames, measure the others).

The measures are ../shared/tools/arkit_eval.py's: the rig's head driven by predicted weights
against the rig driven by the recorded ones, mean vertex distance over the head and over the
mouth region (vertices that any jaw or mouth shape moves by more than 0.5 mm), and the
correlation of jawOpen.
"""

from __future__ import annotations

import numpy as np

from runtime.rigs.names import arkit_name

__all__ = ["cross_validated_weights", "rig_errors"]


def rig_errors(deltas, names, predicted, recorded):
    """Head and mouth-region mean distances (mm) and jawOpen's correlation.

    Parameters
    ----------
    deltas : (K, V, 3) mm, the rig's shapes; names : K rig names
    predicted, recorded : (N, K) weights in the rig's order

    Returns
    -------
    dict: ``head_mm``, ``mouth_mm``, ``still_head_mm``, ``still_mouth_mm`` (a still face at the
    recorded mean), ``jaw_open_r``
    """
    d = np.asarray(deltas, dtype=np.float64)
    canonical = [arkit_name(n) or n for n in names]
    mouth_k = [k for k, n in enumerate(canonical) if n.startswith(("jaw", "mouth"))]
    mouth_v = np.linalg.norm(d[mouth_k], axis=2).max(axis=0) > 0.5
    err = np.linalg.norm(np.einsum("fk,kvc->fvc", predicted - recorded, d), axis=2)
    still = np.linalg.norm(np.einsum("fk,kvc->fvc", recorded.mean(axis=0) - recorded, d), axis=2)
    k = canonical.index("jawOpen")
    r = float(np.corrcoef(predicted[:, k], recorded[:, k])[0, 1]) if predicted[:, k].std() > 1e-9 else 0.0
    return {"head_mm": float(err.mean()), "mouth_mm": float(err[:, mouth_v].mean()), "still_head_mm": float(still.mean()),
            "still_mouth_mm": float(still[:, mouth_v].mean()), "jaw_open_r": r}


def cross_validated_weights(session, generic, mocap, rig, landmarks, recorded, *, folds=5, progress=None):
    """Rig weights of every frame but the neutral one, each from a build that never saw it.

    For each fold of contiguous frames: the speaker built on the other frames (the neutral frame
    in every build), calibrated against ``rig`` from its geometry and ``landmarks`` alone, the
    fold's markers tracked, their alpha turned into weights. Beside it, the alternative: the
    least-squares affine regression from alpha to ``recorded`` fitted on the build's own frames.

    Parameters
    ----------
    recorded : (T, K) the recorded weights in the rig's order (used only by the regression)
    progress : callable(dict), optional, told about each fold

    Returns
    -------
    frames : (M,) int, the held-out frames; ours, affine : (M, K) weights
    """
    from conformation.calibration.geometry import geometric_calibration
    from conformation.speaker.evaluation import mocap_frames, session_frames
    from conformation.speaker.pipeline import build_session
    from conformation.speaker.tracking import track_mocap
    from runtime.rigs.solve import weights_from_alpha

    n = session.n_frames
    ours, affine = np.zeros((n, len(rig.names))), np.zeros((n, len(rig.names)))
    held_all = []
    edges = np.linspace(0, n, folds + 1).astype(int)
    for a, b in zip(edges[:-1], edges[1:]):
        held = np.array([f for f in range(a, b) if f != session.neutral])
        train = np.array(sorted(set(range(n)) - set(held.tolist())))
        package = build_session(session_frames(session, train), generic).package
        calibration = geometric_calibration(package, rig, landmarks)
        p = package.n_parameters
        track, _ = track_mocap(package, mocap_frames(mocap, held), warn=False)
        ours[held] = weights_from_alpha(calibration, track.values[:, :p])
        seen, _ = track_mocap(package, mocap_frames(mocap, train), warn=False)
        coef, *_ = np.linalg.lstsq(np.c_[np.ones(len(train)), seen.values[:, :p]], recorded[train], rcond=None)
        affine[held] = np.clip(np.c_[np.ones(len(held)), track.values[:, :p]] @ coef, 0.0, 1.0)
        held_all.extend(held.tolist())
        if progress is not None:
            progress({"frames": (int(a), int(b - 1)), "residual_mm": calibration.residual_mm,
                      "points": calibration.fit["points_fitted"]})
    frames = np.array(sorted(held_all))
    return frames, ours[frames], affine[frames]
