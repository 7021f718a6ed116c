"""Samples over time: the :class:`Track` type, frame times, resampling and clamping.

The data side of :mod:`runtime.tracks` (which owns the files, the mapping onto a package and
the dispatch over track formats): the modules that make tracks (:mod:`runtime.mpeg4.basis`,
:mod:`runtime.lipsync.phonemes`, :mod:`runtime.lipsync.coarticulation`) import from here, so none of them needs the
file readers and the readers can call all of them. Import from :mod:`runtime.tracks`, which
re-exports every name here.

Only numpy and the standard library are used here (the runtime's layering rule).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from runtime.limits import check_frame_count

RESAMPLE_METHODS = ("linear", "cubic")

__all__ = ["RESAMPLE_METHODS", "ClampWarning", "Track", "clamp", "clamp_values", "frame_times", "resample"]


class ClampWarning(UserWarning):
    """Values of a track were clamped to the parameter range."""


# eq=False: field-wise == on numpy arrays would raise; compare arrays explicitly.
@dataclass(frozen=True, eq=False)
class Track:
    """Parameter samples over time.

    Parameters
    ----------
    times : (N,) float64 array
        Sample times in seconds, non-negative and strictly increasing, N >= 1.
    values : (N, P) float64 array
        ``values[i, k]`` is parameter ``parameters[k]`` at ``times[i]``, SD units; finite.
    parameters : tuple of str
        P distinct parameter names.
    """

    times: np.ndarray
    values: np.ndarray
    parameters: tuple

    def __post_init__(self):
        times = np.array(self.times, dtype=np.float64)
        values = np.array(self.values, dtype=np.float64)
        parameters = tuple(str(p) for p in self.parameters)
        if times.ndim != 1 or times.size == 0:
            raise ValueError(f"times must be a non-empty 1-D array, got shape {times.shape}")
        if values.ndim == 1 and len(parameters) == 1:
            values = values[:, None]
        if values.shape != (times.size, len(parameters)):
            raise ValueError(
                f"values must have shape (N={times.size}, P={len(parameters)}), got {values.shape}"
            )
        if len(set(parameters)) != len(parameters):
            raise ValueError(f"parameter names must be distinct, got {parameters}")
        if not np.all(np.isfinite(times)) or not np.all(np.isfinite(values)):
            raise ValueError("track times and values must be finite (found NaN or infinity)")
        if times[0] < 0:
            raise ValueError(f"track times must be >= 0, first time is {times[0]}")
        if times.size > 1 and not np.all(np.diff(times) > 0):
            k = int(np.argmin(np.diff(times) > 0)) + 1
            raise ValueError(
                f"track times must increase strictly: times[{k}] = {times[k]} "
                f"after times[{k - 1}] = {times[k - 1]}"
            )
        times.setflags(write=False)
        values.setflags(write=False)
        # frozen dataclass: normalised fields go in through object.__setattr__.
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "parameters", parameters)

    @property
    def duration(self):
        """Time of the last sample, seconds (playback starts at t = 0)."""
        return float(self.times[-1])

    @property
    def n_samples(self):
        """Number of samples N."""
        return int(self.times.size)

    def column(self, name):
        """Values of one parameter, ``(N,)`` float64 (read-only view)."""
        try:
            return self.values[:, self.parameters.index(name)]
        except ValueError:
            raise KeyError(f"track has no parameter {name!r}; it has {self.parameters}") from None

    def with_parameters(self, names):
        """The same track with columns ``names``, in that order.

        Parameters missing from this track are filled with 0.

        Parameters
        ----------
        names : sequence of str
            Target parameter names, e.g. a package's ``parameter_names``.

        Returns
        -------
        Track

        Raises
        ------
        ValueError
            If this track has a parameter that is not in ``names`` (it would be dropped).
        """
        names = tuple(names)
        unknown = [p for p in self.parameters if p not in names]
        if unknown:
            raise ValueError(f"track parameters {unknown} are not among {names}")
        values = np.zeros((self.n_samples, len(names)))
        for k, name in enumerate(names):
            if name in self.parameters:
                values[:, k] = self.values[:, self.parameters.index(name)]
        return Track(self.times, values, names)


# --------------------------------------------------------------------------------------------
# Resampling


def frame_times(duration, fps, *, max_frames=None):
    """Frame times ``k / fps`` for ``k = 0 .. floor(duration * fps)``.

    Parameters
    ----------
    duration : float
        Seconds, >= 0. The last frame is at or just before ``duration``.
    fps : float
        Frames per second, > 0.
    max_frames : int, optional
        Refuse more frames than this (default :data:`runtime.limits.MAX_FRAMES`), before
        allocating them.

    Returns
    -------
    (n,) float64 array, ``n = floor(duration * fps) + 1``.

    Raises
    ------
    runtime.limits.FrameLimitError
    """
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    if not (math.isfinite(duration) and duration >= 0):
        raise ValueError(f"duration must be a number >= 0, got {duration!r}")
    check_frame_count(duration * fps + 1, what=f"duration {duration:g} s at {fps:g} fps", max_frames=max_frames)
    # The small tolerance keeps 4.0 s * 25 fps = 100 frames intervals even when the
    # product rounds to 99.99999999.
    n = int(math.floor(duration * fps + 1e-9)) + 1
    return np.arange(n) / float(fps)


def _pchip_slopes(t, y):
    """Monotone tangents (Fritsch–Carlson) at the knots.

    Interior tangents are the weighted harmonic mean of the neighbouring secant slopes
    (Fritsch & Butland 1984, as in PCHIP), 0 where the slopes change sign or one is 0; end
    tangents are the one-sided secants. The Fritsch–Carlson (1980) condition
    ``a^2 + b^2 <= 9`` (a, b = tangent / secant at an interval's two ends) is then enforced,
    which is sufficient for the cubic to stay monotone, hence within its knot values, on
    every interval.

    t : (N,) increasing; y : (N, P). Returns (N, P).
    """
    h = np.diff(t)[:, None]
    delta = np.diff(y, axis=0) / h
    m = np.empty_like(y)
    m[0], m[-1] = delta[0], delta[-1]
    if len(t) > 2:
        d0, d1 = delta[:-1], delta[1:]
        h0, h1 = h[:-1], h[1:]
        w1, w2 = 2 * h1 + h0, h1 + 2 * h0
        same = (d0 * d1) > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            harmonic = (w1 + w2) / (w1 / d0 + w2 / d1)
        m[1:-1] = np.where(same, harmonic, 0.0)
    # Fritsch–Carlson step: flat intervals get flat ends; steep tangents are scaled down.
    flat = delta == 0
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(flat, 0.0, m[:-1] / delta)
        b = np.where(flat, 0.0, m[1:] / delta)
    r = a * a + b * b
    tau = np.where(r > 9.0, 3.0 / np.sqrt(np.where(r > 9.0, r, 1.0)), 1.0)
    left = np.where(flat, 0.0, tau * a * delta)
    right = np.where(flat, 0.0, tau * b * delta)
    # A knot is shared by two intervals: keep the smaller magnitude (both stay monotone).
    m[:-1] = np.where(np.abs(left) < np.abs(m[:-1]), left, m[:-1])
    m[1:] = np.where(np.abs(right) < np.abs(m[1:]), right, m[1:])
    return m


def _hermite(t, y, m, x):
    """Evaluate the piecewise cubic Hermite (knots t, values y, tangents m) at x in [t0, tN]."""
    i = np.clip(np.searchsorted(t, x, side="right") - 1, 0, len(t) - 2)
    h = (t[i + 1] - t[i])[:, None]
    s = ((x - t[i]) / (t[i + 1] - t[i]))[:, None]
    s2, s3 = s * s, s * s * s
    return (
        (2 * s3 - 3 * s2 + 1) * y[i]
        + (s3 - 2 * s2 + s) * h * m[i]
        + (-2 * s3 + 3 * s2) * y[i + 1]
        + (s3 - s2) * h * m[i + 1]
    )


def resample(track, fps, *, method="linear", duration=None, max_frames=None):
    """Sample a track at the frame times ``0, 1/fps, 2/fps, ...``.

    Parameters
    ----------
    track : Track
    fps : float
        Output frame rate, frames per second.
    method : {'linear', 'cubic'}
        ``'linear'``: piecewise linear. ``'cubic'``: monotone piecewise cubic Hermite
        (Fritsch–Carlson); it passes through every sample, reproduces linear data exactly
        and never overshoots: between two samples it stays between their values.
    duration : float, optional
        Seconds to cover; default ``track.duration``. Frames are ``k / fps`` for
        ``k = 0 .. floor(duration * fps)`` (:func:`frame_times`). Outside the track's time
        span the nearest sample's value holds.
    max_frames : int, optional
        Refuse more output frames than this (default :data:`runtime.limits.MAX_FRAMES`).

    Returns
    -------
    Track
        ``floor(duration * fps) + 1`` samples, same parameters.
    """
    if method not in RESAMPLE_METHODS:
        raise ValueError(f"method must be one of {RESAMPLE_METHODS}, got {method!r}")
    x = frame_times(track.duration if duration is None else duration, fps, max_frames=max_frames)
    t, y = track.times, track.values
    if track.n_samples == 1:
        return Track(x, np.repeat(y, x.size, axis=0), track.parameters)
    xc = np.clip(x, t[0], t[-1])
    if method == "linear":
        out = (
            np.stack([np.interp(xc, t, y[:, k]) for k in range(y.shape[1])], axis=1)
            if y.shape[1]
            else np.zeros((x.size, 0))
        )
    else:
        out = _hermite(t, y, _pchip_slopes(t, y), xc)
    return Track(x, out, track.parameters)


# --------------------------------------------------------------------------------------------
# Clamping


def clamp_values(values, lo, hi):
    """Values within ranges: the one range clamp of tracks, streams, head poses and ``--param``.

    Parameters
    ----------
    values : (..., P) float array
    lo, hi : float or (P,) float array
        Lower and upper bounds per column (SD units, degrees or mm as the column is).

    Returns
    -------
    clamped : (..., P) float64 array
    outside : (..., P) bool array, which values were out of range
    """
    values = np.asarray(values, dtype=np.float64)
    outside = (values < lo) | (values > hi)
    return np.clip(values, lo, hi), outside


def clamp(track, lo, hi, *, warn=True):
    """Clamp every parameter to its range.

    Parameters
    ----------
    track : Track
    lo, hi : float or (P,) float array
        Lower and upper bounds per parameter (SD units), e.g. ``[p.min for p in
        package.parameters]`` for a track ordered by the package's parameter names.
    warn : bool
        If values were clamped, issue one :class:`ClampWarning` whose message gives the count
        per parameter (the CLI shows it as one line). ``False`` only returns the count.

    Returns
    -------
    clamped : Track
    n_clamped : int
        Number of values (samples x parameters) that were outside ``[lo, hi]``.
    """
    p = len(track.parameters)
    lo = np.broadcast_to(np.asarray(lo, dtype=np.float64), (p,))
    hi = np.broadcast_to(np.asarray(hi, dtype=np.float64), (p,))
    if np.any(~np.isfinite(lo)) or np.any(~np.isfinite(hi)) or np.any(lo > hi):
        raise ValueError(f"bounds must be finite with lo <= hi, got lo={lo.tolist()}, hi={hi.tolist()}")
    values, outside = clamp_values(track.values, lo, hi)
    n = int(outside.sum())
    if n and warn:
        per = ", ".join(f"{name} {c}" for name, c in zip(track.parameters, outside.sum(axis=0)) if c)
        warnings.warn(
            f"clamped {n} of {track.values.size} track values to the parameter range ({per})",
            ClampWarning,
            stacklevel=2,
        )
    return Track(track.times, values, track.parameters), n
