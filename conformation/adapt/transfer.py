"""A speaker's articulation carried onto a new head: correspondence, columns, anatomy scale.

:func:`transfer_articulation` takes a speaker's face model (M, A on its mesh, its landmarks and
neutral pose) and a head (vertices in mm, faces, landmarks) and gives the head its own M and A:

1. the head is registered onto the speaker's *neutral* face (the pose a head at rest shows; the
   mean face of a session has the mouth half open): :func:`conformation.registration.register`,
   landmark similarity then the matcher's lattice, then each head vertex's place on the speaker;
2. on the lips (within ``LIP_REACH`` mouth widths of the inner lip contour) a vertex placed on
   the speaker's other lip is placed again on its own: both meshes' lips are told apart by
   :func:`conformation.speaker.lips.lip_sides` (geodesic side of the inner lip contour), so an
   upper-lip vertex never takes the lower lip's motion, and the slit opens on the head;
3. each column of A is read at the places (a displacement field on the head, as local and smooth
   as the speaker's own, which its frame deformer made so), turned from the speaker's frame into
   the head's (the similarity's rotation) and scaled to the head's anatomy in the MPEG-4 units the
   method normalises by: lateral motion by the ratio of mouth widths (FAPU MW), vertical and
   forward motion by the ratio of mouth-nose separations (FAPU MNS);
4. the head's own mouth inside (the vertices behind its lips, which no place on the speaker's
   outer face stands for where the speaker's own inside motion was interpolated from
   fleshpoints, or replaced by organs) moves with the jaw (the rotation the transferred chin
   shows, fitted as the organ builder fits a jaw) up to its roof (``JAW_ROOF``); an inside placed
   on a speaker's own, measured inside (a phantom's) keeps that motion; then the columns are
   smoothed over the head's surface (a bending
   energy, :class:`conformation.registration.FrameDeformer`), so the lips' and the inside's
   motions meet without a seam;
5. the head's own vertices are its neutral face: ``M = head - A alpha_neutral``, so the package at
   the speaker's neutral alpha is the head exactly and one alpha is the same gesture on both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from conformation.registration import FrameDeformer, locate, place, register, vertex_locations

__all__ = ["Transfer", "anatomy_scale", "chin_jaw", "copied_columns", "inside_jaw_weight", "jaw_columns", "mouth_inside", "transfer_articulation"]

#: A head more than this many times larger or smaller than the speaker (mm) is a unit mistake.
MAX_SIZE_RATIO = 2.5
#: Lattice levels of the registration onto the speaker's neutral face.
LEVELS = 3
#: Bending weight of the smoothing of the transferred columns (relative to keeping them; the
#: uniform-in-mean-edge cotangent Laplacian of :class:`conformation.registration.FrameDeformer`).
SMOOTH_MU = 0.1
#: The mouth's inside starts this many mouth widths behind the stomion (the lips' inner surfaces
#: in front of it move with the lips).
DEPTH = 0.25
#: Lip sides are kept within this many mouth widths of the inner lip contour.
LIP_REACH = 0.12
#: The mouth's inside moves with the jaw up to the first height (mouth widths above the stomion)
#: and not above the second: about where the upper teeth's roots and the palate begin (chosen by
#: looking at the Face Cap rig, whose inside follows the jaw up to 0.15 and not above it).
JAW_ROOF = (0.1, 0.2)


@dataclass
class Transfer:
    """A speaker's articulation on a head.

    Attributes
    ----------
    mean : (V, 3) float64, mm, the head's M (the head itself at ``neutral_alpha``)
    basis : (P, V, 3) float64, mm per SD, the head's A
    triangles : (V,) int64, barycentric : (V, 3) float64, each head vertex's place on the speaker
    scale : (3,) float64, the anatomy factors (lateral, vertical, forward) applied to the motion
    rotation : (3, 3) float64, the speaker frame to the head frame
    registration : conformation.registration.Registration
    jaw : conformation.organs.jaw.JawEstimate or None, the jaw the adapted chin's motion shows
    summary : dict, for provenance
    """

    mean: np.ndarray
    basis: np.ndarray
    triangles: np.ndarray
    barycentric: np.ndarray
    scale: np.ndarray
    rotation: np.ndarray
    registration: object
    jaw: object = None
    summary: dict = field(default_factory=dict)


def _landmark_fapu(vertices, faces, landmarks):
    """FAPUs (mm) from landmarks alone, the same way on both faces (so their ratio is anatomy)."""
    from conformation.speaker.fdp import speaker_mpeg4

    return speaker_mpeg4(vertices, faces, landmarks)[1]


def anatomy_scale(speaker_face, speaker_faces, speaker_landmarks, head, head_faces, head_landmarks):
    """(lateral, vertical, forward) factors from the speaker's to the head's mouth, and why.

    MW (mouth width) scales lateral motion, MNS (mouth-nose separation) vertical and forward
    motion, as MPEG-4 expresses lip and jaw FAPs; a unit one face lacks falls back to the ratio of
    the other unit, and both to 1.

    Returns
    -------
    (3,) float64, dict (the FAPUs of both and the ratios)
    """
    fs = _landmark_fapu(speaker_face, speaker_faces, speaker_landmarks)
    fh = _landmark_fapu(head, head_faces, head_landmarks)
    ratio = {u: fh[u] / fs[u] for u in ("MW", "MNS") if u in fs and u in fh and fs[u] > 0}
    mw = ratio.get("MW", ratio.get("MNS", 1.0))
    mns = ratio.get("MNS", mw)
    return np.array([mw, mns, mns]), {"speaker_fapu_mm": {u: fs[u] for u in ("MW", "MNS") if u in fs},
                                      "head_fapu_mm": {u: fh[u] for u in ("MW", "MNS") if u in fh},
                                      "ratios": ratio}


def _lip_aware_places(reg, head_faces, speaker_face, speaker_faces, head_landmarks, speaker_landmarks):
    """Places of the registered head on the speaker, each lip's vertices on the same lip; and the
    head's lip side per vertex (+1 upper, -1 lower, 0 neither; None without a lip contour)."""
    from scipy.spatial import cKDTree

    from conformation.speaker.lips import generic_lip_contour, lip_sides

    tri, bary, dist = reg.triangles.copy(), reg.barycentric.copy(), reg.residual.copy()
    head_contour = generic_lip_contour(reg.vertices, head_faces, head_landmarks)
    speaker_contour = generic_lip_contour(speaker_face, speaker_faces, speaker_landmarks)
    if head_contour is None or speaker_contour is None:
        return tri, bary, dist, None, {"lip_sides": "not used: a face without a closed inner lip contour"}
    head_side = lip_sides(reg.vertices, head_faces, head_contour)
    speaker_side = lip_sides(speaker_face, speaker_faces, speaker_contour)
    face_side = speaker_side[np.asarray(speaker_faces)]
    moved = 0
    # On the lips only: a vertex farther than LIP_REACH mouth widths from the inner lip contour
    # keeps its place (the sides split the whole head in two; a chin vertex's nearest "lower"
    # triangle on the speaker is no better than its lattice place, and often worse).
    width = np.linalg.norm(reg.vertices[head_landmarks["cheilion_l"]] - reg.vertices[head_landmarks["cheilion_r"]])
    contour = reg.vertices[np.concatenate([head_contour.upper, head_contour.lower])]
    near = cKDTree(contour).query(reg.vertices)[0] < LIP_REACH * width
    for side in (1, -1):
        # Only a vertex placed on the other lip moves; the others keep their places (the
        # lattice's), which a search among one lip's triangles only would pull off the lip's edge.
        wrong = (face_side[tri] == -side).any(axis=1)
        mine = np.flatnonzero((head_side == side) & near & wrong)
        allowed = np.flatnonzero((face_side == side).all(axis=1))
        if len(mine) == 0 or len(allowed) == 0:
            continue
        t, b, d = locate(speaker_face, np.asarray(speaker_faces)[allowed], reg.vertices[mine])
        new_tri = allowed[t]
        moved += int((new_tri != tri[mine]).sum())
        tri[mine], bary[mine], dist[mine] = new_tri, b, d
    return tri, bary, dist, head_side, {"lip_sides": "upper and lower lip vertices placed on their own lip",
                                        "places_moved_to_their_lip": moved}


