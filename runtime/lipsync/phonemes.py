"""Lip-sync: phoneme timing files -> viseme segments -> alpha tracks with coarticulation.

Visemes
-------
The 15 MPEG-4 visemes (FAP 1, ISO/IEC 14496-2 Table C.4) are alpha targets here: a default
table in SD units (:data:`MPEG4_VISEMES` names each number's entry in :data:`VISEME_TABLE`,
which extends :data:`runtime.lipsync.coarticulation.VISEMES`), overridden per package by the package's
viseme-labelled frames (``package.provenance["visemes"]``: viseme name or MPEG-4 number ->
``{parameter: SD}``; the builder records there the mean alpha of the frames labelled with each
viseme). The trajectory is the Cohen & Massaro dominance model of :mod:`runtime.lipsync.coarticulation`,
then, on a package with mouth feature points, the contacts of :mod:`runtime.lipsync.contacts`
(bilabials bring the lips together, labiodentals the lower lip to the upper teeth).
:func:`phone_segments` takes timed phones from a synthesiser or an aligner,
:func:`write_phonemes` writes them as TSV.

Timing files
------------
Crystal TTVS (``../shared/data/mpeg4/speech/*.txt``): ``#`` comment lines, then one unit a line
``UNIT PAUSE_BEFORE DURATION [more fields ignored]`` (seconds). A unit is an ARPAbet phoneme
(English files) or a Pinyin / Jyutping syllable with its tone digit (the header comment names
``Pinyin``); a syllable is split into its initial consonant (35 % of the time) and its final's
vowels. A unit made only of digits (a bare tone) is a short rest.

TSV: ``start <TAB> end <TAB> phoneme`` (seconds; whitespace-separated also accepted), gaps are
rest. Extension ``.tsv`` or ``.lab`` or a first data line of two numbers and a label.

Errors name the file and line. Only numpy and the standard library are used.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from runtime.atomic import atomic_path
from runtime.lipsync.contacts import apply_contacts, has_contacts
from runtime.errors import InputError
from runtime.parameters import PARAMETER_NAMES
from runtime.lipsync.coarticulation import PHONEME_VISEME, VISEMES, Segment, coarticulate
from runtime.text import read_text
from runtime.tracks.timeline import Track, frame_times

__all__ = [
    "ARPABET_VISEMES",
    "MPEG4_VISEMES",
    "PhonemeFormatError",
    "VISEME_TABLE",
    "phone_segments",
    "phoneme_track",
    "read_phonemes",
    "segments_track",
    "viseme_table",
    "write_phonemes",
]

VISEME_TABLE = dict(VISEMES)
VISEME_TABLE.update({
    # tS dZ S Z: lips protruded and slightly open, teeth close.
    "postalveolar": {
        "targets": {"jaw_open": -0.3, "lip_open": 0.4, "lip_round": 1.2, "jaw_advance": 0.3},
        "dominance": {"default": 0.5, "lip_round": 1.5, "jaw_open": 1.2},
    },
    # n l: tongue tip; like the alveolar stops, lips free.
    "nasal_lateral": {
        "targets": {"jaw_open": 0.3, "lip_open": 0.35},
        "dominance": {"default": 0.2, "jaw_open": 0.7},
    },
    # schwa and other reduced vowels: half open, weak.
    "schwa": {"targets": {"jaw_open": 0.6, "lip_open": 0.6}, "dominance": {"default": 0.4}},
    # j (palatal glide): spread, close.
    "palatal": {
        "targets": {"jaw_open": 0.1, "lip_open": 0.3, "lip_round": -1.0},
        "dominance": {"default": 0.6, "lip_round": 1.0},
    },
})

#: MPEG-4 viseme number -> (phonemes of Table C.4, entry of :data:`VISEME_TABLE`).
MPEG4_VISEMES = {
    0: ("none", "rest"),
    1: ("p, b, m", "bilabial"),
    2: ("f, v", "labiodental"),
    3: ("T, D", "dental"),
    4: ("t, d", "alveolar"),
    5: ("k, g", "velar"),
    6: ("tS, dZ, S", "postalveolar"),
    7: ("s, z", "sibilant"),
    8: ("n, l", "nasal_lateral"),
    9: ("r", "rhotic"),
    10: ("A:", "open"),
    11: ("e", "mid"),
    12: ("I", "spread"),
    13: ("Q", "rounded"),
    14: ("U", "round_close"),
}

#: ARPAbet (lower case) -> viseme entries; a diphthong is two entries sharing its time.
ARPABET_VISEMES = {p: (v,) for p, v in PHONEME_VISEME.items()}
ARPABET_VISEMES.update({
    "n": ("nasal_lateral",), "l": ("nasal_lateral",), "el": ("nasal_lateral",), "en": ("nasal_lateral",),
    "em": ("bilabial",), "sh": ("postalveolar",), "zh": ("postalveolar",), "ch": ("postalveolar",),
    "jh": ("postalveolar",), "y": ("palatal",), "ax": ("schwa",), "ix": ("schwa",), "axr": ("rhotic",),
    "dx": ("alveolar",), "nx": ("nasal_lateral",), "q": ("rest",), "pau": ("rest",), "h#": ("rest",),
    "ey": ("mid", "spread"), "ay": ("open", "spread"), "oy": ("rounded", "spread"),
    "aw": ("open_round", "rounded"), "ow": ("rounded", "round_close"), "uh": ("round_close",),
})

# Pinyin / Jyutping initials (longest first) and the vowel letters of finals.
_INITIALS = [("zh", "postalveolar"), ("ch", "postalveolar"), ("sh", "postalveolar"), ("ng", "velar"),
             ("gw", "velar"), ("kw", "velar"), ("b", "bilabial"), ("p", "bilabial"), ("m", "bilabial"),
             ("f", "labiodental"), ("d", "alveolar"), ("t", "alveolar"), ("n", "nasal_lateral"),
             ("l", "nasal_lateral"), ("g", "velar"), ("k", "velar"), ("h", "velar"), ("j", "sibilant"),
             ("q", "sibilant"), ("x", "sibilant"), ("r", "rhotic"), ("z", "sibilant"), ("c", "sibilant"),
             ("s", "sibilant"), ("y", "palatal"), ("w", "glide_w")]
_VOWELS = {"a": "open", "o": "rounded", "e": "mid", "i": "spread", "u": "round_close", "v": "round_close",
           "ü": "round_close", "y": "spread"}
_INITIAL_SHARE = 0.35
_REST_GAP = 1e-6  # pauses shorter than this are not given a rest segment
_LEAD_REST = 0.25  # seconds of neutral face after the last unit (a gap before the first is rest too)


class PhonemeFormatError(InputError):
    """A phoneme timing file is malformed; the message names the file and the line."""

    def __init__(self, path, message, *, line=None):
        self.path, self.line = str(path), line
        super().__init__(f"{path}{'' if line is None else f', line {line}'}: {message}")


class VisemeTableError(InputError):
    """A package's viseme targets (``provenance.visemes``) that cannot be used."""


