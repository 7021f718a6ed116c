"""A speaker's articulation carried onto a new head: correspondence, columns, anatomy scale.

:func:`transfer_articulation` takes a speaker's face model (M, A on its mesh, its landmarks and
neutral pose) and a head (vertices in mm, faces, landmarks) and gives the head its own M and A:

1. the head is registered onto the speaker's *neutral* face (the pose a head at rest shows; the
   mean face of a session has the mouth half open): :func:`conformation.registration.register`,
   landmark similarity then the matcher's lattice, then each head vertex's place on the speaker;
2. near the mouth the place is looked for on the same lip only: both meshes' lips are told apart
   by :func:`conformation.speaker.lips.lip_sides` (geodesic side of the inner lip contour), so an
   upper-lip vertex never takes the lower lip's motion, and the slit opens on the head;
3. each column of A is read at the places (a displacement field on the head, as local and smooth
   as the speaker's own, which its frame deformer made so), turned from the speaker's frame into
   the head's (the similarity's rotation) and scaled to the head's anatomy in the MPEG-4 units the
   method normalises by: lateral motion by the ratio of mouth widths (FAPU MW), vertical and
   forward motion by the ratio of mouth-nose separations (FAPU MNS);
4. the head's own mouth inside (the vertices behind its lips, which no place on the speaker's
   outer face stands for: the speaker's own mouth inside was replaced by organs) takes the smooth
   extension of the face's motion around it (:func:`conformation.registration.extend_displacements`' energy);
5. the head's own vertices are its neutral face: ``M = head - A alpha_neutral``, so the package at
   the speaker's neutral alpha is the head exactly and one alpha is the same gesture on both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from conformation.registration import FrameDeformer, locate, place, register, vertex_locations

__all__ = ["Transfer", "anatomy_scale", "copied_columns", "mouth_inside", "transfer_articulation"]

#: Lattice levels of the registration onto the speaker's neutral face.
LEVELS = 3
#: Bending and rest weights of the mouth inside's extension (the builder's frame deformer's).
EXTEND_MU, EXTEND_EPS = 3e-3, 3e-4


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
    summary : dict, for provenance
    """

    mean: np.ndarray
    basis: np.ndarray
    triangles: np.ndarray
    barycentric: np.ndarray
    scale: np.ndarray
    rotation: np.ndarray
    registration: object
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
    """Places of the registered head on the speaker, each lip's vertices on the same lip."""
    from conformation.speaker.lips import generic_lip_contour, lip_sides

    tri, bary, dist = reg.triangles.copy(), reg.barycentric.copy(), reg.residual.copy()
    head_contour = generic_lip_contour(reg.vertices, head_faces, head_landmarks)
    speaker_contour = generic_lip_contour(speaker_face, speaker_faces, speaker_landmarks)
    if head_contour is None or speaker_contour is None:
        return tri, bary, dist, {"lip_sides": "not used: a face without a closed inner lip contour"}
    head_side = lip_sides(reg.vertices, head_faces, head_contour)
    speaker_side = lip_sides(speaker_face, speaker_faces, speaker_contour)
    face_side = speaker_side[np.asarray(speaker_faces)]
    moved = 0
    for side in (1, -1):
        # Near the mouth only: a vertex farther than the mouth's width from it keeps its place.
        width = np.linalg.norm(reg.vertices[head_landmarks["cheilion_l"]] - reg.vertices[head_landmarks["cheilion_r"]])
        centre = 0.5 * (reg.vertices[head_landmarks["cheilion_l"]] + reg.vertices[head_landmarks["cheilion_r"]])
        near = np.linalg.norm(reg.vertices - centre, axis=1) < width
        mine = np.flatnonzero((head_side == side) & near)
        allowed = np.flatnonzero((face_side == side).all(axis=1))
        if len(mine) == 0 or len(allowed) == 0:
            continue
        t, b, d = locate(speaker_face, np.asarray(speaker_faces)[allowed], reg.vertices[mine])
        new_tri = allowed[t]
        moved += int((new_tri != tri[mine]).sum())
        tri[mine], bary[mine], dist[mine] = new_tri, b, d
    return tri, bary, dist, {"lip_sides": "upper and lower lip vertices placed on their own lip",
                             "places_moved_to_their_lip": moved}


