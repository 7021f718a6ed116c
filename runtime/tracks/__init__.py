"""Parameter tracks: read, write, resample and clamp articulation (and head-pose) animation.

A track is a sequence of samples ``(t_i, alpha_i)``: times in seconds, strictly increasing and
non-negative, and one value per articulation parameter in the package's SD units
(docs/ARCHITECTURE.md, "Conventions"), so one track plays on every package. Playback starts at t = 0; before the first
sample and after the last one the nearest sample's value holds.

Channels
--------
A track's columns are articulation parameters and, optionally, the head-pose channels of
:data:`runtime.parameters.HEAD_CHANNELS`: ``head_pitch``, ``head_yaw``, ``head_roll`` in degrees
(positive: head down, turned toward the subject's left, tilted toward the subject's right, as
MPEG-4's FAPs 48-50) and ``head_x``, ``head_y``, ``head_z`` in millimetres (the package's axes).
They move the whole head rigidly; a track without them keeps the head still.

Speakers differ in their parameters (a session without throat markers gives no ``larynx``).
:func:`map_to_package` puts a track on a package: its parameters in the package's order, a
parameter the track lacks at 0 (the speaker's mean), a standard one the speaker lacks left out
with one :class:`runtime.parameters.ParameterWarning` line (``larynx: not a parameter of speaker
'facecap-session'; ignored``), or refused with ``strict=True``. A name no speaker has (a typo)
is always an error. :func:`read_any_track` reads any supported file and maps it.

File formats
------------
CSV (``.csv``)
    A header ``time,<channel names...>`` followed by one row per sample::

        time,jaw_open,lip_open
        0.00,0.0,0.0
        0.04,0.5,0.8

    ``time`` must be the first column. Parameters absent from the header are 0; a column that
    no speaker has is an error. Blank lines and lines whose first field starts with ``#`` are
    skipped. Fields are parsed with :func:`float` (surrounding spaces allowed).

JSON (``.json``), one object in one of two variants::

    {"fps": 25, "parameters": ["jaw_open", ...], "frames": [[0.0, ...], ...]}
    {"times": [0.0, 0.04, ...], "parameters": ["jaw_open", ...], "frames": [[0.0, ...], ...]}

    With ``fps``, frame ``i`` is at ``start + i / fps`` (``start`` optional, default 0).
    With ``times``, ``times[i]`` is the time of ``frames[i]``. Exactly one of ``fps`` and
    ``times`` must be present. Each frame lists one number per entry of ``parameters``.
    Absent parameters are 0, unknown ones an error, as for CSV.

Every problem in a file (NaN or infinity, a non-increasing or negative time, a row of the
wrong length, a field that is not a number, an unknown or repeated column) raises
:class:`TrackFormatError`, whose message names the file, the line (CSV) or JSON path, the
column, what was expected and what was found.

Only numpy and the standard library are used here (the runtime's layering rule).
"""

from __future__ import annotations

import csv
import io
import json
import math
import warnings
from pathlib import Path

import numpy as np

from runtime.atomic import atomic_path
from runtime.camera import articulation_bounds, pose_matrix
from runtime.errors import InputError
from runtime.parameters import (
    HEAD_CHANNELS,
    HEAD_RANGES,
    PARAMETER_NAMES,
    ParameterWarning,
    ignored_note,
    known_names,
    sort_names,
)
from runtime.text import read_text
from runtime.tracks.timeline import (
    RESAMPLE_METHODS,
    ClampWarning,
    Track,
    clamp,
    frame_times,
    resample,
)

__all__ = [
    "HEAD_CHANNELS",
    "PHONEME_SUFFIXES",
    "RESAMPLE_METHODS",
    "TRACK_SUFFIXES",
    "ClampWarning",
    "Track",
    "TrackFormatError",
    "clamp",
    "frame_times",
    "head_pose_centre",
    "head_pose_channels",
    "head_pose_matrices",
    "map_to_package",
    "clamp_to_package",
    "HEAD_RANGES",
    "read_any_track",
    "read_csv_track",
    "read_json_track",
    "read_track",
    "resample",
    "split_head_pose",
    "write_track",
]

TRACK_SUFFIXES = (".csv", ".json")
PHONEME_SUFFIXES = (".txt", ".tsv", ".lab")
FAP_SUFFIX = ".fap"


class TrackFormatError(InputError):
    """A track file is malformed; the message says where and what.

    Attributes
    ----------
    path : str
        The file.
    line : int or None
        1-based line number (CSV), or None.
    column : str or None
        Column name or JSON path of the offending field, or None.
    """

    def __init__(self, path, message, *, line=None, column=None):
        self.path = str(path)
        self.line = line
        self.column = column
        where = self.path
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column {column!r}"
        super().__init__(f"{where}: {message}")