def mouth_inside(vertices, faces, landmarks):
    """Vertices (bool, (V,)) of the mouth's inside: behind an inner surface of the head on their
    line forward (:func:`conformation.organs.clearance.column_clearance`; the cheeks and lips'
    outer skin have none), deeper than ``DEPTH`` mouth widths behind the stomion, within 0.6 mouth widths of it
    sideways, 0.45 up and down and 1.2 back. The mouth as the organ builder reads it from the
    landmarks (:func:`conformation.organs.fitting.mouth_of`); none without its landmarks."""
    from conformation.organs.clearance import column_clearance
    from conformation.organs.fitting import OrganFitError, mouth_of

    v = np.asarray(vertices, dtype=np.float64)
    try:
        mouth = mouth_of(v, landmarks)
    except OrganFitError:
        return np.zeros(len(v), bool)
    d = v - mouth.stomion
    box = ((d[:, 2] < -DEPTH * mouth.width) & (d[:, 2] > -1.2 * mouth.width) & (np.abs(d[:, 0]) < 0.6 * mouth.width)
           & (np.abs(d[:, 1]) < 0.45 * mouth.width))
    out = np.zeros(len(v), bool)
    if box.any():
        out[box] = np.isfinite(column_clearance(v[box], v, faces, z_min=mouth.stomion[2] - 1.2 * mouth.width))
    return out


