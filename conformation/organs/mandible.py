"""The mandible's motion from the soft tissue over its front: condyles where anatomy puts them.

A rigid fit to every jaw and chin fleshpoint (:mod:`conformation.organs.jaw`) finds the axis of
the *skin's* motion: skin over the ramus and the angle slides over the bone, so on a real
speaker that axis lands some 40 mm below the ears and turns the lower incisors half as far as
the lower lip goes. Bone under soft tissue is better seen where the tissue over it is thin and
rests on it:

- the **condyles** lie in front of the tragions (``CONDYLE_FORWARD_MM`` forward along the face,
  ``CONDYLE_BELOW_MM`` below; Farkas' soft-tissue tragion against the condylion), or where a
  fitted skull model puts them (:mod:`conformation.organs.skull`);
- along ``jaw_open`` the mandible turns about the condyle axis and glides forward (the condyles
  ride down the articular eminence while they turn): ``x(a) = c + R(a theta)(x - c) + a t``;
- the rate ``theta`` and glide ``t`` are those that carry the **witnesses** along the face's own
  motion over the jaw's range, from occlusion to ``FIT_TOP`` SD: the lower incisors' edge (where
  the placement puts it, :func:`lower_incisor_edge`) moves as FDP 2.3, the lower inner lip's
  midpoint that rests on it, does; the chin's bone as FDP 2.10 (the soft-tissue pogonion) does.
  The rigid motion is compared with the linear face at several openings (a first-order fit would
  lose the arc's second-order share, some 10 mm at a wide opening), weighted
  (:data:`WITNESSES`), a little ridge on ``t``;
- ``jaw_advance`` translates the mandible by the witnesses' weighted mean displacement per SD.

The lower lip also has its own motion (lip_open, lip_round): the parameters other than the
jaw's do not move the mandible.
"""

from __future__ import annotations

import numpy as np

from conformation.organs.fitting import OrganFitError, incisor_depth, mouth_of
from conformation.organs.jaw import JawEstimate
from runtime.organs import rotation_matrix

__all__ = ["CONDYLE_BELOW_MM", "CONDYLE_FORWARD_MM", "WITNESSES", "condyles_from_tragions", "jaw_from_face"]

#: The condylion against the soft-tissue tragion: forward along the face and below (mm).
CONDYLE_FORWARD_MM = 13.0
CONDYLE_BELOW_MM = 3.0
#: FDP point -> (weight of its y, weight of its z) in the fit of the jaw's opening. The lower
#: lip is the better witness of the incisors' height (it rests on them; the chin's soft tissue is
#: 10-12 mm thick and stretches as the mouth opens wide), the chin of the turn against the glide.
WITNESSES = {"2.3": (1.0, 1.0), "2.10": (0.1, 0.5)}
#: The lower incisors' edge against the upper's: above by the overbite, behind by the overjet
#: and the crown's thickness (mm; the dentition's, :mod:`conformation.organs.dentition`).
LOWER_EDGE_MM = (2.0, 5.0)
#: jaw_open (SD) up to which the rigid motion is fitted to the face's motion.
FIT_TOP = 2.5
#: Ridge on the glide (mm per SD, against the witnesses' mm): a glide only where the data needs it.
GLIDE_RIDGE = 0.3


def condyles_from_tragions(vertices, landmarks):
    """The condyle axis from the two tragions.

    Parameters
    ----------
    vertices : (V, 3) float array, mm, the face at occlusion
    landmarks : dict, name -> vertex index (``tragion_l``, ``tragion_r``)

    Returns
    -------
    (pivot (3,), axis (3,) unit toward the subject's left), or None without both tragions
    """
    if not {"tragion_l", "tragion_r"} <= set(landmarks):
        return None
    v = np.asarray(vertices, dtype=np.float64)
    left, right = v[landmarks["tragion_l"]], v[landmarks["tragion_r"]]
    axis = left - right
    axis /= np.linalg.norm(axis)
    if axis[0] < 0:
        axis = -axis
    forward = np.array([0.0, 0.0, 1.0]) - axis[2] * axis
    forward /= np.linalg.norm(forward)
    up = np.cross(forward, axis)
    pivot = 0.5 * (left + right) + CONDYLE_FORWARD_MM * forward - CONDYLE_BELOW_MM * up
    return pivot, axis


