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


def _full_coarticulation(segments, t, visemes=None):
    """The dominance model summed over every segment at every frame (the definition)."""
    from runtime.lipsync.coarticulation import _targets_and_dominance

    targets, dominance, rates = _targets_and_dominance(segments, PARAMETER_NAMES, visemes, 25.0)
    start = np.array([s.start for s in segments])
    end = np.array([s.end for s in segments])
    d = np.maximum(0.0, np.maximum(start[None, :] - t[:, None], t[:, None] - end[None, :]))
    log_d = np.log(dominance)[None] - rates[None] * d[:, :, None]
    D = np.exp(log_d - log_d.max(axis=1, keepdims=True))
    return np.einsum("isk,sk->ik", D, targets) / D.sum(axis=1)


def _random_speech(seconds, seed=0):
    """Timed viseme segments of random phones, with a few pauses, about ``seconds`` long."""
    from runtime.lipsync.phonemes import ARPABET_VISEMES, phone_segments

    rng = np.random.default_rng(seed)
    phones, t, names = [], 0.0, sorted(ARPABET_VISEMES)
    while t < seconds:
        d = rng.uniform(0.03, 0.25)
        phones.append((t, t + d, names[rng.integers(len(names))]))
        t += d + (rng.uniform(0.1, 1.0) if rng.random() < 0.05 else 0.0)
    return phone_segments(phones)


def test_windowed_coarticulation_equals_the_full_sum():
    from runtime.lipsync.phonemes import VISEME_TABLE
    from runtime.lipsync.coarticulation import coarticulate
    from runtime.tracks.timeline import frame_times

    demo_segments = sentence_segments("demo")
    t = frame_times(demo_segments[-1].end, 25.0)
    np.testing.assert_allclose(coarticulate(demo_segments, t), _full_coarticulation(demo_segments, t), atol=1e-9)
    segments = _random_speech(40.0)
    # More than one block of frames, and times out of order and beyond both ends.
    t = np.concatenate([frame_times(segments[-1].end, 25.0), [segments[-1].end + 3.0, -2.0, 7.3]])[::-1]
    windowed = coarticulate(segments, t, visemes=VISEME_TABLE)
    np.testing.assert_allclose(windowed, _full_coarticulation(segments, t, VISEME_TABLE), atol=1e-9)


def test_coarticulation_memory_does_not_grow_with_frames_times_segments():
    import tracemalloc

    from runtime.lipsync.phonemes import VISEME_TABLE
    from runtime.lipsync.coarticulation import coarticulate
    from runtime.tracks.timeline import frame_times

    # Two minutes at 25 fps: the full frames x segments x parameters array alone is ~170 MB.
    segments = _random_speech(120.0, seed=1)
    t = frame_times(segments[-1].end, 25.0)
    seen = []
    tracemalloc.start()
    try:
        values = coarticulate(segments, t, visemes=VISEME_TABLE, progress=lambda done, total: seen.append((done, total)))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert values.shape == (t.size, len(PARAMETER_NAMES)) and np.isfinite(values).all()
    assert peak < 30e6, f"peak {peak / 1e6:.0f} MB"
    # Progress in frames, ending at all of them.
    assert seen[-1] == (t.size, t.size) and len(seen) > 1
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)