def _syllable_visemes(unit):
    """(initial viseme or None, [final vowel visemes]) of a Pinyin/Jyutping syllable."""
    base = unit.rstrip("0123456789").lower()
    initial = None
    for letters, viseme in _INITIALS:
        if base.startswith(letters) and len(base) > len(letters):
            initial, base = viseme, base[len(letters):]
            break
    finals = []
    for ch in base:
        if ch in _VOWELS and (not finals or finals[-1] != _VOWELS[ch]):
            finals.append(_VOWELS[ch])
    # Final nasals and stops (-n, -ng, -m, -p, -t, -k) close the syllable.
    tail = {"n": "nasal_lateral", "g": "velar", "m": "bilabial", "p": "bilabial", "t": "alveolar",
            "k": "velar"}.get(base[-1:]) if base and base[-1] not in _VOWELS else None
    if tail:
        finals.append(tail)
    if not finals:
        finals = ["schwa"]  # syllabic consonant (Cantonese "m", "ng")
    return initial, finals


def _unit_segments(path, line, unit, start, end, syllables):
    """Segments of one timed unit."""
    if unit.isdigit():
        return [Segment(unit, "rest", start, end)]
    if syllables:
        initial, finals = _syllable_visemes(unit)
        parts = []
        t = start
        if initial:
            t1 = start + _INITIAL_SHARE * (end - start)
            parts.append(Segment(unit, initial, start, t1))
            t = t1
        step = (end - t) / len(finals)
        parts += [Segment(unit, v, t + i * step, t + (i + 1) * step) for i, v in enumerate(finals)]
        return parts
    key = unit.lower().rstrip("012")  # ARPAbet stress digits
    if key not in ARPABET_VISEMES:
        raise PhonemeFormatError(path, f"unknown phoneme {unit!r}: expected ARPAbet, one of "
                                 f"{', '.join(sorted(ARPABET_VISEMES))}", line=line)
    visemes = ARPABET_VISEMES[key]
    step = (end - start) / len(visemes)
    return [Segment(unit, v, start + i * step, start + (i + 1) * step) for i, v in enumerate(visemes)]


