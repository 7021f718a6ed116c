"""A built-in spoken sentence as a parameter track, so the demo visibly speaks.

A sentence is a list of phonemes (ARPAbet symbols) with durations. Each phoneme maps to a
viseme: a target value per articulation parameter (SD units, signs as in docs/ARCHITECTURE.md,
"Conventions") and a dominance per parameter. The trajectory follows the coarticulation model of Cohen & Massaro
(1993): each segment s pulls parameter k toward its target ``T[s, k]`` with a dominance

    D[s, k](t) = a[s, k] * exp(-theta[s, k] * d_s(t))

where ``d_s(t)`` is the distance in seconds from t to the segment's interval (0 inside it),
and the value is the dominance-weighted mean of the targets

    alpha_k(t) = sum_s D[s, k](t) T[s, k] / sum_s D[s, k](t).

High dominance (bilabial closure on ``lip_open``, rounding on ``lip_round``) makes a target
win over its neighbours; low dominance (alveolar and velar consonants on the lips) lets the
neighbouring vowels show through, which is what coarticulation looks like. The decay rate
``theta`` is 25/s unless a viseme's ``"theta"`` entry gives its own (per parameter, like the
dominance): a larger rate keeps that segment's pull inside its own interval.

The target table :data:`VISEMES` (SD units; absent parameters 0): each entry's comment says what
the mouth does. In short: bilabials close the lips (``lip_open`` -1.5, dominance 4) and leave the
jaw to the vowels (dominance 0.5); labiodentals raise the lower lip (``lip_open`` -0.8,
``lip_raise`` 1.0); rounded vowels round (``lip_round`` 1.5 to 2.2 for ao ow uw w, dominance
1.5 to 3); spread vowels spread (``lip_round`` -1.5); open vowels open the jaw (``jaw_open``
2.0, ``lip_open`` 1.5); alveolar, velar and dental consonants are weak on the lips. On a package
with mouth feature points, :mod:`runtime.lipsync.contacts` then makes the lip contacts exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from runtime.parameters import PARAMETER_NAMES
from runtime.tracks.timeline import Track, frame_times

__all__ = ["PHONEME_VISEME", "SENTENCES", "VISEMES", "Segment", "coarticulate", "sentence_segments",
           "sentence_track"]

# Viseme targets in SD units over the six parameters (absent = 0) and the dominance of each
# parameter (absent = the viseme's "default" dominance). A neutral resting face is all zeros.
VISEMES = {
    "rest": {"targets": {}, "dominance": {"default": 1.5}},
    # p b m: lips pressed together, jaw nearly closed; closure must win on lip_open. The jaw
    # is weakly dominant: it follows the vowels around the closure and the lips make up for
    # it (on a package with mouth feature points, runtime.lipsync.contacts closes them exactly).
    "bilabial": {
        "targets": {"lip_open": -1.5, "jaw_open": -0.5},
        "dominance": {"default": 0.5, "lip_open": 4.0, "jaw_open": 0.5},
    },
    # f v: lower lip tucked under the upper teeth, upper lip slightly raised.
    "labiodental": {
        "targets": {"lip_open": -0.8, "jaw_open": -0.3, "lip_raise": 1.0, "lip_round": -0.4},
        "dominance": {"default": 0.5, "lip_open": 2.5, "lip_raise": 2.0},
    },
    # th dh: tongue between the teeth, jaw a little open.
    "dental": {"targets": {"jaw_open": 0.3, "lip_open": 0.5}, "dominance": {"default": 0.3, "jaw_open": 1.0}},
    # t d n l: tongue tip; lips free to take the neighbours' shape.
    "alveolar": {
        "targets": {"jaw_open": 0.2, "lip_open": 0.3},
        "dominance": {"default": 0.2, "jaw_open": 0.8},
    },
    # s z: teeth close together, lips slightly spread, jaw a bit forward.
    "sibilant": {
        "targets": {"jaw_open": -0.4, "lip_open": 0.2, "lip_round": -0.8, "jaw_advance": 0.5},
        "dominance": {"default": 0.5, "jaw_open": 1.5, "jaw_advance": 1.0},
    },
    # k g ng hh: back of the tongue or glottis; mouth shaped by the neighbours.
    "velar": {"targets": {"jaw_open": 0.6, "lip_open": 0.6}, "dominance": {"default": 0.15, "jaw_open": 0.5}},
    # r er: lips slightly rounded.
    "rhotic": {
        "targets": {"jaw_open": 0.5, "lip_open": 0.4, "lip_round": 0.8},
        "dominance": {"default": 0.6, "lip_round": 1.0},
    },
    # w: strongly rounded and protruded, larynx slightly lowered.
    "glide_w": {
        "targets": {"jaw_open": 0.0, "lip_open": 0.1, "lip_round": 2.2, "larynx": -0.5},
        "dominance": {"default": 0.8, "lip_round": 3.0},
    },
    # aa ah ae: open vowels.
    "open": {"targets": {"jaw_open": 2.0, "lip_open": 1.5, "larynx": 0.2}, "dominance": {"default": 1.0}},
    # eh: mid front vowel, a little spread.
    "mid": {"targets": {"jaw_open": 1.1, "lip_open": 1.0, "lip_round": -0.8}, "dominance": {"default": 1.0}},
    # iy ih: close front vowel, lips spread, larynx a little up.
    "spread": {
        "targets": {"jaw_open": 0.3, "lip_open": 0.5, "lip_round": -1.5, "larynx": 0.4},
        "dominance": {"default": 1.0, "lip_round": 1.5},
    },
    # ao ow: rounded mid/open back vowels.
    "rounded": {
        "targets": {"jaw_open": 1.2, "lip_open": 1.0, "lip_round": 1.5, "larynx": -0.3},
        "dominance": {"default": 1.0, "lip_round": 1.5},
    },
    # uw: close rounded vowel, lips protruded, larynx lowered.
    "round_close": {
        "targets": {"jaw_open": 0.2, "lip_open": 0.3, "lip_round": 2.0, "larynx": -0.6},
        "dominance": {"default": 1.0, "lip_round": 2.0},
    },
    # aw: the open start of the diphthong (the rounded end comes as a following "rounded").
    "open_round": {
        "targets": {"jaw_open": 1.8, "lip_open": 1.4, "lip_round": 0.6},
        "dominance": {"default": 1.0},
    },
}

PHONEME_VISEME = {
    "sil": "rest",
    ",": "rest",
    "p": "bilabial",
    "b": "bilabial",
    "m": "bilabial",
    "f": "labiodental",
    "v": "labiodental",
    "th": "dental",
    "dh": "dental",
    "t": "alveolar",
    "d": "alveolar",
    "n": "alveolar",
    "l": "alveolar",
    "s": "sibilant",
    "z": "sibilant",
    "k": "velar",
    "g": "velar",
    "ng": "velar",
    "hh": "velar",
    "r": "rhotic",
    "er": "rhotic",
    "w": "glide_w",
    "aa": "open",
    "ah": "open",
    "ae": "open",
    "eh": "mid",
    "iy": "spread",
    "ih": "spread",
    "ao": "rounded",
    "ow": "rounded",
    "uw": "round_close",
    "uh": "round_close",
    "aw": "open_round",
}

# Default durations (seconds) by viseme class: vowels longer than consonants.
_DURATION = {
    "rest": 0.25,
    "open": 0.16,
    "mid": 0.14,
    "spread": 0.14,
    "rounded": 0.18,
    "round_close": 0.17,
    "open_round": 0.2,
}
_CONSONANT_DURATION = 0.09
_LEAD_REST = 0.3  # seconds of neutral face before the first and after the last phoneme

# Built-in sentences as ARPAbet strings (lower case), "," is a short pause. Chosen for
# visible visemes: closures (b, m, p), labiodentals (f), rounding (w, ow, uw), spreading (iy),
# open vowels (aa, ah).
SENTENCES = {
    "demo": ("hh eh l ow , b aa b z m ah dh er f eh d m iy ah w ao r m ow t m iy l s uw p , w aw ow"),
}

# Rate of decay of dominance outside a segment, 1/s: 40 ms (one frame at 25 fps) from a
# segment its pull has fallen to exp(-1) ~ 0.37 of its value inside. Faster decay reaches the
# targets more crisply but moves up to ~1 SD per frame; slower blurs the closures.
_THETA = 25.0

# A segment is left out of a frame's window when its weight is below this share of the frame's
# largest: the values then equal the full sum to ~1e-12 SD per segment left out.
_TOLERANCE = 1e-12
_BLOCK_FRAMES = 256  # frames evaluated together: a block costs frames x window x parameters
_BLOCK_VALUES = 4_000_000  # largest frames x segments x parameters of one block (32 MB of float64)


@dataclass(frozen=True)
class Segment:
    """One phoneme of a sentence: ``phoneme`` (ARPAbet), its ``viseme``, ``start``/``end`` in s."""

    phoneme: str
    viseme: str
    start: float
    end: float


def sentence_segments(text_or_name="demo"):
    """The timed phonemes of a sentence, with rest at both ends.

    Parameters
    ----------
    text_or_name : str
        A key of :data:`SENTENCES`, or space-separated ARPAbet phonemes (keys of
        :data:`PHONEME_VISEME`, case-insensitive, ``,`` for a pause).

    Returns
    -------
    list of Segment
        Contiguous, starting at 0 with ``_LEAD_REST`` s of rest and ending with the same.
    """
    text = SENTENCES.get(text_or_name, text_or_name)
    phonemes = text.lower().replace(",", " , ").split()
    if not phonemes:
        raise ValueError("a sentence needs at least one phoneme, got an empty string")
    unknown = sorted({p for p in phonemes if p not in PHONEME_VISEME})
    if unknown:
        raise ValueError(
            f"unknown phonemes {unknown} in {text_or_name!r}: expected a sentence name "
            f"({', '.join(SENTENCES)}) or ARPAbet phonemes among {', '.join(PHONEME_VISEME)}"
        )
    segments = [Segment("sil", "rest", 0.0, _LEAD_REST)]
    t = _LEAD_REST
    for p in phonemes:
        viseme = PHONEME_VISEME[p]
        duration = _DURATION.get(viseme, _CONSONANT_DURATION)
        segments.append(Segment(p, viseme, t, t + duration))
        t += duration
    segments.append(Segment("sil", "rest", t, t + _LEAD_REST))
    return segments


def _targets_and_dominance(segments, names, visemes=None, theta=_THETA):
    """(S, P) targets, dominances and decay rates of the segments' visemes."""
    visemes = VISEMES if visemes is None else visemes
    shape = (len(segments), len(names))
    targets, dominance, rates = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    for s, seg in enumerate(segments):
        try:
            entry = visemes[seg.viseme]
        except KeyError:
            raise ValueError(f"segment {seg.phoneme!r} at {seg.start:.3f} s: unknown viseme {seg.viseme!r}; "
                             f"expected one of {', '.join(visemes)}") from None
        dom = entry.get("dominance", {})
        rate = entry.get("theta", {})
        for k, name in enumerate(names):
            targets[s, k] = entry["targets"].get(name, 0.0)
            dominance[s, k] = dom.get(name, dom.get("default", 1.0))
            rates[s, k] = rate.get(name, rate.get("default", theta))
    return targets, dominance, rates