# --------------------------------------------------------------------------------------------
# Reading


def read_track(path, *, parameters=None):
    """Read a track from CSV or JSON, chosen by the file extension.

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.json`` file (format in the module docstring).
    parameters : sequence of str, optional
        A speaker's parameter names: the first columns of the result, in this order, 0 where
        the file lacks them; default :data:`runtime.package.PARAMETER_NAMES`. They extend the
        names a file may use (:func:`runtime.parameters.known_names`).

    Returns
    -------
    Track
        ``track.parameters`` is ``tuple(parameters)`` followed by the file's other channels
        (standard parameters not in ``parameters``, head-pose channels), in file order; use
        :func:`map_to_package` to put it on a package.

    Raises
    ------
    TrackFormatError
        Malformed content, a column no speaker has, or an unsupported extension.
    OSError
        The file cannot be read.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        return read_csv_track(path, parameters=parameters)
    if suffix == ".json":
        return read_json_track(path, parameters=parameters)
    raise TrackFormatError(path, f"unsupported track extension: expected .csv or .json, found {suffix!r}")


def _known(parameters):
    names = tuple(PARAMETER_NAMES if parameters is None else parameters)
    if len(set(names)) != len(names):
        raise ValueError(f"parameter names must be distinct, got {names}")
    return names


def _columns(path, header, names, *, line=None, where=None):
    """The result's columns and each header name's index in them; unknown or repeated -> error.

    The columns are ``names`` followed by the header's other known names, in header order.
    """
    known = known_names(names)
    columns = list(names)
    index = []
    for j, name in enumerate(header):
        column = name if where is None else f"{where}[{j}]"
        if name not in known:
            raise TrackFormatError(
                path,
                f"unknown parameter {name!r}: expected one of {', '.join(known)}",
                line=line,
                column=column,
            )
        if name not in columns:
            columns.append(name)
        if columns.index(name) in index:
            raise TrackFormatError(path, f"parameter {name!r} appears twice", line=line, column=column)
        index.append(columns.index(name))
    return tuple(columns), index


def _check_times(path, times, lines, columns):
    """Times must be >= 0 and strictly increasing; lines/columns locate each entry."""
    for i, t in enumerate(times):
        if i == 0 and t < 0:
            raise TrackFormatError(
                path, f"expected a time >= 0, found {t!r}", line=lines[i], column=columns[i]
            )
        if i > 0 and not t > times[i - 1]:
            raise TrackFormatError(
                path,
                f"time must increase: expected > {times[i - 1]!r} (the previous sample), found {t!r}",
                line=lines[i],
                column=columns[i],
            )


def _read_text(path, newline=None):
    """The file's text; bytes that are not UTF-8 are a :class:`TrackFormatError`."""
    return read_text(path, TrackFormatError, newline=newline)


def _csv_rows(path, reader):
    """The reader's rows; a line the csv module cannot parse is a :class:`TrackFormatError`."""
    try:
        yield from reader
    except csv.Error as exc:
        raise TrackFormatError(path, f"unreadable CSV ({exc})", line=reader.line_num) from None


def read_csv_track(path, *, parameters=None):
    """Read a CSV track (``time,<parameter names...>``). See :func:`read_track`."""
    names = _known(parameters)
    text = _read_text(path, newline="")
    reader = csv.reader(io.StringIO(text))
    header = None
    header_line = None
    columns, index = names, []
    times, rows, lines = [], [], []
    for fields in _csv_rows(path, reader):
        line = reader.line_num
        if not fields or all(not x.strip() for x in fields) or fields[0].lstrip().startswith("#"):
            continue
        fields = [x.strip() for x in fields]
        if header is None:
            header, header_line = fields, line
            if header[0] != "time":
                raise TrackFormatError(
                    path,
                    f"expected the header's first column to be 'time', found {header[0]!r}",
                    line=line,
                    column=header[0],
                )
            columns, index = _columns(path, header[1:], names, line=line)
            continue
        if len(fields) != len(header):
            raise TrackFormatError(
                path, f"expected {len(header)} fields (as in the header), found {len(fields)}", line=line
            )
        row = []
        for name, field in zip(header, fields):
            try:
                value = float(field)
            except ValueError:
                raise TrackFormatError(
                    path, f"expected a number, found {field!r}", line=line, column=name
                ) from None
            if not math.isfinite(value):
                raise TrackFormatError(
                    path, f"expected a finite number, found {field!r}", line=line, column=name
                )
            row.append(value)
        times.append(row[0])
        rows.append(row[1:])
        lines.append(line)
    if header is None:
        raise TrackFormatError(path, "expected a header 'time,<parameter names...>', found an empty file")
    if not times:
        raise TrackFormatError(
            path, "expected at least one sample row after the header, found none", line=header_line
        )
    _check_times(path, times, lines, ["time"] * len(times))
    values = np.zeros((len(times), len(columns)))
    if index:
        values[:, index] = np.asarray(rows, dtype=np.float64)
    return Track(np.asarray(times), values, columns)


