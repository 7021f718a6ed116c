"""The track readers ``play``, ``convert``, ``export``, ``say`` and ``batch`` share.

A track comes out of here on the package's parameters (:func:`runtime.tracks.map_to_package`,
through :func:`runtime.tracks.read_any_track`), so playback plays it as it is: a track is put on a
package once. Not a command module: ``batch``'s workers import it as the commands do.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from runtime.errors import InputError

__all__ = ["ConvertError", "frames_of", "mouth_package", "mpeg4_package", "phones_track", "playable_on",
           "read_any_track", "read_play_input"]


class ConvertError(InputError):
    """A conversion the user asked for cannot be done (format, missing --package)."""


def mpeg4_package(package):
    """The package, for a ``.fap`` stream: it must carry its own FDP points (a build measures
    them on the speaker); a package without them is refused rather than given guessed ones."""
    if not package.fdp:
        raise ConvertError(f"package {package.speaker!r} has no MPEG-4 feature points (manifest 'fdp'): a .fap "
                           "stream cannot be mapped onto it; rebuild it with `talkinghead build`, which measures them")
    return package


@contextlib.contextmanager
def frames_of(path):
    """A frame-count limit met in the block names ``path``, the input whose duration asked for the
    frames (``track.csv: duration 1e+09 s at 25 fps is ... frames, over the limit``)."""
    from runtime.limits import FrameLimitError

    try:
        yield
    except FrameLimitError as error:
        if path is None or str(error).startswith(str(path)):
            raise
        raise FrameLimitError(f"{path}: {error}") from None


def read_any_track(path, *, package=None, fps=25.0, strict=False, max_frames=None):
    """:func:`runtime.tracks.read_any_track`; a ``.fap`` needs a package with FDP points
    (:func:`mpeg4_package`)."""
    from runtime.tracks import FAP_SUFFIX
    from runtime.tracks import read_any_track as read

    if Path(path).suffix.lower() == FAP_SUFFIX:
        if package is None:
            raise ConvertError(f"{path}: a .fap stream becomes a track through a package: give --package PKG")
        package = mpeg4_package(package)
    with frames_of(path):
        return read(path, package=package, fps=fps, strict=strict, max_frames=max_frames)


def read_play_input(path, *, package, fps=25.0, phonemes=False, audio=None, strict=False, max_frames=None):
    """The track ``play`` plays from ``path``, and how long its video lasts.

    Parameters
    ----------
    path : Path
        A track, a ``.fap`` stream or a phoneme timing file (see :func:`read_any_track`).
    package : ConformationPackage
    fps : float
    phonemes : bool
        ``path`` holds phoneme timings: with ``audio`` the video lasts as long as the longer of
        the two, since timings may end before the recording does.
    audio : Path, optional
    strict : bool
        Refuse track channels the package lacks (see :func:`runtime.tracks.map_to_package`).

    Returns
    -------
    track : runtime.tracks.Track
    duration : float or None
        Seconds of video; None for the track's own duration.
    """
    from runtime.tracks import PHONEME_SUFFIXES

    if phonemes and Path(path).suffix.lower() not in PHONEME_SUFFIXES:
        raise ConvertError(f"{path}: --phonemes: expected a phoneme timing file ({', '.join(PHONEME_SUFFIXES)}), "
                           f"found {Path(path).suffix or 'no suffix'!r}")
    track = read_any_track(path, package=package, fps=fps, strict=strict, max_frames=max_frames)
    if not phonemes or audio is None:
        return track, None
    from render.video import audio_duration

    return track, max(track.duration, audio_duration(audio))


def mouth_package(package, *, where, report=print):
    """The package with the mouth feature points the lip contacts need, or itself without them.

    Parameters
    ----------
    package : ConformationPackage
    where : str or Path
        The package's name, for the note.
    report : callable
        Given the note when no feature points can be found (``print``, ``warnings.warn``).
    """
    try:
        return mpeg4_package(package)
    except InputError as error:
        # No mouth corners to find the feature points from: the plain coarticulation still works.
        report(f"{where}: no mouth feature points ({error}); lips close by the viseme table alone")
        return package


def phones_track(phones, package, track_package, fps, *, max_frames=None, blinks=True, blink_seed=0):
    """The coarticulated track of timed phones in ``package``'s parameters (contacts from ``track_package``).

    With ``blinks`` (say, lipsync, demo and batch text jobs unless ``--no-blinks``) the track also
    carries blinks and small gaze shifts (:func:`runtime.lipsync.blinks.with_eye_motion`, seeded by
    ``blink_seed``, more blinks at the phones' pauses): the eye channels, on every speaker, so a
    written ``--track`` carries them; :func:`playable_on` leaves them out where the speaker it is
    played on has no eyes. Values lie within ``package``'s parameter ranges.
    """
    from runtime.lipsync.phonemes import phone_segments, segments_track
    from runtime.tracks.mapping import clamp_to_package

    segments = phone_segments(phones)
    track = segments_track(segments, fps=fps, package=track_package, names=package.parameter_names,
                           max_frames=max_frames)
    # The viseme targets are in SD units common to every speaker; where this speaker's range is
    # narrower (the example's jaw_advance) the track is made to fit it here, so playing the track
    # made for this speaker does not warn about values nobody asked for.
    track, _ = clamp_to_package(track, package, warn=False)
    if blinks:
        from runtime.lipsync.blinks import with_eye_motion

        track = with_eye_motion(track, phones, seed=blink_seed)
    return track


def playable_on(track, package):
    """``track`` without the eye channels ``package`` has no eyes for.

    A speech track carries blinks and gaze for any speaker it is written for (``--track``); the
    speaker it was made for, if it has no eyes, plays it without them and without the note a
    user's own track would get (the channels were not the user's).

    Parameters
    ----------
    track : Track, on ``package``'s parameters then head and eye channels
    package : ConformationPackage

    Returns
    -------
    Track
    """
    from runtime.pose import EYE_CHANNELS, eye_channels
    from runtime.tracks.timeline import Track

    followed = eye_channels(package)
    keep = [k for k, name in enumerate(track.parameters) if name not in EYE_CHANNELS or name in followed]
    if len(keep) == len(track.parameters):
        return track
    return Track(track.times, track.values[:, keep], tuple(track.parameters[k] for k in keep))
