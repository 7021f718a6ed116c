"""Articulatory contacts: the lips meet for /p b m/, the lower lip reaches the upper teeth for /f v/.

The dominance blend of :mod:`runtime.lipsync.coarticulation` pulls every parameter toward a weighted mean of
the targets around it, so a 70 ms /m/ between two open vowels inherits part of their opening
and the lips stay apart. Speakers do not work that way: a bilabial closure is a task the lips
and the jaw reach together whatever the vowels around it (motor equivalence: with the jaw held
open, the lips close further). Given a package whose mouth feature points are known, this
module makes the contacts happen on that speaker's own geometry:

1. A contact is a set of linear conditions on feature-point coordinates (:data:`CONTACTS`),
   ``x_a[axis] - x_b[axis] = value`` in mm. The package's face is linear in alpha
   (``x = M + sum_k alpha_k A_k``), so each condition is ``c0 + G alpha = value``.
2. At each time t near a contact segment the coarticulated alpha is corrected by the smallest
   change, in SD units, that meets the conditions: ``delta = G^+ (value - c0 - G alpha)`` (the
   Moore-Penrose solution over the lip and jaw parameters). SD units make this the most probable
   pose that meets them, under the speaker's own distribution of articulations (unit variance
   per parameter).
3. The correction is faded in and out with a window ``w(t) = exp(-d^2 / (2 sigma^2))``, d the
   distance from t to the segment (0 inside it), ``sigma`` :data:`SIGMA` = 30 ms: smooth
   (continuous slope) and nearly spent one frame (40 ms at 25 fps) outside the segment.
   ``alpha(t) += w(t) delta(t)``; contact segments are applied in time order.

Conditions (FDP names of ISO/IEC 14496-2; y up, z forward, mm):

===========  ===========================================  =========================================
viseme       conditions                                   meaning
===========  ===========================================  =========================================
bilabial     y(2.2) - y(2.3) = 0, z(2.2) - z(2.3) = 0      inner lip midpoints meet, face to face,
             x(2.2) - x(2.3) as at the mean face           without shearing sideways (the two
                                                          points' own offset across the midline
                                                          stays: a scan's contour points need not
                                                          lie one above the other)
labiodental  y(2.2) - y(2.3) = 2, z(2.2) - z(2.3) = 3      lower lip raised to 2 mm below the upper
                                                          lip's inner edge and 3 mm behind it: where
                                                          the upper incisors' edges sit (the
                                                          condition holds with or without teeth)
===========  ===========================================  =========================================

Without the feature points (or the parameters) a package keeps the plain blend.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CONTACTS", "CONTACT_PARAMETERS", "REST", "SIGMA", "apply_contacts", "has_contacts"]

#: viseme -> ((FDP a, FDP b, axis 0/1/2 = x/y/z, value in mm of x_a - x_b, or REST: as at the
#: mean face), ...)
REST = "rest"
CONTACTS = {
    "bilabial": (("2.2", "2.3", 1, 0.0), ("2.2", "2.3", 2, 0.0), ("2.2", "2.3", 0, REST)),
    "labiodental": (("2.2", "2.3", 1, 2.0), ("2.2", "2.3", 2, 3.0)),
}
#: The parameters a contact may move (the larynx plays no part in it).
CONTACT_PARAMETERS = ("jaw_open", "lip_open", "lip_raise", "jaw_advance", "lip_round")
#: Seconds: width of the window that fades a correction in and out around its segment.
SIGMA = 0.030
#: Relative singular value below which a direction of the conditions is not corrected.
RCOND = 0.05
_NEGLIGIBLE = 1e-4  # window weight below which a frame is left alone


def has_contacts(package):
    """True when ``package`` has the feature points and parameters the contacts need."""
    points = {p for rows in CONTACTS.values() for a, b, _, _ in rows for p in (a, b)}
    return points <= set(package.fdp) and any(n in package.parameter_names for n in CONTACT_PARAMETERS)


def _condition(package, rows, names):
    """(c0 (R,), G (R, len(names))) of the conditions ``c0 + G alpha = value``.

    Columns of ``names`` the package does not have are 0 in G.
    """
    c0 = np.zeros(len(rows))
    G = np.zeros((len(rows), len(names)))
    for r, (a, b, axis, _) in enumerate(rows):
        ia, ib = package.fdp[a], package.fdp[b]
        c0[r] = float(package.mean[ia, axis]) - float(package.mean[ib, axis])
        for k, name in enumerate(names):
            if name in package.parameter_names:
                p = package.parameter_names.index(name)
                G[r, k] = float(package.basis[p, ia, axis]) - float(package.basis[p, ib, axis])
    return c0, G


def _correction(G, secondary):
    """(F, R) map from the conditions' residual (mm) to the change of the free parameters (SD).

    The contact's own conditions (the lips meet) are met exactly, by the minimum-norm change;
    the secondary ones (REST: no sideways shear) as far as the change left free by the first
    allows, directions the parameters hardly move (singular values under :data:`RCOND` of the
    largest: a symmetric face's x) left alone rather than bought with large corrections.
    """
    secondary = np.asarray(secondary, dtype=bool)
    first = np.linalg.pinv(G[~secondary])
    out = np.zeros((G.shape[1], G.shape[0]))
    out[:, ~secondary] = first
    if secondary.any():
        free = np.eye(G.shape[1]) - first @ G[~secondary]
        second = free @ np.linalg.pinv(G[secondary] @ free, rcond=RCOND)
        out[:, secondary] = second
        out[:, ~secondary] -= second @ G[secondary] @ first
    return out


def apply_contacts(values, times, segments, package, *, names, sigma=SIGMA):
    """Correct coarticulated parameters so that contact segments make their contacts.

    Parameters
    ----------
    values : (N, P) float array, SD units
        The coarticulated track, columns ``names``.
    times : (N,) float array, seconds
    segments : sequence of runtime.lipsync.coarticulation.Segment
    package : ConformationPackage
        Must satisfy :func:`has_contacts`; its parameters include every name in ``names``
        that is corrected.
    names : sequence of str
        Column names of ``values``.
    sigma : float
        Fade width, seconds.

    Returns
    -------
    (N, P) float64, SD units
    """
    names = tuple(names)
    out = np.array(values, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    free = [names.index(n) for n in CONTACT_PARAMETERS if n in names and n in package.parameter_names]
    if not free:
        return out
    solved = {}
    for seg in segments:
        rows = CONTACTS.get(seg.viseme)
        if rows is None:
            continue
        if seg.viseme not in solved:
            c0, G = _condition(package, rows, names)
            wanted = np.array([c0[r] if row[3] == REST else row[3] for r, row in enumerate(rows)], dtype=np.float64)
            solved[seg.viseme] = (c0, G, _correction(G[:, free], [row[3] == REST for row in rows]), wanted)
        c0, G, K, wanted = solved[seg.viseme]
        d = np.maximum(0.0, np.maximum(seg.start - t, t - seg.end))
        w = np.exp(-0.5 * (d / sigma) ** 2)
        near = w > _NEGLIGIBLE
        if not near.any():
            continue
        residual = wanted[None, :] - (c0[None, :] + out[near] @ G.T)  # (n, R) mm
        out[np.ix_(near, free)] += w[near, None] * (residual @ K.T)
    return out