def _is_number(x):
    # bool is an int subclass in Python: true/false in a track is a mistake, not 1/0.
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def read_json_track(path, *, parameters=None):
    """Read a JSON track (``fps`` or ``times`` variant). See :func:`read_track`."""
    names = _known(parameters)
    text = _read_text(path)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TrackFormatError(
            path, f"invalid JSON: {exc.msg} (column {exc.colno})", line=exc.lineno
        ) from None
    if not isinstance(doc, dict):
        raise TrackFormatError(path, f"expected a JSON object, found {type(doc).__name__}")
    for key in doc:
        if key not in ("fps", "start", "times", "parameters", "frames"):
            raise TrackFormatError(
                path, "unknown key: expected fps, start, times, parameters, frames", column=key
            )
    header = doc.get("parameters")
    if not isinstance(header, list) or not all(isinstance(p, str) for p in header):
        raise TrackFormatError(
            path, f"expected a list of parameter names, found {header!r}", column="parameters"
        )
    columns, index = _columns(path, header, names, where="parameters")
    frames = doc.get("frames")
    if not isinstance(frames, list) or not frames:
        raise TrackFormatError(path, "expected a non-empty list of frames", column="frames")
    for i, frame in enumerate(frames):
        if not isinstance(frame, list) or len(frame) != len(header):
            found = f"{len(frame)} values" if isinstance(frame, list) else type(frame).__name__
            raise TrackFormatError(
                path,
                f"expected a list of {len(header)} numbers (one per parameter), found {found}",
                column=f"frames[{i}]",
            )
        for j, x in enumerate(frame):
            if not _is_number(x) or not math.isfinite(x):
                raise TrackFormatError(
                    path,
                    f"expected a finite number for {header[j]!r}, found {x!r}",
                    column=f"frames[{i}][{j}]",
                )

    if ("fps" in doc) == ("times" in doc):
        raise TrackFormatError(path, "expected exactly one of 'fps' and 'times'", column="fps/times")
    if "fps" in doc:
        fps, start = doc["fps"], doc.get("start", 0.0)
        if not _is_number(fps) or not math.isfinite(fps) or fps <= 0:
            raise TrackFormatError(path, f"expected a positive number, found {fps!r}", column="fps")
        if not _is_number(start) or not math.isfinite(start) or start < 0:
            raise TrackFormatError(path, f"expected a number >= 0, found {start!r}", column="start")
        times = start + np.arange(len(frames)) / float(fps)
        # A start so large that frames round to one time (1e17 + 1/25) is no track either.
        _check_times(path, times.tolist(), [None] * len(times), [f"frames[{i}] (start + i / fps)"
                                                                 for i in range(len(times))])
    else:
        if "start" in doc:
            raise TrackFormatError(path, "'start' goes with 'fps', not with 'times'", column="start")
        times = doc["times"]
        if not isinstance(times, list) or len(times) != len(frames):
            found = f"{len(times)} entries" if isinstance(times, list) else type(times).__name__
            raise TrackFormatError(
                path, f"expected a list of {len(frames)} times (one per frame), found {found}", column="times"
            )
        for i, t in enumerate(times):
            if not _is_number(t) or not math.isfinite(t):
                raise TrackFormatError(path, f"expected a finite number, found {t!r}", column=f"times[{i}]")
        _check_times(
            path, [float(t) for t in times], [None] * len(times), [f"times[{i}]" for i in range(len(times))]
        )
    values = np.zeros((len(frames), len(columns)))
    if index:
        values[:, index] = np.asarray(frames, dtype=np.float64)
    return Track(np.asarray(times, dtype=np.float64), values, columns)


# --------------------------------------------------------------------------------------------
# Tracks on packages


