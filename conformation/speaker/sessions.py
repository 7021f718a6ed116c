"""Speaker sessions: the builder's input folder, read, checked and stabilised (method 3.1).

A session folder holds ``session.toml``::

    speaker = "phantom-3"
    units = "mm"                       # of CSV motion capture (C3D and TRC carry theirs)
    [mocap]
    file = "markers.c3d"               # .c3d, .trc or .csv
    neutral_frame = 0
    max_gap = 8                        # longest gap (frames) that is interpolated
    [groups]                           # a list of labels, or {prefix = "jaw_"} / {prefix = [...]}
    jaw = {prefix = "jaw_"}
    lips = ["labrale_superius", "labrale_inferius", "cheilion_l", "cheilion_r"]
    [skull]
    markers = "skull"                  # a group name or a list of labels (rigid markers)
    [landmarks]                        # landmark name -> point label (the generic mesh's names)
    pronasale = "pronasale"
    [frame_labels]                     # optional: frame index -> label (visemes)
    12 = "a"
    [generic]
    mesh = "generic.npz"               # .npz (vertices, faces[, uv, textures, texture_weights])
    landmarks = "generic_landmarks.json"   # or any mesh file conformation.meshio reads
    [[recipe]]                         # optional: overrides the default guided-PCA recipe
    name = "jaw_open"
    groups = ["jaw", "chin"]
    sign = "-y"
    [photos]                           # optional: calibrated photos of some frames (appearance)
    index = "photos/photos.json"
    cameras = "photos/cameras.json"    # optional: else the index's own "cameras" entry

or, as ``../shared/data/facecap-session``, a single motion-capture file beside a ``groups.json``
(``groups``, ``rigid_skull_markers``, ``landmarks``, ``neutral_frame``, ``frame_rate``,
``units``); the generic mesh and its landmarks are then given by the caller.

Head motion is removed per frame by the rigid (Kabsch) fit of the skull markers onto the
neutral frame; the residual of that fit is reported per frame. Gaps (C3D residual < 0 or NaN)
up to ``max_gap`` frames are filled by linear interpolation in the head frame (held at the
sequence ends) and reported; longer gaps are refused.

A photo index (``[photos] index``, the layout :func:`conformation.phantom.photos.
write_photo_session` writes) is ``{"cameras": "cameras.json", "frames": [{"frame": n,
"photos": [one path per camera], "label": str}, ...]}``: ``frame`` is the motion-capture frame
the photos were taken at, the cameras (:func:`conformation.appearance.cameras.read_cameras`) are calibrated
in the motion capture's room frame, and paths are relative to the index. Other fields (a
phantom's ``alpha`` and ``truth``) are ground truth for tests and are not read.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomllib

from conformation.matching.matcher import similarity_from_pairs
from conformation.speaker.articulation import DEFAULT_RECIPE, OPTIONAL_DOFS, DofSpec
from conformation.speaker.mocap import Mocap, read_mocap
from runtime.errors import InputError
from runtime.text import read_text

__all__ = [
    "MOCAP_SUFFIXES",
    "Gap",
    "HeadMotion",
    "Photos",
    "Session",
    "SessionError",
    "fill_gaps",
    "load_session",
    "remove_head_motion",
    "read_photos",
    "rigid_fit",
    "session_from_mocap",
]

MOCAP_SUFFIXES = (".c3d", ".trc", ".csv")
DEFAULT_MAX_GAP = 8


class SessionError(InputError):
    """A session that cannot be used as given; the message names the file and the field."""


@dataclass
class Gap:
    """A run of frames where one point was not seen."""

    label: str
    first: int
    last: int
    action: str          # 'interpolated' | 'held' (at the start or end of the capture)

    @property
    def length(self):
        return self.last - self.first + 1


@dataclass
class HeadMotion:
    """Per-frame rigid head pose: ``neutral_frame ~ rotation @ frame + translation``.

    Attributes
    ----------
    rotations : (T, 3, 3) float64
    translations : (T, 3) float64, millimetres
    residual_rms : (T,) float64, millimetres: RMS distance of the skull markers after the fit
    residual_max : float, millimetres, over all frames and skull markers
    """

    rotations: np.ndarray
    translations: np.ndarray
    residual_rms: np.ndarray
    residual_max: float

    def summary(self):
        angles = np.degrees(np.arccos(np.clip((np.trace(self.rotations, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        return {"residual_rms_mm": float(np.sqrt(np.mean(self.residual_rms ** 2))),
                "residual_max_mm": float(self.residual_max),
                "rotation_max_deg": float(angles.max()),
                "translation_max_mm": float(np.linalg.norm(self.translations, axis=1).max())}


@dataclass
class Photos:
    """A session's calibrated photos (appearance, method 3.2).

    Attributes
    ----------
    index : Path, the photo index file
    cameras : list of CalibratedCamera, length C, calibrated in the motion capture's room frame
    frames : (N,) int64, the motion-capture frame of each photo frame (distinct)
    paths : list of N lists of C Path, ``paths[n][c]`` frame n's photo from camera c
    labels : list of N str, the index's label of each frame ('' when none)
    """

    index: Path
    cameras: list
    frames: np.ndarray
    paths: list
    labels: list

    @property
    def n_frames(self):
        return int(len(self.frames))


@dataclass
class Session:
    """A checked session, head motion removed.

    Attributes
    ----------
    root : Path
    speaker : str
    labels : list of str, length N
    points : (T, N, 3) float64, millimetres, in the head frame of the neutral frame, gaps filled
    rate : float or None, frames per second
    groups : dict of str -> list of str (labels)
    skull : list of str, rigid skull markers
    neutral : int, neutral frame index
    frame_labels : dict of int -> str
    landmarks : dict of str -> str, landmark name -> point label
    generic_mesh, generic_landmarks : Path or None
    recipe : list of DofSpec
    head_motion : HeadMotion
    gaps : list of Gap
    source : dict, what was read (files, units) for the package's provenance
    photos : Photos or None
    description : str, the file describing the session (``session.toml``, ``groups.json``),
        named in errors the build finds later
    """

    root: Path
    speaker: str
    labels: list
    points: np.ndarray
    rate: float | None
    groups: dict
    skull: list
    neutral: int
    frame_labels: dict
    landmarks: dict
    generic_mesh: Path | None
    generic_landmarks: Path | None
    recipe: list
    head_motion: HeadMotion
    gaps: list = field(default_factory=list)
    source: dict = field(default_factory=dict)
    photos: Photos | None = None
    description: str = ""

    @property
    def n_frames(self):
        return int(self.points.shape[0])

    def index(self, labels):
        """Column indices of ``labels`` (in the given order)."""
        pos = {s: i for i, s in enumerate(self.labels)}
        return np.array([pos[s] for s in labels], dtype=np.int64)

    @property
    def neutral_points(self):
        """(N, 3) float64, the neutral frame."""
        return self.points[self.neutral]


# ---------------------------------------------------------------------------------- rigid maths


def rigid_fit(src, dst):
    """Least-squares rotation and translation with ``dst ~ R @ src + t`` (Kabsch).

    Parameters
    ----------
    src, dst : (K, 3) float64, K >= 3, not collinear

    Returns
    -------
    R : (3, 3) float64, det +1
    t : (3,) float64
    """
    m = similarity_from_pairs(src, dst, scale=False)
    return m[:3, :3], m[:3, 3]


def remove_head_motion(points, skull_index, neutral):
    """Map every frame onto the neutral frame's head pose by the rigid fit of the skull markers.

    Parameters
    ----------
    points : (T, N, 3) float64, NaN at gaps
    skull_index : (S,) int, S >= 3
    neutral : int

    Returns
    -------
    stabilised : (T, N, 3) float64 (NaN stays NaN)
    HeadMotion

    Raises
    ------
    SessionError
        When a frame has fewer than 3 visible skull markers.
    """
    t_n = points.shape[0]
    ref = points[neutral, skull_index]
    out = np.full_like(points, np.nan)
    rots = np.zeros((t_n, 3, 3))
    trans = np.zeros((t_n, 3))
    rms = np.zeros(t_n)
    worst = 0.0
    for f in range(t_n):
        cur = points[f, skull_index]
        ok = np.isfinite(cur).all(axis=1) & np.isfinite(ref).all(axis=1)
        if ok.sum() < 3:
            raise SessionError(f"frame {f}: expected at least 3 visible skull markers (also visible in "
                               f"the neutral frame {neutral}) to remove head motion, found {int(ok.sum())}")
        r, t = rigid_fit(cur[ok], ref[ok])
        out[f] = points[f] @ r.T + t
        d = np.linalg.norm(out[f, skull_index[ok]] - ref[ok], axis=1)
        rms[f] = float(np.sqrt(np.mean(d ** 2)))
        worst = max(worst, float(d.max()))
        rots[f], trans[f] = r, t
    return out, HeadMotion(rots, trans, rms, worst)


def fill_gaps(points, labels, *, max_gap=DEFAULT_MAX_GAP, where="motion capture"):
    """Fill gaps of at most ``max_gap`` frames in place: linear interpolation inside the
    capture, the nearest seen value at its ends.

    Parameters
    ----------
    points : (T, N, 3) float64, NaN at gaps (modified)
    labels : list of str, length N
    max_gap : int
    where : str, named in errors

    Returns
    -------
    list of Gap

    Raises
    ------
    SessionError
        For a gap longer than ``max_gap`` or a point never seen.
    """
    t_n = points.shape[0]
    gaps = []
    frames = np.arange(t_n)
    for j, label in enumerate(labels):
        missing = ~np.isfinite(points[:, j]).all(axis=1)
        if not missing.any():
            continue
        if missing.all():
            raise SessionError(f"{where}: point {label!r}: expected positions, found a gap in every frame")
        edges = np.diff(np.concatenate([[0], missing.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
        for a, b in zip(starts, stops):
            if b - a + 1 > max_gap:
                raise SessionError(f"{where}: point {label!r}: gap of {b - a + 1} frames ({a}..{b}); "
                                   f"expected at most {max_gap} (max_gap) to interpolate")
            gaps.append(Gap(label, int(a), int(b), "held" if a == 0 or b == t_n - 1 else "interpolated"))
        seen = ~missing
        for c in range(3):
            points[missing, j, c] = np.interp(frames[missing], frames[seen], points[seen, j, c])
    return gaps


# ---------------------------------------------------------------------------------- reading


def _group_labels(spec, labels, where):
    """Labels of a group spec: a list of labels, or {prefix = str | [str]}."""
    if isinstance(spec, dict):
        if set(spec) != {"prefix"}:
            raise SessionError(f"{where}: expected a list of labels or {{prefix = ...}}, found keys {sorted(spec)}")
        prefixes = spec["prefix"] if isinstance(spec["prefix"], list) else [spec["prefix"]]
        out = [s for s in labels if any(s.startswith(str(p)) for p in prefixes)]
        if not out:
            raise SessionError(f"{where}: no point label starts with {prefixes}")
        return out
    if isinstance(spec, list) and all(isinstance(s, str) for s in spec):
        missing = [s for s in spec if s not in set(labels)]
        if missing:
            raise SessionError(f"{where}: labels missing from the motion capture: {missing[:8]}"
                               f"{' ...' if len(missing) > 8 else ''} ({len(missing)} of {len(spec)})")
        return list(spec)
    raise SessionError(f"{where}: expected a list of labels or {{prefix = ...}}, found {type(spec).__name__}")


def _recipe(entries, where):
    out = []
    for i, e in enumerate(entries):
        try:
            out.append(DofSpec(name=str(e["name"]), groups=tuple(e["groups"]), sign=str(e["sign"]),
                               part=str(e.get("part", "all")), coords=str(e.get("coords", "xyz"))))
        except (KeyError, TypeError) as exc:
            raise SessionError(f"{where}[{i}]: expected name, groups and sign ({exc})") from None
        except ValueError as exc:
            raise SessionError(f"{where}[{i}]: {exc}") from None
    return out


def _check_recipe_groups(recipe, groups, skull, where):
    """Every DOF of the recipe (but the optional ones) must find model points in its groups.

    A misnamed group (``mandible`` for ``jaw``) would otherwise surface only after head motion
    and gap filling, inside the guided PCA.
    """
    skull = set(skull)
    for spec in recipe:
        if spec.name in OPTIONAL_DOFS:
            continue
        named = [g for g in spec.groups if g in groups]
        if any(s not in skull for g in named for s in groups[g]):
            continue
        found = (f"only skull markers in {named}" if named else
                 f"no such group; the session's groups are {sorted(groups)}")
        raise SessionError(f"{where}: groups: DOF {spec.name!r} expected points (not skull markers) in "
                           f"groups {list(spec.groups)}, found {found}")


def session_from_mocap(mocap: Mocap, *, root, speaker, groups, skull, neutral, landmarks=None,
                       frame_labels=None, generic_mesh=None, generic_landmarks=None, recipe=None,
                       max_gap=DEFAULT_MAX_GAP, where=None):
    """Check a session's description against its motion capture, remove head motion and fill gaps.

    Parameters
    ----------
    mocap : Mocap
    root : Path
    speaker : str
    groups : dict of str -> list of labels or {prefix = ...}
    skull : str or list of str, a group name or the rigid skull markers' labels
    neutral : int
    landmarks : dict of str -> str, optional (landmark name -> point label)
    frame_labels : dict of int -> str, optional
    generic_mesh, generic_landmarks : Path, optional
    recipe : list of DofSpec, optional (default :data:`conformation.speaker.articulation.DEFAULT_RECIPE`)
    max_gap : int
    where : str, the description's file, named in errors

    Returns
    -------
    Session
    """
    where = where or str(root)
    labels = mocap.labels
    grp = {str(name): _group_labels(spec, labels, f"{where}: groups.{name}") for name, spec in groups.items()}
    if isinstance(skull, str):
        if skull not in grp:
            raise SessionError(f"{where}: skull markers: expected a group name among {sorted(grp)}, found {skull!r}")
        skull_labels = grp[skull]
    else:
        skull_labels = _group_labels(list(skull), labels, f"{where}: skull markers")
    if len(skull_labels) < 3:
        raise SessionError(f"{where}: skull markers: expected at least 3, found {len(skull_labels)}")
    grp.setdefault("skull", list(skull_labels))
    if isinstance(neutral, bool) or not isinstance(neutral, (int, np.integer)) or not 0 <= neutral < mocap.n_frames:
        raise SessionError(f"{where}: neutral_frame: expected a frame index in [0, {mocap.n_frames}), found {neutral!r}")
    lm = {str(k): str(v) for k, v in (landmarks or {}).items()}
    absent = {k: v for k, v in lm.items() if v not in set(labels)}
    if absent:
        raise SessionError(f"{where}: landmarks name points absent from the motion capture: {absent}")
    fl = {}
    for k, v in (frame_labels or {}).items():
        try:
            f = int(k)
        except ValueError:
            raise SessionError(f"{where}: frame_labels: expected frame indices, found {k!r}") from None
        if not 0 <= f < mocap.n_frames:
            raise SessionError(f"{where}: frame_labels: frame {f} outside [0, {mocap.n_frames})")
        fl[f] = str(v)
    recipe = list(recipe) if recipe is not None else list(DEFAULT_RECIPE)
    _check_recipe_groups(recipe, grp, skull_labels, where)

    skull_index = np.array([labels.index(s) for s in skull_labels])
    stabilised, head = remove_head_motion(mocap.points, skull_index, int(neutral))
    gaps = fill_gaps(stabilised, labels, max_gap=max_gap, where=mocap.source)
    return Session(
        root=Path(root), speaker=str(speaker), labels=list(labels), points=stabilised, rate=mocap.rate,
        groups=grp, skull=list(skull_labels), neutral=int(neutral), frame_labels=fl, landmarks=lm,
        generic_mesh=None if generic_mesh is None else Path(generic_mesh),
        generic_landmarks=None if generic_landmarks is None else Path(generic_landmarks),
        recipe=recipe, head_motion=head, gaps=gaps, description=where,
        source={"mocap": mocap.source, "mocap_units": mocap.units, "frames": mocap.n_frames,
                "points": len(labels), "rate": mocap.rate, "max_gap": int(max_gap)},
    )


def _read_json(path):
    """A JSON file's document; invalid JSON is a SessionError naming the file."""
    try:
        return json.loads(read_text(path, lambda where, message: SessionError(f"{where}: {message}")))
    except json.JSONDecodeError as exc:
        raise SessionError(f"{path}: not valid JSON ({exc})") from None