def lower_incisor_edge(vertices, landmarks, fdp):
    """(3,) mm: where the lower central incisors' edge goes at occlusion (the placement's stomion
    and depth, :mod:`conformation.organs.fitting`), or None without the landmarks."""
    depth = incisor_depth(vertices, landmarks, fdp)
    if depth is None:
        return None
    stomion = mouth_of(vertices, landmarks).stomion
    return np.array([stomion[0], stomion[1] + LOWER_EDGE_MM[0], depth["labial_z_mm"] - LOWER_EDGE_MM[1]])


def _moved(points, pivot, axis, theta, glide, steps):
    """(S, N, 3): points turned by steps * theta (rad) about the axis, translated steps * glide."""
    out = []
    for s in steps:
        r = rotation_matrix(axis, np.rad2deg(theta * s))
        out.append(pivot + (points - pivot) @ r.T + s * glide)
    return np.stack(out)


def jaw_from_face(face, fdp, *, occlusion, pivot=None, axis=None):
    """The jaw's rigid motion that carries the witnesses along the face (module docstring).

    Parameters
    ----------
    face : conformation.organs.build.FaceModel
    fdp : dict, FDP name -> vertex index (needs the :data:`WITNESSES`)
    occlusion : (P,) float array, SD units, where the teeth meet
    pivot, axis : (3,) float arrays, optional, the condyle axis (a skull model's); default
        :func:`condyles_from_tragions`

    Returns
    -------
    JawEstimate (``source`` ``"lip and chin"``), or None when the face lacks the tragions (and no
    axis is given), the witnesses or jaw_open
    """
    from scipy.optimize import least_squares

    names = face.parameter_names
    if "jaw_open" not in names or not set(WITNESSES) <= set(fdp):
        return None
    occlusion = np.asarray(occlusion, dtype=np.float64)
    rest = face.at(occlusion)
    if pivot is None:
        found = condyles_from_tragions(rest, face.landmarks)
        if found is None:
            return None
        pivot, axis = found
    pivot, axis = np.asarray(pivot, dtype=np.float64), np.asarray(axis, dtype=np.float64)
    k = names.index("jaw_open")
    index = [fdp[n] for n in WITNESSES]
    weights = np.array([[0.0, wy, wz] for wy, wz in WITNESSES.values()])
    points = rest[index]
    edge = lower_incisor_edge(rest, face.landmarks, fdp)
    if edge is not None:
        points[0] = edge
    column = np.asarray(face.basis, dtype=np.float64)[k][index]
    top = max(float(face.parameters[k].max), float(occlusion[k]) + 0.5)
    steps = np.linspace(0.0, min(top, FIT_TOP) - float(occlusion[k]), 6)[1:]
    wanted = points[None] + steps[:, None, None] * column[None]

    def residual(x):
        got = _moved(points, pivot, axis, x[0], x[1:], steps)
        return np.concatenate([((got - wanted) * weights[None]).ravel(), GLIDE_RIDGE * x[1:]])

    lever = np.linalg.norm(np.cross(axis, points[0] - pivot))
    guess = np.r_[-column[0, 1] / max(lever, 1e-6), 0.0, 0.0, 0.0]
    fit = least_squares(residual, guess)
    theta, glide = float(fit.x[0]), fit.x[1:]
    if abs(theta) < 1e-6:
        raise OrganFitError("jaw fit: the lower lip and chin do not move along jaw_open")
    got = _moved(points, pivot, axis, theta, glide, steps)
    error = np.linalg.norm((got - wanted)[:, 0], axis=-1)
    moved = np.linalg.norm(wanted - points[None], axis=-1)[:, 0]
    advance = np.zeros(3)
    if "jaw_advance" in names:
        cols = np.asarray(face.basis, dtype=np.float64)[names.index("jaw_advance")][index]
        w = weights.sum(axis=1)
        advance = (cols * w[:, None]).sum(axis=0) / w.sum()
    rms = float(np.sqrt(np.mean(error ** 2)))
    return JawEstimate(pivot=pivot, axis=axis, degrees_per_sd=float(np.rad2deg(theta)), advance_mm_per_sd=advance,
                       residual_mm=rms, residual_fraction=rms / max(float(np.sqrt(np.mean(moved ** 2))), 1e-12),
                       points_used=len(index), points_given=len(index), source="lip and chin",
                       glide_mm_per_sd=np.asarray(glide, dtype=np.float64))
