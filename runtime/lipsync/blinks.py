"""Blinks and small gaze shifts for a speech track, as people blink while they talk.

People blink about every 3-5 s while speaking, each blink 100-300 ms (the lid closes in about a
third of it and opens more slowly), and more often at the ends of phrases, where the voice
pauses; between blinks the eyes make small saccades (a few degrees, over some 50 ms) and hold.
:func:`eye_motion` draws such a performance from a seeded generator, so the same speech and seed
give the same track; :func:`with_eye_motion` adds it to a track as the eye channels
(:data:`runtime.pose.EYE_CHANNELS`). Each blink closes the lids fully at a sample time of the
track, so a video at the track's frame rate shows every blink closed.

Only numpy and the runtime's tracks are used here (the runtime's layering rule).
"""

from __future__ import annotations

import numpy as np

from runtime.pose import EYE_CHANNELS
from runtime.tracks.timeline import Track

__all__ = ["BLINK_INTERVAL_S", "BLINK_DURATION_S", "eye_motion", "phrase_pauses", "with_eye_motion"]

#: Time between blinks while speaking (seconds, uniform), and one blink's length.
BLINK_INTERVAL_S = (3.0, 5.0)
BLINK_DURATION_S = (0.10, 0.30)
#: The first blink comes sooner (the interval's clock started before the speech did).
FIRST_BLINK_S = (0.8, 2.5)
#: A pause in the phones at least this long ends a phrase; it brings a blink with this probability
#: unless one closed the eyes less than ``PHRASE_GAP_S`` before.
PHRASE_PAUSE_S, PHRASE_BLINK_P, PHRASE_GAP_S = 0.15, 0.7, 0.8
#: The share of a blink the lid takes to close (it opens in the rest).
CLOSING_SHARE = 0.35
#: Saccades: time between them (seconds, uniform), their length, and the gaze's spread (degrees,
#: SD, clipped at twice that); a shift goes back to straight ahead with this probability.
SACCADE_INTERVAL_S = (0.8, 2.5)
SACCADE_S = 0.05
GAZE_SD_DEG = {"gaze_yaw": 4.0, "gaze_pitch": 2.5}
GAZE_HOME_P = 0.35


def phrase_pauses(phones, *, min_s=PHRASE_PAUSE_S):
    """Start times of the pauses that end phrases: silences between phones of at least ``min_s``.

    Parameters
    ----------
    phones : sequence of objects with ``start``, ``end`` (seconds) and ``phone`` (``"sil"``
        for silence), such as :class:`speech.espeak.TimedPhone`

    Returns
    -------
    list of float, seconds; the leading silence is not a phrase end
    """
    out, spoken = [], False
    for phone in phones:
        if phone.phone == "sil":
            if spoken and phone.end - phone.start >= min_s:
                out.append(float(phone.start))
        else:
            spoken = True
    return out


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _blink_times(duration, pauses, rng):
    """(closed time, length) of each blink over ``[0, duration]`` seconds."""
    pauses = sorted(p for p in pauses if 0.0 <= p <= duration)
    blinks = []
    next_blink = rng.uniform(*FIRST_BLINK_S)
    k = 0
    while True:
        # A phrase end before the next timed blink may blink first (and restarts the clock).
        while k < len(pauses) and pauses[k] < next_blink:
            t = pauses[k] + 0.08
            k += 1
            if rng.uniform() < PHRASE_BLINK_P and (not blinks or t - blinks[-1][0] >= PHRASE_GAP_S) and t <= duration:
                blinks.append((t, rng.uniform(*BLINK_DURATION_S)))
                next_blink = t + rng.uniform(*BLINK_INTERVAL_S)
        if next_blink > duration:
            return blinks
        blinks.append((next_blink, rng.uniform(*BLINK_DURATION_S)))
        next_blink += rng.uniform(*BLINK_INTERVAL_S)


def eye_motion(times, *, pauses=(), seed=0):
    """Blinks and gaze shifts sampled at ``times`` (module docstring).

    Parameters
    ----------
    times : (N,) float array, seconds, increasing
    pauses : sequence of float
        Phrase ends (:func:`phrase_pauses`), seconds.
    seed : int
        The same seed gives the same blinks and shifts.

    Returns
    -------
    dict of str -> (N,) float64
        ``blink`` (0 open .. 1 closed), ``gaze_yaw`` and ``gaze_pitch`` (degrees).
    """
    t = np.asarray(times, dtype=np.float64)
    rng = np.random.default_rng(seed)
    duration = float(t[-1]) if t.size else 0.0
    blink = np.zeros_like(t)
    for centre, length in _blink_times(duration, pauses, rng):
        # Closed at a sample time, so a video at the track's rate shows the blink closed.
        centre = float(t[np.argmin(np.abs(t - centre))])
        closing, opening = CLOSING_SHARE * length, (1.0 - CLOSING_SHARE) * length
        shape = np.where(t <= centre, _smoothstep(1.0 - (centre - t) / closing),
                         _smoothstep(1.0 - (t - centre) / opening))
        blink = np.maximum(blink, shape)
    out = {"blink": blink}
    starts = [0.0]
    while starts[-1] <= duration:
        starts.append(starts[-1] + rng.uniform(*SACCADE_INTERVAL_S))
    targets = {name: [0.0] for name in GAZE_SD_DEG}
    for _ in starts[1:]:
        home = rng.uniform() < GAZE_HOME_P
        for name, sd in GAZE_SD_DEG.items():
            targets[name].append(0.0 if home else float(np.clip(rng.normal(0.0, sd), -2 * sd, 2 * sd)))
    for name in GAZE_SD_DEG:
        gaze = np.zeros_like(t)
        for k in range(1, len(starts)):
            step = targets[name][k] - targets[name][k - 1]
            gaze += step * _smoothstep((t - starts[k]) / SACCADE_S)
        out[name] = gaze
    return out


def with_eye_motion(track, phones=(), *, seed=0):
    """``track`` with the eye channels of :func:`eye_motion` at its times (replacing any it had).

    Parameters
    ----------
    track : Track
    phones : sequence of timed phones, optional
        Their pauses bring blinks at phrase ends (:func:`phrase_pauses`).
    seed : int

    Returns
    -------
    Track, the track's columns then ``blink``, ``gaze_yaw``, ``gaze_pitch``
    """
    motion = eye_motion(track.times, pauses=phrase_pauses(phones), seed=seed)
    keep = [k for k, name in enumerate(track.parameters) if name not in EYE_CHANNELS]
    values = np.column_stack([track.values[:, keep]] + [motion[name] for name in EYE_CHANNELS])
    return Track(track.times, values, tuple(track.parameters[k] for k in keep) + EYE_CHANNELS)