def transfer_articulation(speaker, head, head_faces, head_landmarks, *, neutral_alpha=None, levels=None,
                          lip_sides=True, scale=True, where="head"):
    """The speaker's M and A carried onto a head (module docstring).

    Parameters
    ----------
    speaker : runtime.package.ConformationPackage (or anything with mean, basis, faces, landmarks)
    head : (V, 3) float64, the head's neutral face, mm
    head_faces : (F, 3) int
    head_landmarks : dict, name -> head vertex index
    neutral_alpha : (P,) float, the speaker's neutral pose (default: its provenance's, else 0)
    levels : int, lattice levels of the registration (default ``LEVELS``)
    lip_sides : bool, place each lip's vertices on the speaker's same lip
    scale : bool, scale the motion by the anatomy (MW, MNS); False: the speaker's millimetres
    where : str, the head's file, for errors

    Returns
    -------
    Transfer
    """
    levels = LEVELS if levels is None else levels
    basis_s = np.asarray(speaker.basis, dtype=np.float64)
    if neutral_alpha is None:
        neutral_alpha = (getattr(speaker, "provenance", None) or {}).get("neutral_alpha", np.zeros(len(basis_s)))
    neutral_alpha = np.asarray(neutral_alpha, dtype=np.float64)
    face_s = np.asarray(speaker.mean, dtype=np.float64) + np.einsum("p,pvc->vc", neutral_alpha, basis_s)
    faces_s = np.asarray(speaker.faces, dtype=np.int64)
    head = np.asarray(head, dtype=np.float64)
    reg = register((head, head_faces), (face_s, faces_s), (head_landmarks, speaker.landmarks), levels=levels,
                   where=where)
    size = 1.0 / reg.scale                                               # head mm per speaker mm
    if not 1.0 / MAX_SIZE_RATIO <= size <= MAX_SIZE_RATIO:
        from conformation.adapt.head import AdaptError

        raise AdaptError(f"{where}: expected a head about the speaker's size once its units are mm, found it "
                         f"{size:.4g} times the speaker's (by the landmarks' similarity): the wrong --units?")
    if lip_sides:
        tri, bary, dist, side, lips = _lip_aware_places(reg, head_faces, face_s, faces_s, head_landmarks,
                                                        speaker.landmarks)
    else:
        tri, bary, dist, side, lips = reg.triangles, reg.barycentric, reg.residual, None, {"lip_sides": "not used"}
    columns = place(basis_s, faces_s, tri, bary)                          # (P, V, 3), speaker frame and mm
    linear = reg.similarity[:3, :3] / reg.scale
    rotation = linear.T                                                   # speaker frame -> head frame
    factors, anatomy = (anatomy_scale(face_s, faces_s, speaker.landmarks, head, head_faces, head_landmarks)
                        if scale else (np.ones(3), {"ratios": "not applied"}))
    # Scaled along the speaker's face axes (x lateral, y up, z forward), then turned into the head's.
    basis = np.einsum("ij,pvj->pvi", rotation, columns * factors)
    names = list(speaker.parameter_names)
    inside = mouth_inside(head, head_faces, head_landmarks)
    jaw = chin_jaw(head, basis, head_landmarks, names, inside)
    if inside.any() and jaw is not None:
        # No inside vertex lies on a lip (lip_sides reads 0 there), so the side cannot split it:
        # its height can. The floor and lower walls ride on the mandible; the roof stays.
        # An inside vertex placed on the speaker's own mouth inside keeps that place's motion
        # where the speaker's inside motion is its own (a phantom's); where it was only
        # interpolated (fleshpoints, none of them in the mouth) or the place is elsewhere (on the
        # lips' or cheeks' skin), the vertex takes the jaw's.
        speaker_inside = mouth_inside(face_s, faces_s, speaker.landmarks)
        if not _inside_measured(speaker, faces_s, speaker_inside):
            speaker_inside[:] = False
        unmatched = inside & ~speaker_inside[faces_s[tri]].any(axis=1)
        carried = inside_jaw_weight(head, head_landmarks) * unmatched
        basis[:, unmatched] = 0.0
        moving = carried > 0
        basis[:, moving] = jaw_columns(jaw, names, head[moving]) * carried[moving][None, :, None]
    basis = _smoothed(head, head_faces, basis)
    mean = head - np.einsum("p,pvc->vc", neutral_alpha, basis)
    summary = {"registration": reg.summary(), "places_on_speaker_mm": {"mean": float(dist.mean()),
                                                                        "p95": float(np.percentile(dist, 95)),
                                                                        "max": float(dist.max())},
               "anatomy_scale": {"lateral": float(factors[0]), "vertical": float(factors[1]),
                                 "forward": float(factors[2]), **anatomy},
               "neutral_alpha": neutral_alpha.tolist(), "levels": levels, "mouth_inside_vertices": int(inside.sum()),
               "mouth_inside_on_the_jaw": int(unmatched.sum()) if inside.any() and jaw is not None else 0,
               "smoothing_mu": SMOOTH_MU, "jaw": None if jaw is None else jaw.to_dict(), **lips}
    return Transfer(mean=mean, basis=basis, triangles=tri, barycentric=bary, scale=factors, rotation=rotation,
                    registration=reg, jaw=jaw, summary=summary)


