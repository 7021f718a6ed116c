"""The neutral fit: the generic mesh deformed to pass through the neutral frame's fleshpoints.

The generic arrives in millimetres, placed on the session by the landmark similarity (and, when
asked, the matching's lattice). Every fleshpoint then gets a place on the generic, a triangle and
barycentric coordinates, and the mesh is deformed so that each place lands on its fleshpoint:

- a fleshpoint named as a landmark of the generic takes that landmark's vertex, below the eye
  corners (above them, glabella and nasion, a pair would slide the brows and eyes, which no
  other fleshpoint holds, by the few millimetres two meshes' notions of such a curvature
  landmark differ: those take their closest point);
- the lip-contour markers take the generic's inner lip contour (:mod:`conformation.speaker.lips`):
  the corners the cheilions (in the first round, before any point is placed by closeness, so a
  session's mouth corners deeper in the cheek than the scan's draw the scan's there), the upper
  markers their closest point along the upper lip's contour and the lower along the lower's, so
  the slit stays between them (the session's ``cheilion_*`` landmarks, a few mm off its
  contour's corners, are then placed like any other point);
- every other fleshpoint the closest point of the deformed mesh (over a few rounds), on the part
  of the mesh facing the fleshpoint surface (not the inside of the mouth, the nostrils or an
  eyeball), a lip marker on its own lip only.

The deformation (:class:`conformation.registration.StrainField`) keeps the scan's edge lengths
as far as the fleshpoints allow, with the pairing near-hard, so the places are interpolated (the
fit's residual is reported) and the scan is stretched only where the fleshpoints ask for it; its
bending weight grows away from the face's fleshpoints, so the few skull markers move the scalp
as a smooth whole. The matching's lattice is not used: its cells follow the creases of the
coarse fleshpoint surface and bend a scan's eyes and mouth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from conformation.registration import (
    StrainField,
    facing_faces,
    facing_vertices,
    locate,
    place,
    vertex_locations,
    weld,
)
from conformation.speaker.lips import generic_lip_contour, lip_sides, session_lip_contour
from conformation.speaker.transfer import triangulate_fleshpoints

__all__ = ["NeutralFit", "facing_faces", "facing_vertices", "fit_neutral"]

LIP_MARKER_GROUPS = ("lips",)
#: A point is placed beyond the faced part when its place there is this much (and twice) farther.
FARTHER_MM = 0.25
#: Lip markers nearer a mouth corner than this fraction of the mouth's width may take either lip:
#: at the corners the two lips meet and the side of the slit is not defined.
CORNER_FRACTION = 0.08


@dataclass
class NeutralFit:
    """The generic through the neutral frame's fleshpoints.

    Attributes
    ----------
    vertices : (V, 3) float64, the fitted neutral mesh, mm
    triangles : (N,) int64, barycentric : (N, 3) float64
        Each session point's place on the mesh (the session's label order).
    residual : (N,) float64, mm: distance from each place on the fitted mesh to its fleshpoint
    kinds : list of N str: ``landmark``, ``contour`` or ``closest`` (how the place was chosen)
    summary : dict, for the build's provenance
    contour : conformation.speaker.lips.SessionContour or None, the session's lip contour when
        its markers were placed on the generic's
    """

    vertices: np.ndarray
    triangles: np.ndarray
    barycentric: np.ndarray
    residual: np.ndarray
    kinds: list
    summary: dict = field(default_factory=dict)
    contour: object = None


def fit_neutral(vertices, faces, landmarks, session, *, strain=3e-3, mu=3e-5, lam=3e-4, eps=3e-7, far_mm=15.0,
                rounds=4, facing_mm=12.0, max_edge_ratio=3.0, contour=True):
    """Fit the generic to the neutral frame's fleshpoints (module docstring).

    Parameters
    ----------
    vertices : (V, 3) float64, the generic placed on the session, mm
    faces : (F, 3) int
    landmarks : dict, landmark name -> vertex index of the generic
    session : conformation.speaker.sessions.Session
    strain, mu, lam, eps : float, weights of the deformation's strain, bending, membrane and
        rest terms, the pairing's weight being 1 (:class:`conformation.registration.StrainField`)
    far_mm : float or None, the distance from the face's fleshpoints over which the bending
        weight grows (None: uniform)
    rounds : int, closest-point rounds (at least 1); after the last solve the points placed by
        closest point are placed once more on the fitted mesh
    facing_mm : float, generic vertices this close to the fleshpoint surface may take fleshpoints
    max_edge_ratio : float, of the fleshpoint triangulation (see ``triangulate_fleshpoints``)
    contour : bool, place the lip-contour markers on the generic's lip contour

    Returns
    -------
    NeutralFit
    """
    x0 = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    labels = list(session.labels)
    neutral = session.neutral_points
    skull = set(session.skull)
    model = [i for i, s in enumerate(labels) if s not in skull]
    surf_points = neutral[model]
    surf_faces = triangulate_fleshpoints(surf_points, max_edge_ratio=max_edge_ratio)
    notes = []
    kinds = ["closest"] * len(labels)
    lips = _lip_places(x0, faces, landmarks, session, contour)
    if lips is None and contour and session.groups.get("lip_contour"):
        notes.append("no closed lip contour found on the generic (or too few contour markers): "
                     "lip-contour markers placed at their closest points")
    bands, first, gen_contour, ses_contour = lips or ({}, {}, None, None)
    for i in list(first) + [i for i, (preferred, _) in bands.items() if preferred is not None]:
        kinds[i] = "contour"
    fixed, skip = _landmark_pairs(x0, faces, landmarks, session, corners_taken=lips is not None)
    free = np.array([i for i in range(len(labels)) if i not in fixed], dtype=np.int64)
    current = x0
    tri = np.zeros(len(labels), dtype=np.int64)
    bary = np.zeros((len(labels), 3))
    for i, (t, b) in fixed.items():
        tri[i], bary[i], kinds[i] = t, b, "landmark"
        bands.pop(i, None)
    history = []
    # Away from the face's fleshpoints the bending weight grows (1 + (d / far_mm)^2)^2: there
    # the few skull markers move the scalp as a smooth whole instead of raising a bump each,
    # while the face, where the fleshpoints are dense, is fitted keeping its edge lengths.
    bending = None
    if far_mm:
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(surf_points).query(x0)
        bending = (1.0 + (dist / far_mm) ** 2) ** 2
    field_ = StrainField(x0, faces, strain=strain, mu=mu, lam=lam, eps=eps, bending=bending)
    skull_free = {i for i in free if labels[i] in skull}
    u = None
    rounds = max(int(rounds), 1)
    for r in range(rounds + 1):
        if r > 0 and len(free):
            _closest_places(current, faces, neutral, free, surf_points, surf_faces, facing_mm, skull_free, bands,
                            tri, bary)
        if r == 0:
            for i, (t_, b_) in first.items():
                tri[i], bary[i] = t_, b_
        use = np.array(sorted(set(fixed) | set(first)) if r == 0 else range(len(labels)), dtype=np.int64)
        if len(use) == 0:
            continue
        # The intermediate rounds only place points: the isotropic field is close enough there.
        # The last rounds iterate from the previous solution, preconditioned by the previous
        # round's factorisation (the places moved little).
        u, steps = field_.solve(faces, tri[use], bary[use], neutral[use] - place(x0, faces, tri[use], bary[use]),
                                start=u, iterate=r >= rounds - 1, refactor=r < rounds - 1)
        current = x0 + u
        res = np.linalg.norm(place(current, faces, tri[use], bary[use]) - neutral[use], axis=1)
        history.append({"points": len(use), "residual_mean_mm": float(res.mean()), "residual_max_mm": float(res.max()),
                        "cg_iterations": steps})
    if len(free):
        # The closest-point places once more on the fitted mesh: each such fleshpoint is then
        # as near the surface as it can be (the solve leaves a little where places crowd).
        _closest_places(current, faces, neutral, free, surf_points, surf_faces, facing_mm, skull_free, bands,
                        tri, bary)
    residual = np.linalg.norm(place(current, faces, tri, bary) - neutral, axis=1)
    moved = np.linalg.norm(current - x0, axis=1)
    summary = {
        "method": "fleshpoint interpolation", "strain": strain, "mu": mu, "lam": lam, "eps": eps, "far_mm": far_mm,
        "rounds": int(rounds),
        "places": {k: kinds.count(k) for k in ("landmark", "contour", "closest")},
        "landmarks_by_closest_point": sorted(skip),
        "lip_contour": None if ses_contour is None else {
            "generic_upper_vertices": len(gen_contour.upper), "generic_lower_vertices": len(gen_contour.lower),
            "corners": list(ses_contour.corners), "upper": len(ses_contour.upper), "lower": len(ses_contour.lower),
            "split_frame": ses_contour.frame},
        "residual_mm": {"mean": float(residual.mean()), "max": float(residual.max())},
        "displacement_mm": {"mean": float(moved.mean()), "p99": float(np.percentile(moved, 99)),
                            "max": float(moved.max())},
        "rounds_history": history, "notes": notes,
    }
    return NeutralFit(vertices=current, triangles=tri, barycentric=bary, residual=residual, kinds=kinds,
                      summary=summary, contour=ses_contour)


def _lip_places(x0, faces, landmarks, session, contour):
    """How the lip markers are placed: bands of faces, and the corners' first places.

    Returns
    -------
    None when there is no lip contour to use; else ``bands`` (label index -> (preferred faces,
    fallback faces), see :func:`_closest_places`), ``first`` (label index -> (triangle,
    barycentric): the corners on the cheilions, in the first round only), the generic's
    LipContour and the session's SessionContour.
    """
    labels = list(session.labels)
    pos = {s: i for i, s in enumerate(labels)}
    lip_labels = session.groups.get("lip_contour", [])
    if not contour or not lip_labels:
        return None
    gen = generic_lip_contour(x0, faces, landmarks)
    ses = session_lip_contour(session.points[:, [pos[s] for s in lip_labels]], lip_labels) if gen is not None else None
    if ses is None:
        return None
    face_side = lip_sides(x0, faces, gen)[faces]
    on_side = {+1: np.flatnonzero((face_side >= 0).all(axis=1)), -1: np.flatnonzero((face_side <= 0).all(axis=1))}
    rep = weld(x0)
    welded = rep[faces]

    def touching(chain):
        return np.flatnonzero(np.isin(welded, rep[np.asarray(chain)]).any(axis=1))

    # A contour marker's band: faces along its lip's contour, wholly on that lip (not the corner
    # vertices the two lips share), so the slit stays between the two lips' markers.
    bands = {}
    for chain, markers, s in ((gen.upper, ses.upper, +1), (gen.lower, ses.lower, -1)):
        band = np.intersect1d(touching(chain), np.flatnonzero((face_side == s).all(axis=1)))
        bands.update({pos[n]: (band, band) for n in markers})
    t_, b_ = vertex_locations(faces, gen.upper[[0, -1]])
    first = {pos[n]: (int(a), b) for n, a, b in zip(ses.corners, t_, b_)}
    # The other lip markers on their own lip, but near the corners, where the lips meet.
    corners = session.neutral_points[[pos[n] for n in ses.corners]]
    width = float(np.linalg.norm(corners[1] - corners[0]))
    others = [s for g in LIP_MARKER_GROUPS for s in session.groups.get(g, ()) if s not in set(lip_labels)
              and np.linalg.norm(corners - session.neutral_points[pos[s]], axis=1).min() > CORNER_FRACTION * width]
    if others:
        for s, v in zip(others, ses.side(session.points[ses.frame, [pos[s] for s in others]])):
            bands[pos[s]] = (None, on_side[int(v)])
    return bands, first, gen, ses


def _landmark_pairs(x0, faces, landmarks, session, *, corners_taken):
    """Landmark fleshpoints placed on their vertices: label index -> (triangle, barycentric),
    and the names placed by closest point instead (the cheilions when the lip contour's corners
    take them; those above the eye corners)."""
    pos = {s: i for i, s in enumerate(session.labels)}
    skip = {"cheilion_l", "cheilion_r"} if corners_taken else set()
    eyes = [landmarks[n] for n in ("exocanthion_l", "exocanthion_r") if n in landmarks]
    if eyes:
        eye_y = float(np.mean(x0[eyes, 1]))
        skip |= {n for n, i in landmarks.items() if x0[i, 1] > eye_y and n not in ("exocanthion_l", "exocanthion_r")}
    out = {}
    for name, vertex in landmarks.items():
        label = session.landmarks.get(name)
        if label is not None and name not in skip:
            t, b = vertex_locations(faces, np.array([vertex]))
            out[pos[label]] = (int(t[0]), b[0])
    return out, {n for n in skip if n in session.landmarks}


def _closest_places(mesh, faces, neutral, free, surf_points, surf_faces, facing_mm, skull, bands, tri, bary):
    """Closest places (in place in ``tri``, ``bary``) of the ``free`` points on the mesh as it is.

    A point is placed on the faces facing the fleshpoint surface, or on its band when it has one
    (``bands``: label index -> (preferred faces or None for the faced ones, fallback faces):
    a lip-contour marker on its lip's contour, a lip marker on its own lip); a skull marker, or
    a point whose preferred place is much farther than its fallback place (beyond the faced
    part: the scalp, the border), on the fallback faces (the whole mesh when it has no band).
    """
    part = facing_vertices(mesh, faces, surf_points, surf_faces, facing_mm)[faces].all(axis=1)
    faced = np.flatnonzero(facing_faces(mesh, faces, surf_points, surf_faces, among=part))
    everywhere = np.arange(len(faces))
    groups = {}
    for k, i in enumerate(free):
        preferred, fallback = bands.get(int(i), (None, everywhere))
        key = (id(preferred), id(fallback))
        groups.setdefault(key, (preferred, fallback, []))[2].append(k)
    for preferred, fallback, ks in groups.values():
        ks = np.array(ks)
        allowed = np.intersect1d(faced, fallback) if preferred is None else preferred
        t_all, b_all, d_all = locate(mesh, faces[fallback], neutral[free[ks]])
        t, b, d = locate(mesh, faces[allowed], neutral[free[ks]])
        t = allowed[t]
        far = ((d > 2.0 * d_all) & (d > d_all + FARTHER_MM)) | np.array([int(free[k]) in skull for k in ks])
        t[far], b[far] = fallback[t_all[far]], b_all[far]
        tri[free[ks]], bary[free[ks]] = t, b
