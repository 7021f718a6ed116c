"""A speech track made for a speaker fits it: no clamping and no note when that speaker plays it."""
import warnings

import numpy as np

from runtime.package import load_package
from runtime.pose import EYE_CHANNELS
from runtime.tracks.mapping import clamp_to_package
from speech.espeak import synthesise
from talkinghead.inputs import mouth_package, phones_track, playable_on


def _example_track():
    package = load_package("example")
    synthesis = synthesise("Hello! I am a talking head. Bob's mother fed me a warm bowl of soup.")
    track = phones_track(synthesis.phones, package, mouth_package(package, where="example", report=lambda _: None), 25.0)
    return package, track


def test_the_track_lies_within_the_speakers_ranges_and_carries_the_eye_channels():
    package, track = _example_track()
    for parameter in package.parameters:
        column = track.column(parameter.name)
        assert parameter.min - 1e-12 <= column.min() and column.max() <= parameter.max + 1e-12, parameter.name
    assert set(EYE_CHANNELS) <= set(track.parameters)          # --track writes them for any speaker
    assert track.column("blink").max() == 1.0                  # 4.4 s of speech: at least one full blink
    _, clamped = clamp_to_package(track, package, warn=False)
    assert clamped == 0


def test_a_speaker_without_eyes_plays_it_without_them_and_without_a_note():
    package, track = _example_track()
    played = playable_on(track, package)
    assert not set(EYE_CHANNELS) & set(played.parameters)
    np.testing.assert_array_equal(played.values, track.values[:, :len(played.parameters)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        from runtime.tracks.mapping import map_to_package, on_package

        assert on_package(played, package)
        map_to_package(played, package)