def _number(path, text, line, what):
    try:
        value = float(text)
    except ValueError:
        raise PhonemeFormatError(path, f"{what}: expected a number of seconds, found {text!r}", line=line) from None
    if not np.isfinite(value) or value < 0:
        raise PhonemeFormatError(path, f"{what}: expected a finite number >= 0, found {text!r}", line=line)
    return value


def read_phonemes(path, *, lead_rest=_LEAD_REST):
    """Read a phoneme timing file into contiguous viseme segments.

    Parameters
    ----------
    path : str or Path
        Crystal TTVS ``.txt`` (``UNIT PAUSE DURATION ...``) or ``start end phoneme`` TSV
        (module docstring).
    lead_rest : float
        Seconds of rest after the last unit. The file's own times are kept (time 0 is the
        audio's start) and rest fills every gap.

    Returns
    -------
    list of Segment
        Contiguous from 0 (a rest segment fills any leading gap) to the end of the trailing rest.
    """
    path = Path(path)
    lines = read_text(path, PhonemeFormatError).splitlines()
    comments = " ".join(l for l in lines if l.lstrip().startswith("#")).lower()
    syllables = "pinyin" in comments or "jyutping" in comments or "syllable" in comments
    data = [(i, l.split()) for i, l in enumerate(lines, start=1) if l.strip() and not l.lstrip().startswith("#")]
    if not data:
        raise PhonemeFormatError(path, "expected phoneme lines, found none")
    tsv = path.suffix.lower() in (".tsv", ".lab")
    if not tsv:
        first = data[0][1]
        try:
            float(first[0]), float(first[1])
            tsv = len(first) >= 3
        except (ValueError, IndexError):
            tsv = False
    units, t = [], 0.0
    for line, fields in data:
        if tsv:
            if len(fields) < 3:
                raise PhonemeFormatError(path, f"expected 'start end phoneme', found {len(fields)} fields", line=line)
            start = _number(path, fields[0], line, "start")
            end = _number(path, fields[1], line, "end")
            unit = fields[2]
            if start < t - 1e-9:
                raise PhonemeFormatError(path, f"start {start} is before the previous end {t}", line=line)
            if not end > start:
                raise PhonemeFormatError(path, f"end {end} must be after start {start}", line=line)
        else:
            if len(fields) < 3:
                raise PhonemeFormatError(path, f"expected 'unit pause duration', found {len(fields)} fields",
                                         line=line)
            unit = fields[0]
            start = t + _number(path, fields[1], line, "pause before")
            duration = _number(path, fields[2], line, "duration")
            if not duration > 0:
                raise PhonemeFormatError(path, f"duration must be > 0, found {fields[2]!r}", line=line)
            end = start + duration
        units.append((line, unit, start, end))
        t = end
    return _segments(path, units, syllables, lead_rest)


def _segments(path, units, syllables, lead_rest):
    """Contiguous segments of (line, unit, start, end) units, rest in every gap and after."""
    segments, t = [], 0.0
    for line, unit, start, end in units:
        if start - t > _REST_GAP:
            segments.append(Segment("sil", "rest", t, start))
        segments += _unit_segments(path, line, unit, start, end, syllables)
        t = end
    segments.append(Segment("sil", "rest", t, t + float(lead_rest)))
    return segments


def phone_segments(phones, *, lead_rest=_LEAD_REST, where="phone timings"):
    """Viseme segments of timed ARPAbet phones (an aligner's or a synthesiser's).

    Parameters
    ----------
    phones : iterable of (start, end, phone)
        Seconds and ARPAbet (case and stress digits ignored, ``sil`` for silence), in order,
        not overlapping; objects with ``start``, ``end`` and ``phone`` attributes also do.
    lead_rest : float
        Seconds of rest after the last phone.
    where : str
        Name of the source in error messages.

    Returns
    -------
    list of Segment
        Contiguous from 0, as :func:`read_phonemes` returns.

    Raises
    ------
    PhonemeFormatError
        An unknown phone, a phone that ends before it starts or starts before the previous end.
    """
    units, t = [], 0.0
    for i, item in enumerate(phones, start=1):
        start, end, phone = (item.start, item.end, item.phone) if hasattr(item, "phone") else item
        start, end = float(start), float(end)
        if not (np.isfinite(start) and np.isfinite(end)) or start < t - 1e-9 or not end > start:
            raise PhonemeFormatError(where, f"phone {phone!r}: expected {t:.3f} <= start < end, found "
                                     f"{start:.3f} .. {end:.3f}", line=i)
        units.append((i, str(phone), start, end))
        t = end
    if not units:
        raise PhonemeFormatError(where, "expected timed phones, found none")
    return _segments(where, units, False, lead_rest)


