"""Articulation on the phantom: bilabials close the lips, labiodentals reach the teeth, vowels shape."""

import numpy as np
import pytest

from conformation.phantom.head import phantom_package
from conformation.phantom.fdp import with_mpeg4
from runtime.lipsync.contacts import CONTACTS, REST, apply_contacts, has_contacts
from runtime.package import PARAMETER_NAMES
from runtime.lipsync.phonemes import phone_segments, read_phonemes, segments_track, write_phonemes
from runtime.lipsync.coarticulation import coarticulate
from speech.espeak import synthesise

VOWELS = {"open", "mid", "spread", "rounded", "round_close", "open_round", "schwa"}


@pytest.fixture(scope="module")
def phantom():
    return with_mpeg4(phantom_package(0, texture_size=64))


def _lips(package, alpha):
    """(N, 3) vector from FDP 2.3 to FDP 2.2 (inner lower to inner upper lip midpoint), mm."""
    i = [package.fdp["2.2"], package.fdp["2.3"]]
    points = package.mean[i][None] + np.einsum("nk,kvc->nvc", np.atleast_2d(alpha), package.basis[:, i])
    return points[:, 0] - points[:, 1]


def _at_midpoints(segments, package):
    track = segments_track(segments, fps=200, package=package)
    mids = np.array([(s.start + s.end) / 2 for s in segments])
    return np.stack([np.interp(mids, track.times, track.values[:, k]) for k in range(track.values.shape[1])], axis=1)


def _bilabial_ratio(segments, package):
    alpha = _at_midpoints(segments, package)
    gap = np.linalg.norm(_lips(package, alpha), axis=1)
    bilabial = np.array([s.viseme == "bilabial" for s in segments])
    vowel = np.array([s.viseme in VOWELS for s in segments])
    return gap[bilabial].max() / np.median(gap[vowel]), alpha


def test_contacts_meet_their_conditions_exactly(phantom):
    assert has_contacts(phantom)
    segments = phone_segments([(0.0, 0.3, "sil"), (0.3, 0.45, "aa"), (0.45, 0.52, "m"), (0.52, 0.7, "aa"),
                               (0.7, 0.78, "f"), (0.78, 0.95, "aa")])
    mids = np.array([(s.start + s.end) / 2 for s in segments])
    blended = coarticulate(segments, mids, names=PARAMETER_NAMES)
    corrected = apply_contacts(blended, mids, segments, phantom, names=PARAMETER_NAMES)
    lips = _lips(phantom, corrected)
    rest = _lips(phantom, np.zeros((1, len(PARAMETER_NAMES))))[0]
    for (a, b, axis, value) in CONTACTS["bilabial"]:
        if value == REST:                                           # no sideways shear
            assert lips[2, axis] == pytest.approx(rest[axis], abs=0.5)
        else:
            assert lips[2, axis] == pytest.approx(value, abs=1e-6)  # the m: lips meet
    for (a, b, axis, value) in CONTACTS["labiodental"]:
        assert lips[4, axis] == pytest.approx(value, abs=1e-6)      # the f: lower lip at the teeth
    assert _lips(phantom, blended)[2, 1] > 1.0                      # the blend alone leaves them apart
    # The open vowels around stay open, and the correction is the smallest change that does it.
    assert lips[1, 1] > 8.0 and lips[3, 1] > 8.0
    assert np.abs(corrected[2] - blended[2]).max() < 2.0


@pytest.mark.data
def test_bilabials_close_on_the_demo_phoneme_file(shared_data, phantom):
    segments = read_phonemes(shared_data / "mpeg4" / "speech" / "demoEnglish.txt")
    ratio, _ = _bilabial_ratio(segments, phantom)
    assert ratio <= 0.30
    track = segments_track(segments, fps=25, package=phantom)
    assert np.abs(np.diff(track.values, axis=0)).max() < 1.0       # still smooth at 25 fps


def test_synthesised_speech_closes_rounds_and_opens(phantom):
    synthesis = synthesise("Bob bought a bottle of milk and a box of biscuits.")
    segments = phone_segments(synthesis.phones)
    alpha = _at_midpoints(segments, phantom)
    lips = _lips(phantom, alpha)
    for s, gap in zip(segments, lips):
        if s.viseme == "bilabial":
            assert abs(gap[1]) < 0.05 and abs(gap[2]) < 0.05, s  # lips meet vertically and in depth
    jaw, rounding = PARAMETER_NAMES.index("jaw_open"), PARAMETER_NAMES.index("lip_round")
    by_phone = {}
    for s, a in zip(segments, alpha):
        by_phone.setdefault(s.phoneme, []).append(a)
    assert np.median([a[jaw] for a in by_phone["aa"]]) > 1.0        # open vowels open the jaw
    assert np.median([a[rounding] for a in by_phone["ao"] + by_phone.get("uw", [])]) > 1.0  # rounded round
    assert np.median([a[rounding] for a in by_phone["ih"]]) < -0.5  # spread vowels spread


def test_timings_round_trip(tmp_path):
    phones = [(0.0, 0.21, "sil"), (0.21, 0.3, "m"), (0.3, 0.42, "aa"), (0.5, 0.61, "p")]
    path = tmp_path / "t.tsv"
    write_phonemes(phones, path)
    assert path.read_text().splitlines()[1] == "0.210\t0.300\tm"
    segments = read_phonemes(path)
    assert [(s.phoneme, s.viseme) for s in segments] == [
        ("sil", "rest"), ("m", "bilabial"), ("aa", "open"), ("sil", "rest"), ("p", "bilabial"), ("sil", "rest")]
    assert [s.start for s in segments] == pytest.approx([0.0, 0.21, 0.3, 0.42, 0.5, 0.61])
    assert [s.start for s in phone_segments(phones)] == pytest.approx([s.start for s in segments])
    with pytest.raises(ValueError, match="phone 'm'"):
        phone_segments([(0.0, 0.3, "sil"), (0.2, 0.4, "m")])
