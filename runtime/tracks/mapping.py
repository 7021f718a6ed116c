"""Tracks on packages: a track's channels put on a speaker's parameters, and clamped to their ranges."""

from __future__ import annotations

import warnings

import numpy as np

from runtime.parameters import ParameterWarning, ignored_note, sort_names
from runtime.pose import EYE_CHANNELS, EYE_RANGES, HEAD_CHANNELS, HEAD_RANGES, eye_channels
from runtime.tracks.timeline import Track, clamp

__all__ = ["clamp_to_package", "map_to_package", "on_package"]



def map_to_package(track, package, *, strict=False, where=""):
    """Put a track on a package's parameters (the documented way to play any track anywhere).

    Parameters
    ----------
    track : Track
        Any channels: articulation parameters, head-pose channels, eye channels.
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
        head-pose channels in :data:`HEAD_CHANNELS` order, then its eye channels that the
        package's organs follow in :data:`EYE_CHANNELS` order (on a speaker without eyes they
        are left out with the same one-line warning).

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
    used, ignored = sort_names(moving, names, speaker=package.speaker, strict=strict, eyes=eye_channels(package),
                               where=str(where))
    sort_names(track.parameters, names)  # a name no speaker has is an error even when it is 0
    if ignored:
        warnings.warn(ignored_note(ignored, package.speaker), ParameterWarning, stacklevel=2)
    head = tuple(h for h in HEAD_CHANNELS + EYE_CHANNELS if h in used)
    columns = names + head
    values = np.zeros((track.n_samples, len(columns)))
    for k, name in enumerate(columns):
        if name in track.parameters:
            values[:, k] = track.column(name)
    return Track(track.times, values, columns)


def on_package(track, package):
    """True when ``track`` is already on ``package``'s parameters, as :func:`map_to_package`
    leaves it (its names in order, then head-pose channels in :data:`HEAD_CHANNELS` order, then
    eye channels the package follows), so a caller given a mapped track (the CLI's readers map
    on reading) does not map it again."""
    names = tuple(package.parameter_names)
    head = track.parameters[len(names):]
    eyes = eye_channels(package)
    return track.parameters[:len(names)] == names and \
        head == tuple(h for h in HEAD_CHANNELS + EYE_CHANNELS if h in head) and \
        all(h in eyes for h in head if h in EYE_CHANNELS)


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
    ranges.update(EYE_RANGES)
    lo = [ranges[name][0] for name in track.parameters]
    hi = [ranges[name][1] for name in track.parameters]
    return clamp(track, lo, hi, warn=warn)