def write_phonemes(phones, path):
    """Write timed phones as ``start<TAB>end<TAB>phoneme`` lines (seconds to 1 ms), atomically.

    Parameters
    ----------
    phones : iterable of (start, end, phone) or objects with those attributes
        ARPAbet in lower case, ``sil`` for silence.
    path : str or Path
        :func:`read_phonemes` reads it back (as ``play --phonemes`` does).
    """
    lines = []
    for item in phones:
        start, end, phone = (item.start, item.end, item.phone) if hasattr(item, "phone") else item
        lines.append(f"{float(start):.3f}\t{float(end):.3f}\t{str(phone).lower()}\n")
    with atomic_path(path, suffix=".tmp") as tmp:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            f.writelines(lines)


def viseme_table(package=None):
    """The viseme targets: defaults, with a package's labelled-frame means as overrides.

    Parameters
    ----------
    package : ConformationPackage, optional
        ``package.provenance["visemes"]`` maps a viseme entry name (``"bilabial"``) or an
        MPEG-4 viseme number (``"1"``) to ``{parameter: SD}``; those targets replace the
        defaults (dominances are kept).

    Returns
    -------
    dict, entry name -> {"targets": ..., "dominance": ...}
    """
    table = {k: {"targets": dict(v["targets"]), "dominance": dict(v["dominance"])} for k, v in VISEME_TABLE.items()}
    overrides = (package.provenance or {}).get("visemes", {}) if package is not None else {}
    where = f"package {getattr(package, 'speaker', '')!r}: provenance.visemes"
    if not isinstance(overrides, dict):
        raise VisemeTableError(f"{where}: expected an object viseme -> {{parameter: SD}}, found {type(overrides).__name__}")
    for key, targets in overrides.items():
        name = MPEG4_VISEMES[int(key)][1] if str(key).isdigit() and int(key) in MPEG4_VISEMES else key
        if name not in table:
            raise VisemeTableError(f"{where} has unknown viseme {key!r}; expected one of {', '.join(table)} or 0..14")
        if not (isinstance(targets, dict) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                  and math.isfinite(v) for v in targets.values())):
            raise VisemeTableError(f"{where}.{key}: expected an object parameter -> finite SD, found {targets!r:.60}")
        table[name]["targets"] = {str(k): float(v) for k, v in targets.items()}
    return table


def segments_track(segments, *, fps=25.0, package=None, names=PARAMETER_NAMES, max_frames=None, progress=None):
    """An alpha track from viseme segments: Cohen & Massaro coarticulation, then contacts.

    Parameters
    ----------
    segments : sequence of Segment
    fps : float
        Samples per second.
    package : ConformationPackage, optional
        Its viseme frames override the default targets (:func:`viseme_table`); when it has
        the mouth feature points (FDP 2.2, 2.3), bilabials and labiodentals make their contacts
        on its geometry (:mod:`runtime.lipsync.contacts`).
    names : sequence of str
        The track's parameters.
    max_frames : int, optional
        Refuse a track of more samples (:func:`runtime.tracks.timeline.frame_times`).
    progress : callable, optional
        ``progress(done, total)`` in frames as the coarticulation goes (a CLI's progress bar;
        runtime draws none itself).

    Returns
    -------
    Track
        Samples at ``k / fps`` from 0 to the end of the last segment. Time and memory are linear
        in the number of samples (:func:`runtime.lipsync.coarticulation.coarticulate` evaluates a window of
        segments per block of frames).
    """
    t = frame_times(segments[-1].end, fps, max_frames=max_frames)
    values = coarticulate(segments, t, names=names, visemes=viseme_table(package), progress=progress)
    if package is not None and has_contacts(package):
        values = apply_contacts(values, t, segments, package, names=names)
    return Track(t, values, tuple(names))


def phoneme_track(path, *, fps=25.0, package=None, max_frames=None, progress=None):
    """Read a phoneme timing file and return its lip-sync alpha track.

    Parameters
    ----------
    path : str or Path
    fps : float
    package : ConformationPackage, optional
        Its parameter names are the track's and its viseme frames override the defaults.
    max_frames : int, optional
    progress : callable, optional
        As for :func:`segments_track`.

    Returns
    -------
    Track
    """
    names = PARAMETER_NAMES if package is None else package.parameter_names
    return segments_track(read_phonemes(path), fps=fps, package=package, names=names, max_frames=max_frames,
                          progress=progress)