def map_to_package(track, package, *, strict=False, where=""):
    """Put a track on a package's parameters (the documented way to play any track anywhere).

    Parameters
    ----------
    track : Track
        Any channels: articulation parameters, head-pose channels.
    package : ConformationPackage
        Its ``parameter_names`` and ``speaker`` are used.
    strict : bool
        False (default): a standard parameter the speaker lacks is left out, with one
        :class:`runtime.parameters.ParameterWarning` naming it. True: refused. A channel
        that is 0 throughout is left out silently in both cases (it changes nothing).
    where : str
        Where the track comes from (its file), for error messages.

    Returns
    -------
    Track
        Columns ``package.parameter_names`` (0 where the track lacks one), then the track's
        head-pose channels in :data:`HEAD_CHANNELS` order.

    Raises
    ------
    runtime.parameters.ParameterError
        A channel no speaker has, or (``strict``) one this speaker lacks.
    """
    names = tuple(package.parameter_names)
    # A channel that is 0 throughout holds the mean wherever it goes: leaving it out loses
    # nothing, so it is neither reported nor refused (read_track fills absent standard
    # parameters with such columns).
    moving = [n for n in track.parameters if n in names or np.any(track.column(n) != 0)]
    used, ignored = sort_names(moving, names, speaker=package.speaker, strict=strict, where=str(where))
    sort_names(track.parameters, names)  # a name no speaker has is an error even when it is 0
    if ignored:
        warnings.warn(ignored_note(ignored, package.speaker), ParameterWarning, stacklevel=2)
    head = tuple(h for h in HEAD_CHANNELS if h in used)
    columns = names + head
    values = np.zeros((track.n_samples, len(columns)))
    for k, name in enumerate(columns):
        if name in track.parameters:
            values[:, k] = track.column(name)
    return Track(track.times, values, columns)


def clamp_to_package(track, package, *, warn=True):
    """A track's values within the package's parameter ranges (and head channels within
    :data:`HEAD_RANGES`), with one :class:`ClampWarning` counting what moved.

    Parameters
    ----------
    track : Track, with channels the package has or head-pose channels (as from
        :func:`map_to_package`)
    package : ConformationPackage
    warn : bool

    Returns
    -------
    Track, and the number of values clamped
    """
    ranges = {p.name: (p.min, p.max) for p in package.parameters}
    ranges.update(HEAD_RANGES)
    lo = [ranges[name][0] for name in track.parameters]
    hi = [ranges[name][1] for name in track.parameters]
    return clamp(track, lo, hi, warn=warn)


def split_head_pose(track):
    """Separate the head-pose channels from the articulation parameters.

    Parameters
    ----------
    track : Track

    Returns
    -------
    articulation : Track
        The columns that are not head-pose channels, in their order.
    pose : (N, 6) float64 array or None
        ``head_pitch, head_yaw, head_roll`` (degrees) and ``head_x, head_y, head_z`` (mm) per
        sample, 0 for the channels the track lacks; None when it has none of them.
    """
    keep = [k for k, name in enumerate(track.parameters) if name not in HEAD_CHANNELS]
    articulation = Track(track.times, track.values[:, keep], tuple(track.parameters[k] for k in keep))
    if len(keep) == len(track.parameters):
        return articulation, None
    pose = np.zeros((track.n_samples, len(HEAD_CHANNELS)))
    for j, name in enumerate(HEAD_CHANNELS):
        if name in track.parameters:
            pose[:, j] = track.column(name)
    return articulation, pose


def head_pose_centre(package):
    """The point the head pose turns about: the centre of the package's articulation bounds.

    The renderer poses the head about it (``Renderer.pose_centre``) and glTF export places its
    head node there, so head-pose channels mean the same motion wherever they play.

    Returns
    -------
    (3,) float64, mm
    """
    lo, hi = articulation_bounds(package.mean, package.basis)
    return 0.5 * (np.asarray(lo, dtype=np.float64) + np.asarray(hi, dtype=np.float64))


def head_pose_matrices(pose, centre):
    """The renderer's head poses of head-pose channel values.

    Parameters
    ----------
    pose : (N, 6) float array
        :data:`HEAD_CHANNELS` per sample (:func:`split_head_pose`).
    centre : (3,) float array, mm
        :func:`head_pose_centre`.

    Returns
    -------
    (N, 4, 4) float64
        :func:`runtime.camera.pose_matrix` of each row.
    """
    return np.stack([pose_matrix(*row, centre=centre) for row in np.asarray(pose, dtype=np.float64)])


