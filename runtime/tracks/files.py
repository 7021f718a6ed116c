"""Track files: CSV and JSON, read and written (the formats are described in :mod:`runtime.tracks`).

Every problem in a file raises :class:`TrackFormatError`, whose message names the file, the line
(CSV) or JSON path, the column, what was expected and what was found.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from runtime.atomic import atomic_path
from runtime.errors import InputError
from runtime.parameters import PARAMETER_NAMES, known_names
from runtime.text import read_text
from runtime.tracks.timeline import Track

__all__ = ["TRACK_SUFFIXES", "TrackFormatError", "read_csv_track", "read_json_track", "read_track", "write_track"]

TRACK_SUFFIXES = (".csv", ".json")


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
                    "expected a header whose first column is 'time' (a track: time,<parameter names...>) or "
                    "'Timecode,BlendShapeCount,EyeBlinkLeft,...' (a Live Link Face take), found "
                    f"{','.join(header)[:60]!r}",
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
    except RecursionError:
        # A track is three levels deep (object, frames, frame); the parser recurses per level,
        # so arrays nested thousands deep exhaust the interpreter's stack: a format error.
        raise TrackFormatError(
            path, "expected a JSON object of lists of numbers (3 levels deep), found values nested too "
            "deeply to read"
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