def read_photos(index_path, n_frames, *, cameras=None, where=None):
    """Read and check a photo index (see the module docstring).

    Parameters
    ----------
    index_path : str or Path
    n_frames : int, frames of the motion capture (photo frames must lie in [0, n_frames))
    cameras : str or Path, optional, the camera file (default: the index's ``cameras``)
    where : str, the session file naming the index, for errors

    Returns
    -------
    Photos

    Raises
    ------
    SessionError
        Naming the file and the field at fault (a camera file's own errors included).
    """
    from conformation.appearance.cameras import CameraFormatError, read_cameras

    index_path = Path(index_path)
    named = f"{where}: [photos] index: " if where else ""
    if not index_path.is_file():
        raise SessionError(f"{named}{index_path}: expected a photo index (JSON), found no such file")
    doc = _read_json(index_path)
    if not isinstance(doc, dict) or not isinstance(doc.get("frames"), list) or not doc["frames"]:
        raise SessionError(f"{index_path}: frames: expected a non-empty list of photo frames, found "
                           f"{type(doc.get('frames') if isinstance(doc, dict) else doc).__name__}")
    folder = index_path.parent
    if cameras is None:
        if not isinstance(doc.get("cameras"), str):
            raise SessionError(f"{index_path}: cameras: expected the camera file's name, found {doc.get('cameras')!r}")
        cameras = folder / doc["cameras"]
    cameras = Path(cameras)
    if not cameras.is_file():
        raise SessionError(f"{index_path}: cameras: expected a camera file, found no such file {cameras}")
    try:
        rig = read_cameras(cameras)
    except CameraFormatError as exc:
        raise SessionError(str(exc)) from None
    if not rig:
        raise SessionError(f"{cameras}: cameras: expected at least one camera, found none")
    frames, paths, labels = [], [], []
    for i, entry in enumerate(doc["frames"]):
        at = f"{index_path}: frames[{i}]"
        if not isinstance(entry, dict):
            raise SessionError(f"{at}: expected an object, found {type(entry).__name__}")
        f = entry.get("frame")
        if isinstance(f, bool) or not isinstance(f, int) or not 0 <= f < n_frames:
            raise SessionError(f"{at}: frame: expected a motion-capture frame in [0, {n_frames}), found {f!r}")
        if f in frames:
            raise SessionError(f"{at}: frame: expected distinct frames, found {f} twice")
        shots = entry.get("photos")
        if not isinstance(shots, list) or len(shots) != len(rig) or not all(isinstance(p, str) for p in shots):
            raise SessionError(f"{at}: photos: expected {len(rig)} paths (one per camera of {cameras.name}), "
                               f"found {shots!r}"[:300])
        missing = [p for p in shots if not (folder / p).is_file()]
        if missing:
            raise SessionError(f"{at}: photos: no such file {missing}")
        label = entry.get("label", "")
        if not isinstance(label, str):
            raise SessionError(f"{at}: label: expected a string, found {label!r}")
        frames.append(f)
        paths.append([folder / p for p in shots])
        labels.append(label)
    return Photos(index=index_path, cameras=rig, frames=np.asarray(frames, dtype=np.int64), paths=paths,
                  labels=labels)