def head_pose_channels(rotations, translations, centre):
    """Head-pose channel values of rigid motions ``p -> R p + t`` of the package.

    The inverse of the head pose: with ``R = Rz(roll) Ry(yaw) Rx(pitch)`` turning about
    ``centre`` and then moving by ``(head_x, head_y, head_z)``, ``R p + t = R (p - c) + c + d``
    gives ``d = t + R c - c``.

    Parameters
    ----------
    rotations : (N, 3, 3) float array
        Proper rotations.
    translations : (N, 3) float array, mm
    centre : (3,) float array, mm
        :func:`head_pose_centre` of the package the channels will play on.

    Returns
    -------
    (N, 6) float64
        ``head_pitch, head_yaw, head_roll`` (degrees, yaw in [-90, 90]) and ``head_x, head_y,
        head_z`` (mm), the columns of :data:`HEAD_CHANNELS`.
    """
    r = np.asarray(rotations, dtype=np.float64)
    t = np.asarray(translations, dtype=np.float64)
    c = np.asarray(centre, dtype=np.float64)
    # R = Rz Ry Rx: R[2, 0] = -sin(yaw), R[2, 1:] = cos(yaw) (sin, cos)(pitch),
    # R[:2, 0] = cos(yaw) (cos, sin)(roll).
    yaw = np.arcsin(np.clip(-r[:, 2, 0], -1.0, 1.0))
    pitch = np.arctan2(r[:, 2, 1], r[:, 2, 2])
    roll = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    offset = t + r @ c - c
    return np.concatenate([np.degrees(np.stack([pitch, yaw, roll], axis=1)), offset], axis=1)


def read_any_track(path, *, package=None, fps=25.0, strict=False, max_frames=None):
    """A track from any supported file: CSV/JSON track, MPEG-4 ``.fap`` stream, phoneme timings.

    Parameters
    ----------
    path : str or Path
        ``.csv``, ``.json``, ``.fap``, or a phoneme timing file (``.txt``, ``.tsv``, ``.lab``).
    package : ConformationPackage, optional
        Required for ``.fap`` (FAPs are feature-point displacements of a face: the package needs
        FDP points and FAPUs). With a package the result is on its parameters
        (:func:`map_to_package`), and a phoneme track uses its viseme frames.
    fps : float
        Frame rate of a phoneme track.
    max_frames : int, optional
        Refuse phoneme timings that would make more frames (default
        :data:`runtime.limits.MAX_FRAMES`).
    strict : bool
        Refuse track channels the package lacks instead of leaving them out with a warning.

    Returns
    -------
    Track

    Raises
    ------
    TrackFormatError
        An unsupported extension, a ``.fap`` without a package, or malformed content (the
        format's own error: ``FapFormatError``, ``PhonemeFormatError``).
    """
    # Imported here: the lip-sync and MPEG-4 readers build on runtime.tracks.timeline.
    from runtime.lipsync import phonemes
    from runtime.mpeg4 import basis as mpeg4

    suffix = Path(path).suffix.lower()
    names = None if package is None else package.parameter_names
    if suffix in TRACK_SUFFIXES:
        track = read_track(path, parameters=names)
    elif suffix == FAP_SUFFIX:
        if package is None:
            raise TrackFormatError(path, "a .fap stream becomes a track through a package (FAPs are "
                                   "displacements of its feature points): give a package")
        track = mpeg4.faps_to_track(mpeg4.read_fap(path), package)
    elif suffix in PHONEME_SUFFIXES:
        track = phonemes.phoneme_track(path, fps=fps, package=package, max_frames=max_frames)
    else:
        raise TrackFormatError(path, f"unsupported input {suffix!r}: expected .csv, .json, .fap or a phoneme "
                               f"file ({', '.join(PHONEME_SUFFIXES)})")
    return track if package is None else map_to_package(track, package, strict=strict, where=path)


# --------------------------------------------------------------------------------------------
# Writing


def write_track(track, path):
    """Write a track as CSV or JSON (by extension), atomically.

    Floats are written with ``repr`` (shortest round-trip form), so reading the file back gives
    the same float64 values. JSON uses the ``times`` variant.

    Parameters
    ----------
    track : Track
    path : str or Path
        ``.csv`` or ``.json``; written to a temporary file in the same folder, then renamed.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(("time",) + track.parameters)
        for t, row in zip(track.times.tolist(), track.values.tolist()):
            writer.writerow([repr(t)] + [repr(v) for v in row])
        text = buf.getvalue()
    elif suffix == ".json":
        doc = {
            "times": track.times.tolist(),
            "parameters": list(track.parameters),
            "frames": track.values.tolist(),
        }
        text = json.dumps(doc, allow_nan=False) + "\n"
    else:
        raise ValueError(f"{path}: unsupported track extension: expected .csv or .json, found {suffix!r}")
    with atomic_path(path, suffix=".tmp") as tmp:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            f.write(text)


