"""Parameter names: a speaker's own, absent on this speaker, unknown; alpha from {name: value}."""

import numpy as np
import pytest

from runtime.errors import InputError
from runtime.parameters import (EYE_CHANNELS, HEAD_CHANNELS, PARAMETER_NAMES, ParameterError, alpha_vector, ignored_note,
                                known_names, sort_names)

FIVE = PARAMETER_NAMES[:5]


def test_known_names_are_the_speakers_then_the_standard_then_the_head():
    assert known_names(("tongue_tip", "jaw_open")) == ("tongue_tip", "jaw_open") + tuple(
        n for n in PARAMETER_NAMES if n != "jaw_open") + HEAD_CHANNELS + EYE_CHANNELS
    assert known_names() == PARAMETER_NAMES + HEAD_CHANNELS + EYE_CHANNELS


def test_sort_names_tells_absent_from_unknown():
    used, ignored = sort_names(["lip_open", "larynx", "head_yaw"], FIVE, speaker="s")
    assert used == ["lip_open", "head_yaw"] and ignored == ["larynx"]
    # without head-pose playback the head channels are absent too, not unknown
    assert sort_names(["head_yaw"], FIVE, head=False) == ([], ["head_yaw"])
    with pytest.raises(ParameterError, match="unknown parameter 'larnyx': expected one of jaw_open"):
        sort_names(["larnyx"], FIVE)
    with pytest.raises(ParameterError, match="'larynx' is not a parameter of speaker 's' \\(it has jaw_open"):
        sort_names(["larynx"], FIVE, speaker="s", strict=True)
    # a speaker's own extra parameter is used, not unknown
    assert sort_names(["tongue_tip"], FIVE + ("tongue_tip",)) == (["tongue_tip"], [])


def test_the_note_names_the_channels_and_the_speaker():
    assert ignored_note(["larynx"], "facecap-session") == (
        "larynx: not a parameter of speaker 'facecap-session'; ignored")
    assert ignored_note(["larynx", "head_yaw"], None) == "larynx, head_yaw: not parameters of this speaker; ignored"


def test_alpha_vector_orders_fills_and_refuses():
    np.testing.assert_array_equal(alpha_vector({"lip_open": 2, "jaw_open": -1.5}, FIVE), [-1.5, 0, 2, 0, 0])
    with pytest.raises(ParameterError, match="not a parameter"):
        alpha_vector({"larynx": 1}, FIVE)
    ignored = set()
    np.testing.assert_array_equal(alpha_vector({"larynx": 1, "lip_round": 1}, FIVE, strict=False, ignored=ignored),
                                  [0, 1, 0, 0, 0])
    assert ignored == {"larynx"}
    for bad in (float("nan"), "1", True, None):
        with pytest.raises(ParameterError, match="lip_open: expected a finite number"):
            alpha_vector({"lip_open": bad}, FIVE)


def test_one_error_type_for_both_kinds_of_caller():
    with pytest.raises(ParameterError) as info:
        alpha_vector({"smile": 1}, FIVE, where="--param")
    error = info.value
    # a KeyError for mapping-style callers, a ValueError/InputError for the CLI and the renderer
    assert isinstance(error, KeyError) and isinstance(error, ValueError) and isinstance(error, InputError)
    assert str(error).startswith("--param: unknown parameter 'smile'")  # a sentence, not a quoted key


def test_head_pose_is_clamped_to_a_turn_and_a_metre():
    from runtime.parameters import clamp_head_pose

    clamped, outside = clamp_head_pose([190.0, -10.0, -400.0, 2e300, 0.0, -1000.5])
    np.testing.assert_array_equal(clamped, [180.0, -10.0, -180.0, 1000.0, 0.0, -1000.0])
    assert outside.tolist() == [True, False, True, True, False, True]
