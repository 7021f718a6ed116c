"""Motion-capture readers and the C3D writer: labelled 3D points per frame, in millimetres.

Formats
-------
C3D
    The mocap industry's binary format, read by the strict reader of
    :mod:`conformation.speaker.c3d` and written through ``ezc3d``. A point whose
    residual is negative (the C3D convention for "not seen") or whose coordinates are NaN is a
    gap. ``POINT:UNITS`` gives the units, ``POINT:RATE`` the frame rate.
TRC
    Motion Analysis' tab-separated text: ``PathFileType`` line, a header naming
    ``DataRate ... NumFrames NumMarkers Units``, its values, then ``Frame# Time label ...`` and
    ``X1 Y1 Z1 ...`` lines, then one row per frame. Empty cells are gaps.
CSV
    A header ``time,<label>.x,<label>.y,<label>.z,...`` (time in seconds), one row per frame;
    empty cells or ``nan`` are gaps. The units are the session's (``session.toml: units``).

Every reader returns a :class:`Mocap` with points in millimetres (converted from the file's
units, which are recorded) and NaN at the gaps.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.atomic import atomic_path
from runtime.errors import InputError
from runtime.text import read_text

__all__ = [
    "UNIT_SCALES",
    "Mocap",
    "MocapFormatError",
    "read_c3d",
    "read_csv",
    "read_mocap",
    "read_trc",
    "write_c3d",
]

#: Millimetres per unit of each accepted unit name.
UNIT_SCALES = {"mm": 1.0, "millimeters": 1.0, "millimetres": 1.0, "cm": 10.0, "m": 1000.0,
               "meters": 1000.0, "metres": 1000.0}


class MocapFormatError(InputError):
    """A motion-capture file that cannot be read as its format: names file and field."""


@dataclass
class Mocap:
    """Labelled points per frame.

    Attributes
    ----------
    labels : list of str, length N, distinct
    points : (T, N, 3) float64, millimetres; NaN where the point was not seen
    rate : float or None, frames per second
    units : str, the file's own units (points are converted to mm)
    source : str, the file read
    """

    labels: list
    points: np.ndarray
    rate: float | None
    units: str
    source: str

    @property
    def n_frames(self):
        return int(self.points.shape[0])


def _scale(path, units):
    key = str(units).strip().lower()
    if key not in UNIT_SCALES:
        raise MocapFormatError(f"{path}: units: expected one of {sorted(UNIT_SCALES)}, found {units!r}")
    return UNIT_SCALES[key]


def _check_labels(path, labels):
    labels = [str(s).strip() for s in labels]
    seen = set()
    for s in labels:
        if not s:
            raise MocapFormatError(f"{path}: point labels: expected non-empty names, found an empty label")
        if s in seen:
            raise MocapFormatError(f"{path}: point labels: expected distinct names, found {s!r} twice")
        seen.add(s)
    return labels


def read_mocap(path, *, units=None):
    """Read a C3D, TRC or CSV file (by extension).

    Parameters
    ----------
    path : str or Path
    units : str, optional
        Units of a CSV file (C3D and TRC carry theirs); default mm.

    Returns
    -------
    Mocap
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such motion-capture file", str(path))
    suffix = path.suffix.lower()
    if suffix == ".c3d":
        return read_c3d(path)
    if suffix == ".trc":
        return read_trc(path)
    if suffix == ".csv":
        return read_csv(path, units=units or "mm")
    raise MocapFormatError(f"{path}: motion capture: expected a .c3d, .trc or .csv file, found {suffix!r}")


def read_c3d(path):
    """Read a C3D file (:mod:`conformation.speaker.c3d`); residual < 0 or NaN coordinates are gaps."""
    from conformation.speaker.c3d import read_c3d_file

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such motion-capture file", str(path))
    contents = read_c3d_file(path, lambda message: MocapFormatError(f"{path}: {message}"))
    labels = _check_labels(path, contents.labels)
    pts = contents.points * _scale(path, contents.units)
    return Mocap(labels=labels, points=pts, rate=contents.rate, units=str(contents.units), source=str(path))