def _inside_measured(speaker, faces, inside):
    """Whether the speaker's motion of its mouth's inside (``inside``, (V,) bool) is its own: a
    speaker without fleshpoints has it everywhere (its columns are its articulation); one built
    from fleshpoints only where a fleshpoint lies (``name -> [triangle, b0, b1, b2]``)."""
    points = getattr(speaker, "fleshpoints", None) or {}
    if not points:
        return True
    triangles = np.array([int(p[0]) for p in points.values()])
    return bool(inside[np.asarray(faces)[triangles]].any())


def inside_jaw_weight(vertices, landmarks):
    """(V,) float64 in [0, 1]: how much of the jaw's motion each point of the mouth's inside takes,
    1 up to ``JAW_ROOF[0]`` mouth widths above the stomion, fading to 0 at ``JAW_ROOF[1]`` (the
    roof, the palate behind the upper teeth, is fixed to the skull); zeros without the mouth's
    landmarks."""
    from conformation.organs.fitting import OrganFitError, mouth_of

    v = np.asarray(vertices, dtype=np.float64)
    try:
        mouth = mouth_of(v, landmarks)
    except OrganFitError:
        return np.zeros(len(v))
    height = (v[:, 1] - mouth.stomion[1]) / mouth.width
    return np.clip((JAW_ROOF[1] - height) / (JAW_ROOF[1] - JAW_ROOF[0]), 0.0, 1.0)


