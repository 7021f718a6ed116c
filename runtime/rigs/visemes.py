"""Oculus visemes and VRM mouth presets out of ARKit weights, through the calibration's geometry.

Each viseme is a mouth pose written in ARKit weights (:data:`VISEME_POSES`; the table is ours,
made from what each viseme's phones do with the jaw and lips: PP closes and presses the lips, FF
rolls the lower lip under the upper teeth, ou puckers ...). A frame's viseme weights are the
bounded least-squares fit, over the speaker's mesh, of the visemes' shapes to the frame's ARKit
shape: with ``S`` the calibration's (K, V, 3) shapes and ``a_v`` viseme v's ARKit weights,
``Phi_v = sum_k a_vk S_k`` and ``u = argmin_{0 <= u <= 1} |sum_v u_v Phi_v - sum_k w_k S_k|^2``.
VRM 1.0's five presets are the visemes aa, ih, ou, E (ee) and oh.
"""

from __future__ import annotations

import numpy as np

from runtime.rigs.names import ARKIT, OCULUS_VISEMES, VRM_PRESETS, arkit_name
from runtime.rigs.solve import bounded_least_squares

__all__ = ["VISEME_POSES", "VRM_VISEMES", "viseme_weights"]

_BOTH = ("Left", "Right")


def _pose(**weights):
    out = {}
    for name, value in weights.items():
        sides = [name + s for s in _BOTH] if name + "Left" in ARKIT else [name]
        for side in sides:
            out[side] = value
    return out


VISEME_POSES = {
    "sil": {},
    "PP": _pose(mouthClose=0.3, mouthPress=0.6, mouthRollLower=0.2, mouthRollUpper=0.2),
    "FF": _pose(jawOpen=0.1, mouthRollLower=0.6, mouthUpperUp=0.3, mouthPress=0.2),
    "TH": _pose(jawOpen=0.2, tongueOut=0.4, mouthStretch=0.1),
    "DD": _pose(jawOpen=0.25, mouthStretch=0.2, mouthLowerDown=0.2),
    "kk": _pose(jawOpen=0.3, mouthStretch=0.2),
    "CH": _pose(jawOpen=0.2, mouthFunnel=0.5, mouthPucker=0.2, mouthUpperUp=0.2),
    "SS": _pose(jawOpen=0.1, mouthStretch=0.4, mouthSmile=0.2),
    "nn": _pose(jawOpen=0.2, mouthStretch=0.1, mouthClose=0.1),
    "RR": _pose(jawOpen=0.15, mouthPucker=0.4, mouthFunnel=0.3),
    "aa": _pose(jawOpen=0.6, mouthLowerDown=0.3, mouthUpperUp=0.1),
    "E": _pose(jawOpen=0.3, mouthStretch=0.5, mouthSmile=0.3),
    "ih": _pose(jawOpen=0.2, mouthStretch=0.4, mouthSmile=0.2),
    "oh": _pose(jawOpen=0.4, mouthFunnel=0.6, mouthPucker=0.2),
    "ou": _pose(jawOpen=0.15, mouthPucker=0.8, mouthFunnel=0.4),
}
VRM_VISEMES = {"aa": "aa", "ih": "ih", "ou": "ou", "ee": "E", "oh": "oh"}


def viseme_weights(calibration, arkit_weights, scheme="oculus"):
    """Oculus viseme (or VRM preset) weights in [0, 1] of frames of the calibration's rig weights.

    Parameters
    ----------
    calibration : runtime.package.Calibration of an ARKit rig
    arkit_weights : (N, K) float, in ``calibration.names`` order
    scheme : {'oculus', 'vrm'}

    Returns
    -------
    names : tuple of str (:data:`OCULUS_VISEMES` or :data:`VRM_PRESETS`)
    weights : (N, len(names)) float64
    """
    names = OCULUS_VISEMES if scheme == "oculus" else VRM_PRESETS
    poses = [VISEME_POSES[v] for v in names] if scheme == "oculus" else [VISEME_POSES[VRM_VISEMES[v]] for v in names]
    canonical = [arkit_name(n) for n in calibration.names]
    table = np.array([[pose.get(c, 0.0) if c else 0.0 for c in canonical] for pose in poses])   # (Q, K)
    shapes = np.asarray(calibration.shapes, dtype=np.float64).reshape(len(canonical), -1)
    gram_k = shapes @ shapes.T                                                                  # (K, K)
    normal = table @ gram_k @ table.T
    normal += 1e-9 * max(float(np.trace(normal)), 1e-12) * np.eye(len(names))
    # sil is the rest pose: no shape, nothing to fit; it takes what the others leave at rest.
    rhs = np.asarray(arkit_weights, dtype=np.float64) @ gram_k @ table.T
    out = np.stack([bounded_least_squares(normal, row) for row in rhs]) if len(rhs) else np.zeros((0, len(names)))
    if scheme == "oculus":
        out[:, 0] = np.clip(1.0 - out[:, 1:].sum(axis=1), 0.0, 1.0)
    return tuple(names), out
