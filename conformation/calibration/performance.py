"""A calibration fitted from both sides of one performance: markers (-> alpha, by ``track``) and
the rig weights recorded for the same frames (a Live Link Face CSV).

alpha -> weights is the least-squares affine regression ``w = a + B alpha`` over the frames,
stored with ``normal = I`` (so the bounded solve clips it to [0, 1]); weights -> alpha the
regression the other way, ``alpha = e + E w`` (ridge-regularised: a shape the performance never
moves gets no say). The shapes on the speaker's mesh, which a performance cannot tell, come
from the geometric calibration.
"""

from __future__ import annotations

import numpy as np

from conformation.calibration.placement import CalibrationInputError
from runtime.rigs.names import ARKIT, arkit_name

__all__ = ["performance_calibration"]

# Relative ridge of the weights -> alpha regression (shapes that hardly move in the take).
RIDGE = 1e-3


def performance_calibration(geometric, alpha, capture, *, where="performance"):
    """The calibration ``geometric`` refitted from a performance.

    Parameters
    ----------
    geometric : runtime.package.Calibration, the geometric calibration of the same rig (its
        names, shapes and rig record are kept)
    alpha : (N, P) float, the performance's tracked alpha
    capture : runtime.rigs.livelink.LiveLinkCapture, the rig weights of the same N frames
    where : str, the weights file (for messages)

    Returns
    -------
    runtime.package.Calibration
    """
    alpha = np.asarray(alpha, dtype=np.float64)
    if capture.n_frames != len(alpha):
        raise CalibrationInputError(f"{where}: frames: expected {len(alpha)} (as many as the markers), "
                                    f"found {capture.n_frames}")
    columns = []
    for name in geometric.names:
        canonical = arkit_name(name)
        if canonical is None:
            raise CalibrationInputError(f"{where}: columns: expected an ARKit name for the rig's shape {name!r}, "
                                        "found none (a performance fit needs an ARKit rig)")
        columns.append(ARKIT.index(canonical))
    weights = capture.weights[:, columns]
    x = np.c_[np.ones(len(alpha)), alpha]
    coef, *_ = np.linalg.lstsq(x, weights, rcond=None)          # (P + 1, K)
    residual = weights - np.clip(x @ coef, 0.0, 1.0)
    y = np.c_[np.ones(len(weights)), weights]
    gram = y.T @ y
    gram += RIDGE * np.trace(gram) / len(gram) * np.diag([0.0] + [1.0] * weights.shape[1])
    back = np.linalg.solve(gram, y.T @ alpha)                   # (K + 1, P)
    fit = dict(geometric.fit, frames=int(len(alpha)), weights_rms=float(np.sqrt((residual ** 2).mean())),
               geometric_residual_mm=geometric.residual_mm)
    # residual_mm: the regression's residual through the rig's shapes on the speaker, per vertex
    shapes = np.asarray(geometric.shapes, dtype=np.float64)
    moved = np.linalg.norm(np.einsum("nk,kvc->nvc", residual, shapes), axis=2)
    active = np.linalg.norm(shapes, axis=2).max(axis=0) > 0.5
    return type(geometric)(scheme=geometric.scheme, names=list(geometric.names), rig=dict(geometric.rig),
                           method="performance", shapes=geometric.shapes, normal=np.eye(len(columns)),
                           rhs=coef.T.copy(), inverse=back.T.copy(),
                           residual_mm=float(moved[:, active].mean()) if active.any() else 0.0, fit=fit)
