"""MPEG-4 feature points of the mouth, chin and nose, picked from a face's geometry.

The phantom (and any face whose mouth corners are known) gets its FDP points from the neutral
surface: the mouth corners (landmarks ``cheilion_l`` / ``cheilion_r``) give the mouth line and
width w; the other points are read off the front profile (the most anterior vertex per 1 mm of
height) of thin vertical strips, placed across from the mouth's centre (the midpoint of the corners:
the midline is the strip through it, x = +-w/4 the strips a quarter of the width to each side),
so the points move with the face wherever it sits:

=========  ==========================================  ==============================
FDP        ISO/IEC 14496-2 description                 picked as
=========  ==========================================  ==============================
2.4, 8.3   left corner of inner / outer lip contour    ``cheilion_l``
2.5, 8.4   right corner                                ``cheilion_r``
2.2, 2.3   middle of inner upper / lower lip contour   midline front vertex nearest the
                                                       mouth line above / below it, the
                                                       pair one above the other nearest
                                                       the strip's line (``_inner_pair``)
2.6..2.9   inner contour midway to the corners         the same at x = +-w/4
8.1, 8.2   middle of outer upper / lower lip contour   midline front vertex within 0.35 w
                                                       above / below the mouth line with
                                                       the largest z
8.5..8.8   outer contour midway to the corners         the same at x = +-w/4
9.15       bottom middle edge of the nose              deepest point of the midline front
                                                       profile between 8.1 and the nose tip
2.10       chin boss                                   most anterior midline point below
                                                       the mentolabial sulcus
2.1        bottom of the chin                          midline point below 2.10 maximising
                                                       z - y (where the chin turns under)
=========  ==========================================  ==============================

That is every point the jaw/lip/chin FAPs move and the MNS and MW FAPUs need.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from runtime.errors import InputError

__all__ = ["MOUTH_FDP", "fdp_from_geometry", "with_mpeg4"]

MOUTH_FDP = ("2.1", "2.2", "2.3", "2.4", "2.5", "2.6", "2.7", "2.8", "2.9", "2.10",
             "8.1", "8.2", "8.3", "8.4", "8.5", "8.6", "8.7", "8.8", "9.15")


class FeaturePointError(InputError):
    """A feature point cannot be found on the geometry."""


def _front(vertices, candidates, bin_mm=1.0, tol_mm=1.5):
    """Candidates on the front profile: within tol of the max z of their height bin."""
    idx = np.flatnonzero(candidates)
    if len(idx) == 0:
        return idx
    y, z = vertices[idx, 1], vertices[idx, 2]
    bins = np.floor(y / bin_mm).astype(np.int64)
    order = np.argsort(bins, kind="stable")
    uniq, start = np.unique(bins[order], return_index=True)
    zmax = np.maximum.reduceat(z[order], start)
    top = dict(zip(uniq.tolist(), zmax.tolist()))
    keep = z >= np.array([top[b] for b in bins.tolist()]) - tol_mm
    return idx[keep]


def _pick(idx, score, name):
    if len(idx) == 0:
        raise FeaturePointError(f"feature point {name}: no candidate vertex on the front profile")
    return int(idx[np.argmax(score)])


def _inner_pair(up, lo, v, x0, names, *, band_mm=1.0, depth_mm=2.0):
    """The inner lips' points on a strip, one above the other.

    Each lip's candidates are its front-profile vertices within ``band_mm`` of the mouth line's
    nearest (the upper lip's lowest, the lower lip's highest) and within ``depth_mm`` of the
    most anterior of those (not the lip's curl into the mouth); of the pairs, the one whose
    points are nearest each other across (x) and to the strip's line ``x0``: their own sideways
    offset would stay in every contact of the lips.
    """
    chosen = []
    for idx, sign, name in ((up, -1.0, names[0]), (lo, 1.0, names[1])):
        if len(idx) == 0:
            raise FeaturePointError(f"feature point {name}: no candidate vertex on the front profile")
        near = idx[sign * v[idx, 1] >= (sign * v[idx, 1]).max() - band_mm]
        chosen.append(near[v[near, 2] >= v[near, 2].max() - depth_mm])
    a, b = chosen
    xa, xb = v[a, 0][:, None], v[b, 0][None, :]
    cost = np.abs(xa - xb) + 0.5 * (np.abs(xa - x0) + np.abs(xb - x0))
    i, j = np.unravel_index(np.argmin(cost), cost.shape)
    return int(a[i]), int(b[j])


def fdp_from_geometry(vertices, landmarks):
    """The mouth, chin and nose-base FDP points of a neutral face.

    Parameters
    ----------
    vertices : (V, 3) float array, millimetres, x left / y up / z forward
    landmarks : dict, name -> vertex index; needs ``cheilion_l`` and ``cheilion_r``

    Returns
    -------
    dict, FDP name (:data:`MOUTH_FDP`) -> vertex index

    Raises
    ------
    FeaturePointError
        A landmark is missing or a point has no candidate.
    """
    v = np.asarray(vertices, dtype=np.float64)
    for name in ("cheilion_l", "cheilion_r"):
        if name not in landmarks:
            raise FeaturePointError(f"landmark {name!r} is needed to find the FDP points; "
                                    f"the landmarks are {sorted(landmarks)}")
    cl, cr = int(landmarks["cheilion_l"]), int(landmarks["cheilion_r"])
    c = 0.5 * (v[cl] + v[cr])
    w = float(v[cl, 0] - v[cr, 0])
    if not w > 0:
        raise FeaturePointError(f"cheilion_l must lie left (+x) of cheilion_r, found width {w:.3g} mm")
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    ahead = z > c[2]  # in front of the mouth corners: lips and chin, not the mouth's inside
    strip = 0.06 * w

    def column(dx, lo, hi):
        # dx is measured from the mouth's centre, so the strips move with the face.
        return _front(v, ahead & (np.abs(x - (c[0] + dx)) < strip) & (y > lo) & (y < hi))

    out = {"2.4": cl, "8.3": cl, "2.5": cr, "8.4": cr}
    band = 0.35 * w
    for dx, inner_up, inner_lo, outer_up, outer_lo in (
        (0.0, "2.2", "2.3", "8.1", "8.2"),
        (+0.25 * w, "2.6", "2.8", "8.5", "8.7"),
        (-0.25 * w, "2.7", "2.9", "8.6", "8.8"),
    ):
        up = column(dx, c[1], c[1] + band)
        lo = column(dx, c[1] - band, c[1])
        out[inner_up], out[inner_lo] = _inner_pair(up, lo, v, c[0] + dx, (inner_up, inner_lo))
        out[outer_up] = _pick(up, z[up], outer_up)
        out[outer_lo] = _pick(lo, z[lo], outer_lo)
    # Nose base: the deepest point of the profile between the upper lip and the nose tip.
    y81 = y[out["8.1"]]
    above = column(0.0, y81, c[1] + 2.5 * w)
    tip = _pick(above, z[above], "nose tip")
    between = above[(y[above] > y81) & (y[above] < y[tip])]
    out["9.15"] = _pick(between, -z[between], "9.15")
    # Chin: below the lower lip, the profile dips (mentolabial sulcus) and rises to the boss.
    y82 = y[out["8.2"]]
    below = column(0.0, y82 - 2.5 * w, y82)
    near = below[y[below] > y82 - 0.5 * w]
    sulcus = _pick(near, -z[near], "mentolabial sulcus")
    chin = below[y[below] < y[sulcus]]
    out["2.10"] = _pick(chin, z[chin], "2.10")
    under = chin[y[chin] < y[out["2.10"]]]
    out["2.1"] = _pick(under, z[under] - y[under], "2.1")
    return out


def with_mpeg4(package):
    """A copy of a package with ``fdp`` picked from its mean shape and ``fapu`` computed from them.

    Parameters
    ----------
    package : runtime.package.ConformationPackage
        Needs landmarks ``cheilion_l`` and ``cheilion_r``.

    Returns
    -------
    ConformationPackage
        ``fdp`` gets :data:`MOUTH_FDP` (existing entries win), ``fapu`` the MNS, MW (and any
        other FAPU the points allow) and AU.
    """
    from runtime.mpeg4.basis import fapu_distances, fapu_from_distances, fdp_positions

    fdp = fdp_from_geometry(package.mean, package.landmarks)
    fdp.update(package.fdp)
    fapu = fapu_from_distances(fapu_distances(fdp_positions(package.mean, fdp)))
    fapu.update(package.fapu)
    return dataclasses.replace(package, fdp=fdp, fapu=fapu)