def coarticulate(segments, times, *, names=PARAMETER_NAMES, visemes=None, theta=_THETA,
                 tolerance=_TOLERANCE, progress=None):
    """Parameter values at ``times`` from timed viseme segments (Cohen & Massaro 1993).

    ``alpha_k(t) = sum_s D[s, k](t) T[s, k] / sum_s D[s, k](t)`` with
    ``D[s, k](t) = a[s, k] exp(-theta[s, k] d_s(t))`` (module docstring).

    Time and memory are linear in the utterance: frames are evaluated in blocks, each against
    the window of segments that can pull on it. A segment left out of a frame's window weighs
    less than ``tolerance`` times the frame's largest weight (the dominance decays
    exponentially with distance), so the result equals the sum over every segment to about
    ``tolerance`` times the spread of the targets per segment left out.

    Parameters
    ----------
    segments : sequence of Segment
        Their ``viseme`` names key ``visemes``; together they should cover ``times`` (a time
        far from every segment is pulled toward the targets of the nearest ones all the same).
    times : (N,) float array, seconds
    names : sequence of str
        Parameters (columns of the result); absent from a viseme's targets = 0.
    visemes : dict, optional
        Viseme name -> ``{"targets": {name: SD}, "dominance": {"default": a, name: a},
        "theta": {"default": rate, name: rate}}`` (``theta`` optional); default :data:`VISEMES`.
    theta : float
        Decay rate of dominance outside a segment, 1/s, where a viseme gives none.
    tolerance : float
        Largest weight, relative to a frame's largest, of a segment left out of its window.
        0 evaluates every segment at every frame.
    progress : callable, optional
        ``progress(done, total)`` with frames done so far and ``N``, after each block.

    Returns
    -------
    (N, len(names)) float64, SD units
    """
    if not segments:
        raise ValueError("coarticulation needs at least one segment")
    names = tuple(names)
    targets, dominance, rates = _targets_and_dominance(segments, names, visemes, theta)
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    start = np.array([s.start for s in segments], dtype=np.float64)
    end = np.array([s.end for s in segments], dtype=np.float64)
    # Segments in order of start; a running maximum of their ends is monotone, so the window of
    # a block of frames is two binary searches even where segments overlap.
    order = np.argsort(start, kind="stable")
    start, end, targets, rates = start[order], end[order], targets[order], rates[order]
    with np.errstate(divide="ignore"):  # a dominance of 0 is a weight of 0
        log_a = np.log(dominance[order])
    reach_end = np.maximum.accumulate(end)
    margin = _window_margin(log_a, rates, tolerance)
    out = np.empty((t.size, len(names)))
    # Frames in time order so a block's frames are close together (times need not be sorted).
    frame_order = np.argsort(t, kind="stable")
    done = 0
    for lo in range(0, t.size, _BLOCK_FRAMES):
        rows = frame_order[lo:lo + _BLOCK_FRAMES]
        out[rows] = _coarticulate_block(t[rows], start, end, reach_end, log_a, rates, targets, margin,
                                        tolerance)
        done += rows.size
        if progress is not None:
            progress(done, t.size)
    return out


