"""The MPEG-4 layer of a built speaker: FDP feature points and FAPUs on the neutral face.

Feature points (vertex indices, ISO/IEC 14496-2 Annex C) come, each from the first source that
has it (later sources win):

1. the generic's landmarks: 8.1 labrale superius, 8.2 labrale inferius, 8.3 / 8.4 and 2.4 / 2.5
   the cheilions (left / right), 2.2 / 2.3 the stomia, 2.10 pogonion, 2.1 gnathion, 2.13 / 2.14
   the gonia, 9.3 pronasale, 9.15 subnasale, the eye corners 3.7 / 3.11 (left eye: outer,
   inner) and 3.8 / 3.12 (right eye), and 3.5 / 3.6 the eyes' centres (the front-most vertex
   between each eye's corners: the pupil under a closed lid);
2. the session's lip-contour markers where the build placed them: 2.4 / 2.5 the contour's
   corners, 2.2 / 2.3 the upper / lower markers nearest the middle, 2.6 / 2.7 (upper) and
   2.8 / 2.9 (lower) those nearest a quarter of the mouth's width left / right of it, and over
   (under) each of these the outer contour's 8.5 - 8.8, the front-most point of the lip there;
3. the generic's own FDP annotation, when one lies beside its landmark file
   (``<landmarks>.fdp.json`` or ``fdp.json``: ``{"fdp": {"2.1": vertex, ...}}``), which can
   name any point, the brows' 4.x and the eyelids' 3.1 - 3.4 among them.

The FAPUs (:func:`runtime.mpeg4.basis.fapu_distances`) are measured on the neutral face the points
were picked on; a FAPU whose points are missing, or not apart (IRISD of closed eyes), is left out.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from conformation.speaker.settings import BuildError

__all__ = ["LANDMARK_FDP", "annotation_path", "read_fdp_annotation", "speaker_mpeg4"]

#: FDP name -> landmark name.
LANDMARK_FDP = {
    "8.1": "labrale_superius", "8.2": "labrale_inferius", "8.3": "cheilion_l", "8.4": "cheilion_r",
    "2.4": "cheilion_l", "2.5": "cheilion_r", "2.2": "stomion_upper", "2.3": "stomion_lower",
    "2.10": "pogonion", "2.1": "gnathion", "2.13": "gonion_l", "2.14": "gonion_r",
    "9.3": "pronasale", "9.15": "subnasale",
    "3.7": "exocanthion_l", "3.11": "endocanthion_l", "3.8": "exocanthion_r", "3.12": "endocanthion_r",
}


def annotation_path(landmarks_path):
    """The generic's FDP annotation beside its landmark file, or None."""
    if landmarks_path is None:
        return None
    lm = Path(landmarks_path)
    for candidate in (lm.with_name(lm.stem + ".fdp.json"), lm.with_name("fdp.json")):
        if candidate.is_file():
            return candidate
    return None


def read_fdp_annotation(path, n_vertices):
    """``{"fdp": {name: vertex index}}`` from a JSON file, checked against the mesh's vertices."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise BuildError(f"{path}: cannot read the FDP annotation ({exc})") from None
    fdp = doc.get("fdp") if isinstance(doc, dict) else None
    if not isinstance(fdp, dict):
        raise BuildError(f"{path}: fdp: expected an object FDP name -> vertex index, found {type(fdp).__name__}")
    bad = {k: v for k, v in fdp.items() if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < n_vertices}
    if bad:
        raise BuildError(f"{path}: fdp: expected vertex indices in [0, {n_vertices}), found {bad}")
    return {str(k): int(v) for k, v in fdp.items()}


def _eye_centre(vertices, outer, inner):
    """The front-most vertex within a third of the eye's width of its corners' midpoint."""
    mid = 0.5 * (vertices[outer] + vertices[inner])
    width = float(np.linalg.norm(vertices[outer] - vertices[inner]))
    near = np.flatnonzero(np.linalg.norm(vertices[:, :2] - mid[:2], axis=1) < width / 3.0)
    near = near[np.abs(vertices[near, 2] - mid[2]) < width]
    return int(near[np.argmax(vertices[near, 2])]) if len(near) else None


def _nearest_vertex(faces, triangle, barycentric):
    return int(faces[triangle][int(np.argmax(barycentric))])


def _contour_fdp(neutral, faces, contour, places):
    """Inner lip points from the lip-contour markers' places (module docstring, source 3)."""
    right, left = contour.corners
    at = {s: neutral[_nearest_vertex(faces, *places[s])] for s in [right, left] + contour.upper + contour.lower}
    centre = 0.5 * (at[right] + at[left])
    width = float(at[left][0] - at[right][0])
    out = {"2.4": _nearest_vertex(faces, *places[left]), "2.5": _nearest_vertex(faces, *places[right])}
    for markers, names in ((contour.upper, ("2.2", "2.6", "2.7")), (contour.lower, ("2.3", "2.8", "2.9"))):
        if not markers or not width > 0:
            continue
        for name, x in zip(names, (centre[0], centre[0] + 0.25 * width, centre[0] - 0.25 * width)):
            best = min(markers, key=lambda s: abs(at[s][0] - x))
            out[name] = _nearest_vertex(faces, *places[best])
    return out


