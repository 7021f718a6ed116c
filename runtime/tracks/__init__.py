"""Parameter tracks: read, write, resample and clamp articulation (and head-pose) animation.

A track is a sequence of samples ``(t_i, alpha_i)``: times in seconds, strictly increasing and
non-negative, and one value per articulation parameter in the package's SD units
(docs/ARCHITECTURE.md, "Conventions"), so one track plays on every package. Playback starts at t = 0; before the first
sample and after the last one the nearest sample's value holds.

Channels
--------
A track's columns are articulation parameters and, optionally, the head-pose channels of
:data:`runtime.pose.HEAD_CHANNELS`: ``head_pitch``, ``head_yaw``, ``head_roll`` in degrees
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

Modules
-------
- :mod:`runtime.tracks.timeline`: :class:`Track`, frame times, resampling, the range clamp.
- :mod:`runtime.tracks.files`: CSV and JSON track files, read and written.
- :mod:`runtime.tracks.mapping`: a track put on a package (:func:`map_to_package`), clamped.
- :mod:`runtime.tracks.registry`: :func:`read_any_track`, any format by its suffix.
- The head-pose channels, their split and matrices are :mod:`runtime.pose`'s.

The names below are importable from ``runtime.tracks`` itself; each loads its module on first
use, so importing :mod:`runtime.tracks.timeline` (as the lip-sync and MPEG-4 readers do) loads
none of the readers.

Only numpy and the standard library are used here (the runtime's layering rule).
"""

from __future__ import annotations

import importlib

#: name -> the module that defines it.
_EXPORTS = {
    **dict.fromkeys(("RESAMPLE_METHODS", "ClampWarning", "Track", "clamp", "clamp_values", "frame_times",
                     "resample"), "timeline"),
    **dict.fromkeys(("TRACK_SUFFIXES", "TrackFormatError", "read_csv_track", "read_json_track", "read_track",
                     "write_track"), "files"),
    **dict.fromkeys(("clamp_to_package", "map_to_package"), "mapping"),
    **dict.fromkeys(("FAP_SUFFIX", "FORMATS", "PHONEME_SUFFIXES", "read_any_track"), "registry"),
    # The head pose is runtime.pose's; these names stay importable from here.
    **dict.fromkeys(("HEAD_CHANNELS", "HEAD_RANGES", "head_pose_centre", "head_pose_channels",
                     "head_pose_matrices", "split_head_pose"), "runtime.pose"),
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    # Lazy, as runtime.live: the readers load only when one is asked for.
    if name in _EXPORTS:
        module = _EXPORTS[name]
        return getattr(importlib.import_module(module if "." in module else f"{__name__}.{module}"), name)
    raise AttributeError(f"module 'runtime.tracks' has no attribute {name!r}")


def __dir__():
    return __all__