def _single_mocap(root):
    files = sorted(p for p in root.iterdir() if p.suffix.lower() in MOCAP_SUFFIXES)
    if len(files) != 1:
        raise SessionError(f"{root}: expected session.toml, or exactly one motion-capture file "
                           f"({', '.join(MOCAP_SUFFIXES)}) beside groups.json, found {[p.name for p in files]}")
    return files[0]


def load_session(path, *, generic=None, landmarks=None, max_gap=None):
    """Read and check a session folder (``session.toml``, or markers + ``groups.json``).

    Parameters
    ----------
    path : str or Path, the folder
    generic, landmarks : str or Path, optional
        The generic mesh and its landmark file; override ``session.toml`` and are required for
        a ``groups.json`` folder.
    max_gap : int, optional
        Overrides the session's ``max_gap``.

    Returns
    -------
    Session
    """
    root = Path(path)
    if not root.is_dir():
        raise SessionError(f"{root}: expected a session folder")
    toml_path = root / "session.toml"
    if toml_path.is_file():
        try:
            doc = tomllib.loads(read_text(toml_path, lambda where, message: SessionError(f"{where}: {message}")))
        except tomllib.TOMLDecodeError as exc:
            raise SessionError(f"{toml_path}: not valid TOML ({exc})") from None
        mocap_doc = doc.get("mocap")
        if not isinstance(mocap_doc, dict) or "file" not in mocap_doc:
            raise SessionError(f"{toml_path}: [mocap] file: expected the motion-capture file name, found none")
        mocap = read_mocap(root / mocap_doc["file"], units=doc.get("units", "mm"))
        skull = doc.get("skull", {}).get("markers", "skull")
        gen = doc.get("generic", {})
        gmesh = Path(generic) if generic else (root / gen["mesh"] if "mesh" in gen else None)
        glm = Path(landmarks) if landmarks else (root / gen["landmarks"] if "landmarks" in gen else None)
        recipe = _recipe(doc["recipe"], f"{toml_path}: recipe") if "recipe" in doc else None
        photos_doc = doc.get("photos")
        photos = None
        if photos_doc is not None:
            if not isinstance(photos_doc, dict) or not isinstance(photos_doc.get("index"), str):
                raise SessionError(f"{toml_path}: [photos] index: expected the photo index file name, found "
                                   f"{photos_doc!r}"[:300])
            cams = photos_doc.get("cameras")
            if cams is not None and not isinstance(cams, str):
                raise SessionError(f"{toml_path}: [photos] cameras: expected a file name, found {cams!r}")
            photos = read_photos(root / photos_doc["index"], mocap.n_frames,
                                 cameras=None if cams is None else root / cams, where=str(toml_path))
        session = session_from_mocap(
            mocap, root=root, speaker=doc.get("speaker", root.name), groups=doc.get("groups", {}), skull=skull,
            neutral=mocap_doc.get("neutral_frame", 0), landmarks=doc.get("landmarks"),
            frame_labels=doc.get("frame_labels"), generic_mesh=gmesh, generic_landmarks=glm, recipe=recipe,
            max_gap=int(max_gap if max_gap is not None else mocap_doc.get("max_gap", DEFAULT_MAX_GAP)),
            where=str(toml_path))
        session.photos = photos
        if photos is not None:
            session.source["photos"] = {"index": str(photos.index), "frames": photos.n_frames,
                                        "cameras": [c.name for c in photos.cameras]}
        return session
    groups_path = root / "groups.json"
    if not groups_path.is_file():
        raise SessionError(f"{root}: expected session.toml or groups.json, found neither")
    doc = _read_json(groups_path)
    for key in ("groups", "rigid_skull_markers"):
        if key not in doc:
            raise SessionError(f"{groups_path}: {key}: expected a field, found none")
    mocap = read_mocap(_single_mocap(root), units=doc.get("units", "mm"))
    if mocap.rate is None and "frame_rate" in doc:
        mocap.rate = float(doc["frame_rate"])
    return session_from_mocap(
        mocap, root=root, speaker=root.name, groups=doc["groups"], skull=list(doc["rigid_skull_markers"]),
        neutral=int(doc.get("neutral_frame", 0)), landmarks=doc.get("landmarks"),
        frame_labels=doc.get("frame_labels"), generic_mesh=generic, generic_landmarks=landmarks,
        max_gap=int(max_gap if max_gap is not None else DEFAULT_MAX_GAP), where=str(groups_path))