def chin_jaw(head, basis, landmarks, names, inside):
    """The jaw's rotation fitted to the transferred chin's motion along jaw_open (as the builder
    fits its jaw and chin fleshpoints, :func:`conformation.organs.jaw.estimate_jaw`), or None
    without jaw_open or the mouth's landmarks."""
    from conformation.organs.fitting import OrganFitError, mouth_of
    from conformation.organs.jaw import estimate_jaw

    if "jaw_open" not in names:
        return None
    try:
        mouth = mouth_of(head, landmarks)
    except OrganFitError:
        return None
    d = head - mouth.stomion
    chin = (~inside & (d[:, 1] < -0.2 * mouth.width) & (np.abs(d[:, 0]) < 0.6 * mouth.width)
            & (d[:, 2] > -0.8 * mouth.width))
    if chin.sum() < 4:
        return None
    advance = basis[names.index("jaw_advance")][chin] if "jaw_advance" in names else None
    try:
        return estimate_jaw(head[chin], basis[names.index("jaw_open")][chin], advance)
    except OrganFitError:
        return None


def jaw_columns(jaw, names, points):
    """(P, N, 3) mm per SD: points moving rigidly with the jaw (jaw_open's rotation, linearised,
    and jaw_advance's translation; the other parameters do not move them)."""
    out = np.zeros((len(names), len(points), 3))
    rate = np.deg2rad(jaw.degrees_per_sd) * np.asarray(jaw.axis, dtype=np.float64)
    out[names.index("jaw_open")] = np.cross(rate, np.asarray(points, dtype=np.float64) - jaw.pivot)
    if "jaw_advance" in names:
        out[names.index("jaw_advance")] = jaw.advance_mm_per_sd
    return out


def _smoothed(head, faces, basis):
    """The columns smoothed over the head's surface: the field nearest them with the bending
    energy ``SMOOTH_MU |L u|^2`` (one factorisation for all columns)."""
    used = np.unique(np.asarray(faces).ravel())
    tri, bary = vertex_locations(faces, used)
    deformer = FrameDeformer(head, faces, tri, bary, mu=SMOOTH_MU, eps=1e-6)
    out = basis.copy()
    out[:, used] = deformer.displacements(basis[:, used])[:, used]
    return out


def copied_columns(speaker, transfer):
    """The untransferred baseline: each head vertex takes the speaker's column at its nearest
    place once the landmark similarity has placed it (no lattice, no lip sides, no mouth inside),
    as it is (the speaker's frame and millimetres, no turn, no anatomy scale). (P, V, 3) float64."""
    basis = np.asarray(speaker.basis, dtype=np.float64)
    alpha = np.asarray(transfer.summary["neutral_alpha"], dtype=np.float64)
    face = np.asarray(speaker.mean, dtype=np.float64) + np.einsum("p,pvc->vc", alpha, basis)
    tri, bary, _ = locate(face, np.asarray(speaker.faces), transfer.registration.placed)
    return place(basis, np.asarray(speaker.faces), tri, bary)
