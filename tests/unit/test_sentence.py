"""The built-in demo sentence: long enough, in range, smooth, and the mouth really moves."""

import numpy as np
import pytest

from runtime.package import PARAMETER_NAMES
from runtime.lipsync.coarticulation import PHONEME_VISEME, VISEMES, sentence_segments, sentence_track


@pytest.fixture(scope="module")
def demo():
    return sentence_track("demo", fps=25)


def test_duration_and_frame_grid(demo):
    assert demo.duration >= 4.5
    assert demo.parameters == PARAMETER_NAMES
    np.testing.assert_allclose(np.diff(demo.times), 1 / 25)
    assert demo.times[0] == 0.0


def test_values_in_range_and_rest_at_both_ends(demo):
    assert np.all(np.abs(demo.values) <= 3.0)
    # ~0.3 s of neutral face at the start and the end (all parameters near 0).
    assert np.abs(demo.values[:3]).max() < 0.05
    assert np.abs(demo.values[-3:]).max() < 0.05


def test_smooth(demo):
    # No parameter jumps by more than 1 SD between two frames at 25 fps (a viseme target
    # switched on without coarticulation would jump by up to 3.5 SD).
    assert np.abs(np.diff(demo.values, axis=0)).max() < 1.0


def test_mouth_opens_and_closes(demo):
    lip_open = demo.column("lip_open")
    # Closures (b, m, p) and open vowels both reached, repeatedly.
    assert lip_open.min() < -1.0 and lip_open.max() > 1.0
    opened = lip_open > 0.5
    closed = lip_open < -0.5
    # count closed -> open transitions
    state, transitions = None, 0
    for o, c in zip(opened, closed):
        if o and state == "closed" or c and state == "open":
            transitions += 1
        state = "open" if o else "closed" if c else state
    assert transitions >= 6
    assert demo.column("jaw_open").max() > 1.0
    # rounding (w, ow, uw) and spreading (iy) both show
    assert demo.column("lip_round").max() > 1.0 and demo.column("lip_round").min() < -1.0


def test_bilabials_close_the_lips(demo):
    for seg in sentence_segments("demo"):
        if seg.viseme == "bilabial":
            centre = int(round((seg.start + seg.end) / 2 * 25))
            assert demo.column("lip_open")[centre] < -0.7, seg


def test_segments_are_contiguous_and_tables_consistent():
    segments = sentence_segments("demo")
    assert segments[0].viseme == "rest" and segments[-1].viseme == "rest"
    assert segments[0].end - segments[0].start == pytest.approx(0.3)
    for a, b in zip(segments, segments[1:]):
        assert a.end == pytest.approx(b.start)
    assert set(PHONEME_VISEME.values()) <= set(VISEMES)
    for entry in VISEMES.values():
        assert set(entry["targets"]) <= set(PARAMETER_NAMES)
        assert set(entry["dominance"]) <= set(PARAMETER_NAMES) | {"default"}


def test_phoneme_string_and_unknown_phoneme():
    track = sentence_track("m aa m aa", fps=50)
    assert track.duration == pytest.approx(0.3 + 2 * 0.09 + 2 * 0.16 + 0.3, abs=0.02)
    with pytest.raises(ValueError, match="'xx'"):
        sentence_track("m xx aa")