def _window_margin(log_a, rates, tolerance):
    """Seconds beyond a block within which a segment can weigh ``tolerance`` of the block's largest."""
    positive = np.isfinite(log_a)
    if tolerance <= 0 or not positive.any() or rates.min() <= 0:
        return np.inf
    # The strongest segment anywhere against the weakest segment at distance 0: beyond this
    # distance the former weighs less than tolerance times the latter.
    spread = log_a[positive].max() - log_a[positive].min()
    return (spread - np.log(tolerance)) / rates.min()


def _coarticulate_block(t, start, end, reach_end, log_a, rates, targets, margin, tolerance):
    """(n, P) values at frame times ``t`` (one block) from the segments within ``margin`` of it."""
    while True:
        first = int(np.searchsorted(reach_end, t.min() - margin, side="left"))
        stop = int(np.searchsorted(start, t.max() + margin, side="right"))
        first, stop = min(first, stop - 1), max(stop, 1)
        window = slice(max(first, 0), stop)
        if t.size > 1 and t.size * (stop - window.start) * log_a.shape[1] > _BLOCK_VALUES:
            # A wide window (slow decay, many short segments): fewer frames at a time.
            half = t.size // 2
            return np.concatenate([
                _coarticulate_block(t[:half], start, end, reach_end, log_a, rates, targets, margin, tolerance),
                _coarticulate_block(t[half:], start, end, reach_end, log_a, rates, targets, margin, tolerance),
            ])
        # d[i, s]: distance from frame time i to segment s's interval, 0 inside it.
        d = np.maximum(0.0, np.maximum(start[None, window] - t[:, None], t[:, None] - end[None, window]))
        # log D[i, s, k] = log a[s, k] - theta[s, k] d[i, s]. Subtracting each frame's largest
        # log-weight rescales numerator and denominator alike (the ratio is unchanged) and keeps
        # exp() from underflowing to 0/0 far from all segments.
        log_d = log_a[None, window, :] - rates[None, window, :] * d[:, :, None]
        peak = log_d.max(axis=1, keepdims=True)
        whole = window.start == 0 and window.stop == start.size
        # A segment outside the window is farther than margin from every frame of the block, so
        # its log-weight is at most the largest log a less the slowest decay over margin.
        bound = np.max(log_a[np.isfinite(log_a)], initial=-np.inf) - rates.min() * margin
        if whole or bound - peak.min() <= np.log(tolerance):
            D = np.exp(log_d - peak)
            return np.einsum("isk,sk->ik", D, targets[window]) / D.sum(axis=1)
        margin = 2 * margin if np.isfinite(margin) and margin > 0 else np.inf


def sentence_track(text_or_name="demo", *, fps=25.0):
    """A smooth six-parameter track that speaks a sentence.

    Parameters
    ----------
    text_or_name : str
        See :func:`sentence_segments`; ``'demo'`` is about 5 s long.
    fps : float
        Frame rate of the returned samples.

    Returns
    -------
    Track
        Samples at ``k / fps`` from 0 to the end of the final rest, parameters
        :data:`runtime.package.PARAMETER_NAMES`, values in SD units within [-3, 3].
    """
    segments = sentence_segments(text_or_name)
    t = frame_times(segments[-1].end, fps)
    return Track(t, coarticulate(segments, t, names=PARAMETER_NAMES), PARAMETER_NAMES)
