"""Any track file by its suffix: the one registry of the formats a track is read from.

CSV and JSON tracks (:mod:`runtime.tracks.files`; a ``.csv`` whose header is Live Link Face's
is a take, read through the package's calibration by :mod:`runtime.rigs.capture`), MPEG-4 ``.fap`` streams
(:mod:`runtime.mpeg4.fap_files`, through the package's FAP basis) and phoneme timings
(:mod:`runtime.lipsync.phonemes`). A new format is one reader in :data:`FORMATS`.
"""

from __future__ import annotations

from pathlib import Path

from runtime.lipsync.phonemes import phoneme_track
from runtime.mpeg4.basis import faps_to_track
from runtime.mpeg4.fap_files import read_fap
from runtime.text import not_a_file
from runtime.tracks.files import TRACK_SUFFIXES, TrackFormatError, read_track
from runtime.tracks.mapping import map_to_package

__all__ = ["FAP_SUFFIX", "FORMATS", "PHONEME_SUFFIXES", "read_any_track"]

PHONEME_SUFFIXES = (".txt", ".tsv", ".lab")
#: How much of a CSV is read to tell a Live Link Face take from a track (its header line).
_SNIFF_BYTES = 64 * 1024
FAP_SUFFIX = ".fap"


def _track_file(path, package, fps, max_frames):
    if Path(path).suffix.lower() == ".csv" and _is_live_link(path):
        from runtime.rigs.capture import read_capture_track

        return read_capture_track(path, package)
    return read_track(path, parameters=None if package is None else package.parameter_names)


def _is_live_link(path):
    """Whether a CSV's first field is Live Link Face's ``Timecode`` (a take, not a track).

    Only a regular file is sniffed, and only its first :data:`_SNIFF_BYTES`: a named pipe read
    here would lose what the track reader needs, and a device (``/dev/zero``) has no end; the
    track reader refuses or reads those in its own words.
    """
    if not_a_file(path) is not None:
        return False
    try:
        with open(path, "rb") as f:
            head = f.read(_SNIFF_BYTES)
    except OSError:
        return False          # read_track reports the file's own problem
    for line in head.decode("utf-8-sig", errors="replace").splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            return line.split(",", 1)[0].strip() == "Timecode"
    return False


def _fap_stream(path, package, fps, max_frames):
    if package is None:
        raise TrackFormatError(path, "a .fap stream becomes a track through a package (FAPs are "
                               "displacements of its feature points): give a package")
    return faps_to_track(read_fap(path), package)


def _phoneme_timings(path, package, fps, max_frames):
    return phoneme_track(path, fps=fps, package=package, max_frames=max_frames)


#: suffix -> reader ``(path, package, fps, max_frames) -> Track``.
FORMATS = {**{s: _track_file for s in TRACK_SUFFIXES}, FAP_SUFFIX: _fap_stream,
           **{s: _phoneme_timings for s in PHONEME_SUFFIXES}}


def read_any_track(path, *, package=None, fps=25.0, strict=False, max_frames=None):
    """A track from any supported file: CSV/JSON track, MPEG-4 ``.fap`` stream, phoneme timings.

    Parameters
    ----------
    path : str or Path
        ``.csv``, ``.json``, ``.fap``, or a phoneme timing file (``.txt``, ``.tsv``, ``.lab``); a
        ``.csv`` with Live Link Face's header is a take (the package must be calibrated against an
        ARKit rig: its weights give alpha, its head angles the head pose).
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
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise TrackFormatError(path, f"unsupported input {suffix!r}: expected .csv, .json, .fap or a phoneme "
                               f"file ({', '.join(PHONEME_SUFFIXES)})")
    track = FORMATS[suffix](path, package, fps, max_frames)
    return track if package is None else map_to_package(track, package, strict=strict, where=path)