def mouth_inside(vertices, landmarks):
    """Vertices (bool, (V,)) behind the lips inside the mouth: deeper than 6 mm behind the
    stomia, within 0.6 mouth widths of them sideways, 0.45 up and down and 1.2 back."""
    v = np.asarray(vertices, dtype=np.float64)
    need = ("stomion_upper", "stomion_lower", "cheilion_l", "cheilion_r")
    if any(n not in landmarks for n in need):
        return np.zeros(len(v), bool)
    centre = 0.5 * (v[landmarks["stomion_upper"]] + v[landmarks["stomion_lower"]])
    width = float(np.linalg.norm(v[landmarks["cheilion_l"]] - v[landmarks["cheilion_r"]]))
    d = v - centre
    return ((d[:, 2] < -6.0) & (d[:, 2] > -1.2 * width) & (np.abs(d[:, 0]) < 0.6 * width)
            & (np.abs(d[:, 1]) < 0.45 * width))


def transfer_articulation(speaker, head, head_faces, head_landmarks, *, neutral_alpha=None, levels=LEVELS,
                          lip_sides=True, scale=True, where="head"):
    """The speaker's M and A carried onto a head (module docstring).

    Parameters
    ----------
    speaker : runtime.package.ConformationPackage (or anything with mean, basis, faces, landmarks)
    head : (V, 3) float64, the head's neutral face, mm
    head_faces : (F, 3) int
    head_landmarks : dict, name -> head vertex index
    neutral_alpha : (P,) float, the speaker's neutral pose (default: its provenance's, else 0)
    levels : int, lattice levels of the registration
    lip_sides : bool, place each lip's vertices on the speaker's same lip
    scale : bool, scale the motion by the anatomy (MW, MNS); False: the speaker's millimetres
    where : str, the head's file, for errors

    Returns
    -------
    Transfer
    """
    basis_s = np.asarray(speaker.basis, dtype=np.float64)
    if neutral_alpha is None:
        neutral_alpha = (getattr(speaker, "provenance", None) or {}).get("neutral_alpha", np.zeros(len(basis_s)))
    neutral_alpha = np.asarray(neutral_alpha, dtype=np.float64)
    face_s = np.asarray(speaker.mean, dtype=np.float64) + np.einsum("p,pvc->vc", neutral_alpha, basis_s)
    faces_s = np.asarray(speaker.faces, dtype=np.int64)
    head = np.asarray(head, dtype=np.float64)
    reg = register((head, head_faces), (face_s, faces_s), (head_landmarks, speaker.landmarks), levels=levels,
                   where=where)
    if lip_sides:
        tri, bary, dist, lips = _lip_aware_places(reg, head_faces, face_s, faces_s, head_landmarks, speaker.landmarks)
    else:
        tri, bary, dist, lips = reg.triangles, reg.barycentric, reg.residual, {"lip_sides": "not used"}
    columns = place(basis_s, faces_s, tri, bary)                          # (P, V, 3), speaker frame and mm
    linear = reg.similarity[:3, :3] / reg.scale
    rotation = linear.T                                                   # speaker frame -> head frame
    factors, anatomy = (anatomy_scale(face_s, faces_s, speaker.landmarks, head, head_faces, head_landmarks)
                        if scale else (np.ones(3), {"ratios": "not applied"}))
    # Scaled along the speaker's face axes (x lateral, y up, z forward), then turned into the head's.
    basis = np.einsum("ij,pvj->pvi", rotation, columns * factors)
    inside = mouth_inside(head, head_landmarks)
    used = np.zeros(len(head), bool)
    used[np.asarray(head_faces).ravel()] = True
    if (inside & used).any() and (~inside & used).any():
        # One factorisation for every column (extend_displacements' energy, all columns at once).
        known = np.flatnonzero(~inside & used)
        tri_k, bary_k = vertex_locations(head_faces, known)
        deformer = FrameDeformer(head, head_faces, tri_k, bary_k, mu=EXTEND_MU, eps=EXTEND_EPS)
        basis = deformer.displacements(basis[:, known])
    mean = head - np.einsum("p,pvc->vc", neutral_alpha, basis)
    summary = {"registration": reg.summary(), "places_on_speaker_mm": {"mean": float(dist.mean()),
                                                                        "p95": float(np.percentile(dist, 95)),
                                                                        "max": float(dist.max())},
               "anatomy_scale": {"lateral": float(factors[0]), "vertical": float(factors[1]),
                                 "forward": float(factors[2]), **anatomy},
               "neutral_alpha": neutral_alpha.tolist(), "levels": levels, "mouth_inside_vertices": int(inside.sum()),
               **lips}
    return Transfer(mean=mean, basis=basis, triangles=tri, barycentric=bary, scale=factors, rotation=rotation,
                    registration=reg, summary=summary)


def copied_columns(speaker, transfer):
    """The untransferred baseline: each head vertex takes the speaker's column at its place as it
    is (the speaker's frame and millimetres, no turn, no anatomy scale). (P, V, 3) float64."""
    return place(np.asarray(speaker.basis, dtype=np.float64), np.asarray(speaker.faces), transfer.triangles,
                 transfer.barycentric)
