"""A package's calibration against a rig, applied: alpha -> rig weights and rig weights -> alpha.

The calibration (:class:`runtime.package.Calibration`) stores the normal equations of the fit
the builder chose, so applying it needs nothing but numpy:

- alpha -> weights: ``w = argmin 1/2 w' G w - w' b(alpha)`` over the box ``0 <= w <= 1``
  (ARKit's range), ``G = normal`` (K, K), ``b(alpha) = rhs @ [1, alpha]``. For a geometric
  calibration that is the bounded least-squares fit of the rig's blend-shape deltas to the
  speaker's displacement on the rig's face; for one fitted on a performance ``G = I`` and it is
  the regression's value clipped to the box.
- weights -> alpha: ``alpha = inverse @ [1, w]`` (linear least squares: alpha unbounded).
"""

from __future__ import annotations

import numpy as np

__all__ = ["alpha_from_weights", "bounded_least_squares", "weights_from_alpha"]


def bounded_least_squares(normal, rhs, *, lower=0.0, upper=1.0, max_iterations=None, start=None):
    """The minimiser of ``1/2 w' G w - w' b`` over ``lower <= w <= upper`` (G symmetric positive definite).

    A primal active-set method (Lawson and Hanson's NNLS, with an upper bound as well): start
    at the lower bound, free the variable whose gradient most wants to leave its bound, solve
    for the free ones with the rest fixed, and step back to the box's face where that solution
    leaves it. Exact (to rounding) after finitely many steps.

    Parameters
    ----------
    normal : (K, K) float array
    rhs : (K,) float array
    lower, upper : float or (K,) arrays
    start : (K,) float array, optional
        A guess (the previous frame's answer): its variables strictly inside the box are freed
        first, the others held at the bound they sit on. When that subspace's optimum is inside
        the box the method starts from it (a few steps instead of one per free variable),
        otherwise from the lower bound; the answer is the same.

    Returns
    -------
    (K,) float64
    """
    g_mat = np.asarray(normal, dtype=np.float64)
    b = np.asarray(rhs, dtype=np.float64)
    k = len(b)
    lo = np.broadcast_to(np.asarray(lower, dtype=np.float64), (k,))
    hi = np.broadcast_to(np.asarray(upper, dtype=np.float64), (k,))
    w = lo.copy()
    free = np.zeros(k, dtype=bool)
    if start is not None:
        guess = np.asarray(start, dtype=np.float64)
        inside = (guess > lo) & (guess < hi)
        held = np.where(guess >= hi, hi, lo)
        f = np.flatnonzero(inside)
        if len(f):
            z = np.linalg.solve(g_mat[np.ix_(f, f)], b[f] - g_mat[np.ix_(f, ~inside)] @ held[~inside])
            if ((z > lo[f]) & (z < hi[f])).all():
                w, free = held.copy(), inside.copy()
                w[f] = z
    scale = max(float(np.abs(np.diag(g_mat)).max()), 1e-300)
    tol = 1e-12 * scale * max(1.0, float(np.abs(hi - lo).max()))
    limit = max_iterations or 6 * k + 20
    for _ in range(limit):
        grad = g_mat @ w - b
        want = np.where(~free & (w <= lo) & (grad < -tol), -grad, 0.0) + np.where(~free & (w >= hi) & (grad > tol), grad, 0.0)
        if not want.any():
            break
        free[int(np.argmax(want))] = True
        for _ in range(k + 1):
            f = np.flatnonzero(free)
            fixed = ~free
            z = np.linalg.solve(g_mat[np.ix_(f, f)], b[f] - g_mat[np.ix_(f, fixed)] @ w[fixed])
            out = (z < lo[f]) | (z > hi[f])
            if not out.any():
                w[f] = z
                break
            step = 1.0
            for j in np.flatnonzero(out):
                i = f[j]
                bound = lo[i] if z[j] < lo[i] else hi[i]
                if z[j] != w[i]:
                    step = min(step, (bound - w[i]) / (z[j] - w[i]))
            w[f] = w[f] + max(step, 0.0) * (z - w[f])
            at_lo = free & (w <= lo + 1e-12)
            at_hi = free & (w >= hi - 1e-12)
            w[at_lo] = lo[at_lo]
            w[at_hi] = hi[at_hi]
            free &= ~(at_lo | at_hi)
            if not free.any():
                break
    return np.clip(w, lo, hi)


def weights_from_alpha(calibration, alpha, *, start=None):
    """Rig weights in [0, 1] of frames of alpha.

    Parameters
    ----------
    calibration : runtime.package.Calibration
    alpha : (P,) or (N, P) float array, SD units, the package's parameter order
    start : (K,) float array, optional, the frame before's weights (a warm start; same answer)

    Returns
    -------
    (K,) or (N, K) float64, in ``calibration.names`` order
    """
    a = np.asarray(alpha, dtype=np.float64)
    frames = np.atleast_2d(a)
    rhs = np.asarray(calibration.rhs, dtype=np.float64)
    b = rhs[:, 0][None] + frames @ rhs[:, 1:].T
    out = np.zeros((len(b), len(rhs)))
    previous = start
    for i, row in enumerate(b):
        # Frames follow each other: the previous answer's free set is nearly always this one's.
        out[i] = previous = bounded_least_squares(calibration.normal, row, start=previous)
    return out[0] if a.ndim == 1 else out


def alpha_from_weights(calibration, weights):
    """Alpha (SD units) of frames of rig weights ((K,) or (N, K) in ``calibration.names`` order)."""
    w = np.asarray(weights, dtype=np.float64)
    inverse = np.asarray(calibration.inverse, dtype=np.float64)
    out = inverse[:, 0][None] + np.atleast_2d(w) @ inverse[:, 1:].T
    return out[0] if w.ndim == 1 else out