def read_trc(path):
    """Read a TRC file (tab-separated; empty cells are gaps)."""
    path = Path(path)
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    if len(lines) < 6 or not lines[0].startswith("PathFileType"):
        raise MocapFormatError(f"{path}: line 1: expected 'PathFileType ...', found {lines[0][:40]!r}" if lines
                               else f"{path}: empty file")
    keys = lines[1].split("\t")
    values = lines[2].split("\t")
    header = dict(zip((k.strip() for k in keys), (v.strip() for v in values)))
    for key in ("DataRate", "NumMarkers", "Units"):
        if key not in header:
            raise MocapFormatError(f"{path}: line 2: expected a {key} field, found {keys}")
    names = lines[3].split("\t")
    labels = _check_labels(path, [n for n in names[2:] if n.strip()])
    n = len(labels)
    rows = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    pts = np.full((len(rows), n, 3), np.nan)
    for i, row in enumerate(rows):
        cells = row[2:2 + 3 * n]
        for j, cell in enumerate(cells):
            cell = cell.strip()
            if cell:
                try:
                    pts[i, j // 3, j % 3] = float(cell)
                except ValueError:
                    raise MocapFormatError(f"{path}: line {i + 6}, column {j + 3}: expected a number, "
                                           f"found {cell!r}") from None
    pts *= _scale(path, header["Units"])
    pts[~np.isfinite(pts).all(axis=2)] = np.nan
    return Mocap(labels=labels, points=pts, rate=float(header["DataRate"]), units=header["Units"], source=str(path))


def read_csv(path, *, units="mm"):
    """Read the CSV layout ``time,<label>.x,<label>.y,<label>.z,...``."""
    path = Path(path)
    text = read_text(path, lambda where, message: MocapFormatError(f"{where}: {message}"), newline="")
    rows = list(csv.reader(io.StringIO(text, newline="")))
    if not rows or rows[0][:1] != ["time"]:
        raise MocapFormatError(f"{path}: line 1: expected a header starting with 'time', "
                               f"found {rows[0][:3] if rows else 'an empty file'}")
    cols = rows[0][1:]
    if len(cols) % 3:
        raise MocapFormatError(f"{path}: header: expected 3 columns per point, found {len(cols)} columns")
    labels = []
    for k in range(0, len(cols), 3):
        stem = [c.rsplit(".", 1) for c in cols[k:k + 3]]
        if any(len(s) != 2 for s in stem) or [s[1] for s in stem] != ["x", "y", "z"] or \
                len({s[0] for s in stem}) != 1:
            raise MocapFormatError(f"{path}: header columns {k + 2}-{k + 4}: expected "
                                   f"'<label>.x,<label>.y,<label>.z', found {cols[k:k + 3]}")
        labels.append(stem[0][0])
    labels = _check_labels(path, labels)
    times, pts = [], np.full((len(rows) - 1, len(labels), 3), np.nan)
    for i, row in enumerate(rows[1:]):
        if len(row) != len(cols) + 1:
            raise MocapFormatError(f"{path}: line {i + 2}: expected {len(cols) + 1} cells, found {len(row)}")
        try:
            times.append(float(row[0]))
            vals = [float(c) if c.strip() else np.nan for c in row[1:]]
        except ValueError:
            raise MocapFormatError(f"{path}: line {i + 2}: expected numbers or empty cells") from None
        pts[i] = np.reshape(vals, (-1, 3))
    pts *= _scale(path, units)
    pts[~np.isfinite(pts).all(axis=2)] = np.nan
    rate = None
    if len(times) > 1:
        dt = np.diff(times)
        if np.all(dt > 0):
            rate = float(1.0 / np.median(dt))
    return Mocap(labels=labels, points=pts, rate=rate, units=units, source=str(path))


def write_c3d(path, labels, points, *, rate):
    """Write points (T, N, 3) in millimetres to a C3D file atomically; NaN rows become gaps
    (residual -1).

    Parameters
    ----------
    path : str or Path
    labels : sequence of str, length N
    points : (T, N, 3) float array, millimetres
    rate : float, frames per second
    """
    import ezc3d

    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 3 or points.shape[1:] != (len(labels), 3):
        raise ValueError(f"points must be (T, {len(labels)}, 3), got {points.shape}")
    gaps = ~np.isfinite(points).all(axis=2)                      # (T, N)
    data = np.ones((4,) + points.shape[1::-1])                   # (4, N, T)
    data[:3] = np.transpose(points, (2, 1, 0))
    data[:3, gaps.T] = np.nan
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(rate)]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(str(s) for s in labels)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c3d["data"]["points"] = data
    residuals = np.zeros((1,) + data.shape[1:])
    residuals[0, gaps.T] = -1.0
    c3d["data"]["meta_points"] = {"residuals": residuals,
                                  "camera_masks": np.zeros((7,) + data.shape[1:], dtype=bool)}
    path = Path(path)
    with atomic_path(path, suffix=".c3d") as tmp:
        c3d.write(os.fspath(tmp))
