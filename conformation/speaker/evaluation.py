"""Real-data measures of a built speaker: how faithfully the package reproduces its session.

- :func:`marker_errors`: the package's fleshpoints placed from ``M + A alpha`` against the
  measured markers of the same frames, the measured ones brought onto the placed ones by the
  rigid fit of the skull markers (so head motion and the package's own frame drop out);
- :func:`upper_face_distortion`: how much the upper face (above the eye corners, in front of the
  ears, up to 40 mm over the glabella: no fleshpoint but the glabella and a few skull markers)
  is stretched against the generic, similarity-fitted onto the package's mean over all vertices;
- :func:`lip_redness_contrast`: whether the texture sits on the geometry: the package's first
  texture at the UVs of the labrale superius and inferius against glabella, nasion, pronasale;
- :func:`session_frames`, :func:`cross_validate`: build from some frames, track and measure the
  others (the neutral frame, the build's reference, stays in every build).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from conformation.matching.matcher import similarity_from_pairs
from conformation.speaker.sessions import rigid_fit
from conformation.registration import place

__all__ = ["cross_validate", "lip_redness_contrast", "marker_errors", "mocap_frames", "region_errors",
           "session_frames", "upper_face_distortion"]


def marker_errors(package, mocap, alpha):
    """Distances (T, N) from the package's placed fleshpoints to the measured markers, mm.

    Parameters
    ----------
    package : ConformationPackage, with fleshpoints and the session's skull markers in its
        provenance
    mocap : conformation.speaker.mocap.Mocap, raw frames (room coordinates, NaN where unseen)
    alpha : (T, P) float64, one row per mocap frame

    Returns
    -------
    errors : (T, N) float64, NaN where a marker was not seen; labels : list of N str (the
    mocap's labels that are fleshpoints of the package)
    """
    labels = [s for s in mocap.labels if s in package.fleshpoints]
    loc = np.array([package.fleshpoints[s] for s in labels], dtype=np.float64)
    placed = place(package.articulate(np.asarray(alpha, dtype=np.float64)).astype(np.float64), package.faces,
                   loc[:, 0].astype(np.int64), loc[:, 1:])
    pos = {s: i for i, s in enumerate(mocap.labels)}
    raw = mocap.points[:, [pos[s] for s in labels]]
    skull = [labels.index(s) for s in package.provenance["session"]["skull_markers"] if s in labels]
    out = np.full(raw.shape[:2], np.nan)
    for f in range(len(raw)):
        seen = [i for i in skull if np.isfinite(raw[f, i]).all()]
        r, t = rigid_fit(raw[f, seen], placed[f, seen])
        out[f] = np.linalg.norm(raw[f] @ r.T + t - placed[f], axis=1)
    return out, labels


def region_errors(errors, labels, groups, skull):
    """Mean error per group, and over all non-skull points, in mm (NaN-aware)."""
    pos = {s: i for i, s in enumerate(labels)}
    out = {"all": float(np.nanmean(errors[:, [i for s, i in pos.items() if s not in set(skull)]]))}
    for name, members in groups.items():
        idx = [pos[s] for s in members if s in pos]
        if idx and name != "skull":
            out[name] = float(np.nanmean(errors[:, idx]))
    return out


def upper_face_distortion(mean, faces, generic_vertices, landmarks):
    """95th percentile of |log(edge length ratio)| over the upper face (module docstring).

    Parameters
    ----------
    mean : (V, 3) float, the package's M, mm
    faces : (F, 3) int
    generic_vertices : (V, 3) float, the generic in its own units
    landmarks : dict, needs exocanthion_l/r, tragion_l/r and glabella

    Returns
    -------
    float
    """
    m = np.asarray(mean, dtype=np.float64)
    g = np.asarray(generic_vertices, dtype=np.float64)
    sim = similarity_from_pairs(g, m, scale=True)          # every vertex paired with itself
    ga = g @ sim[:3, :3].T + sim[:3, 3]
    eye_y = m[[landmarks["exocanthion_l"], landmarks["exocanthion_r"]], 1].mean()
    ear_z = m[[landmarks["tragion_l"], landmarks["tragion_r"]], 2].mean()
    upper = (m[:, 1] > eye_y - 5) & (m[:, 2] > ear_z) & (m[:, 1] < m[landmarks["glabella"], 1] + 40)
    f = np.asarray(faces)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = e[upper[e[:, 0]] & upper[e[:, 1]]]
    ratio = np.linalg.norm(m[e[:, 0]] - m[e[:, 1]], axis=1) / np.maximum(
        np.linalg.norm(ga[e[:, 0]] - ga[e[:, 1]], axis=1), 1e-12)
    return float(np.percentile(np.abs(np.log(ratio)), 95))


def lip_redness_contrast(package):
    """Redness R - (G + B)/2 of the first texture at the lips minus at the skin (levels of 255).

    Sampled over 5 x 5 texels at the UVs of the landmarks (package convention: v = 0 at the
    bottom, row 0 of the texture at the top). None when the package has no texture or lacks one
    of the landmarks.
    """
    names = ("labrale_superius", "labrale_inferius", "glabella", "nasion", "pronasale")
    if package.textures is None or not all(n in package.landmarks for n in names):
        return None
    tex = np.asarray(package.textures.images[0], dtype=np.float64)
    tex = tex * 255.0 if tex.max() <= 1.5 else tex
    h, w = tex.shape[:2]

    def redness(name):
        u, v = np.asarray(package.uv, dtype=np.float64)[package.landmarks[name]]
        r, c = int(round((1.0 - v) * (h - 1))), int(round(u * (w - 1)))
        patch = tex[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3, :3].reshape(-1, 3).mean(axis=0)
        return patch[0] - 0.5 * (patch[1] + patch[2])

    lips = np.mean([redness(n) for n in names[:2]])
    skin = np.mean([redness(n) for n in names[2:]])
    return float(lips - skin)


def session_frames(session, frames):
    """A session of some of its frames (ascending, distinct; the neutral frame among them)."""
    frames = np.asarray(frames, dtype=np.int64)
    if session.neutral not in set(frames.tolist()):
        raise ValueError(f"frames must include the neutral frame {session.neutral}")
    head = session.head_motion
    return dataclasses.replace(
        session, points=session.points[frames], neutral=int(np.flatnonzero(frames == session.neutral)[0]),
        frame_labels={int(np.flatnonzero(frames == f)[0]): v for f, v in session.frame_labels.items()
                      if f in set(frames.tolist())},
        head_motion=dataclasses.replace(head, rotations=head.rotations[frames], translations=head.translations[frames],
                                        residual_rms=head.residual_rms[frames]),
        photos=None, source={**session.source, "frames": len(frames)})


def mocap_frames(mocap, frames):
    """The same capture restricted to some frames."""
    return dataclasses.replace(mocap, points=mocap.points[np.asarray(frames, dtype=np.int64)])


def cross_validate(session, generic, mocap, *, folds=5, settings=None):
    """Build on all frames but one contiguous fold, track the fold and measure it, per fold.

    Parameters
    ----------
    session : Session, generic : Generic
    mocap : Mocap, the session's raw capture (the frames ``session`` was read from)
    folds : int, contiguous blocks of frames
    settings : BuildSettings, optional

    Returns
    -------
    list of dict per fold: ``frames`` (first, last), ``errors`` (T_fold, N) mm, ``labels``,
    ``track`` info, ``build_s``
    """
    import time

    from conformation.speaker.pipeline import build_session
    from conformation.speaker.tracking import track_mocap

    t_n = session.n_frames
    edges = np.linspace(0, t_n, folds + 1).astype(int)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        held = np.array([f for f in range(a, b) if f != session.neutral])
        train = np.array(sorted(set(range(t_n)) - set(held.tolist())))
        t0 = time.perf_counter()
        built = build_session(session_frames(session, train), generic, settings=settings).package
        seconds = time.perf_counter() - t0
        track, info = track_mocap(built, mocap_frames(mocap, held), warn=False)
        errors, labels = marker_errors(built, mocap_frames(mocap, held), track.values)
        out.append({"frames": (int(a), int(b - 1)), "errors": errors, "labels": labels, "track": info,
                    "build_s": seconds})
    return out