def _outer_midpoints(vertices, fdp, width):
    """8.5 - 8.8 over / under the inner midpoints 2.6 - 2.9: the front-most vertex of a thin
    vertical strip through each, within 0.35 of the mouth's width above (upper) or below it."""
    v = vertices
    out = {}
    for inner, outer, sign in (("2.6", "8.5", +1), ("2.7", "8.6", +1), ("2.8", "8.7", -1), ("2.9", "8.8", -1)):
        if inner not in fdp:
            continue
        p = v[fdp[inner]]
        dy = sign * (v[:, 1] - p[1])
        strip = np.flatnonzero((np.abs(v[:, 0] - p[0]) < 0.06 * width) & (dy > 0) & (dy < 0.35 * width) &
                               (np.abs(v[:, 2] - p[2]) < 0.35 * width))
        if len(strip):
            out[outer] = int(strip[np.argmax(v[strip, 2])])
    return out


def speaker_mpeg4(neutral, faces, landmarks, *, contour=None, places=None, annotation=None):
    """FDP points and FAPUs of a built speaker (module docstring).

    Parameters
    ----------
    neutral : (V, 3) float64, the package's neutral face (M + A alpha at the neutral frame), mm
    faces : (F, 3) int
    landmarks : dict, landmark name -> vertex index
    contour : conformation.speaker.lips.SessionContour, optional, the session's lip contour
    places : dict, label -> (triangle, barycentric), the fleshpoints' places (with ``contour``)
    annotation : dict, optional, FDP name -> vertex index (the generic's own)

    Returns
    -------
    fdp : dict, FDP name -> vertex index
    fapu : dict, FAPU name -> value (mm; AU in rad)
    sources : dict, FDP name -> 'landmarks', 'lip contour' or 'annotation'
    """
    from runtime.mpeg4.basis import fapu_from_distances, fdp_positions

    v = np.asarray(neutral, dtype=np.float64)
    faces = np.asarray(faces)
    fdp, sources = {}, {}

    def take(points, source):
        fdp.update(points)
        sources.update({k: source for k in points})

    picked = {name: int(landmarks[lm]) for name, lm in LANDMARK_FDP.items() if lm in landmarks}
    for eye, (outer, inner) in (("3.5", ("exocanthion_l", "endocanthion_l")),
                                ("3.6", ("exocanthion_r", "endocanthion_r"))):
        if outer in landmarks and inner in landmarks:
            centre = _eye_centre(v, int(landmarks[outer]), int(landmarks[inner]))
            if centre is not None:
                picked[eye] = centre
    take(picked, "landmarks")
    if contour is not None and places is not None:
        inner = _contour_fdp(v, faces, contour, places)
        take(inner, "lip contour")
        width = float(v[inner["2.4"], 0] - v[inner["2.5"], 0])
        if width > 0:
            take(_outer_midpoints(v, inner, width), "lip contour")
    if annotation:
        take(dict(annotation), "annotation")
    return fdp, fapu_from_distances(_positive_units(fdp_positions(v, fdp))), sources


def _positive_units(positions):
    """The FAPU distances whose points are present and apart (one failing unit drops alone)."""
    from runtime.mpeg4.basis import FAPU_DEFINITIONS, Mpeg4Error, fapu_distances

    out = {}
    for unit, (a, b, _axis) in FAPU_DEFINITIONS.items():
        if a in positions and b in positions:
            try:
                out.update(fapu_distances({a: positions[a], b: positions[b]}))
            except Mpeg4Error:
                continue
    return out
