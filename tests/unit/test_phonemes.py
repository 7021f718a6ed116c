"""Phoneme timing files -> viseme segments -> coarticulated alpha tracks."""

from pathlib import Path

import numpy as np
import pytest

from runtime.package import PARAMETER_NAMES, ConformationPackage, Parameter
from runtime.lipsync.phonemes import (MPEG4_VISEMES, VISEME_TABLE, PhonemeFormatError, phoneme_track,
                              read_phonemes, segments_track, viseme_table)

SPEECH = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mpeg4" / "speech"


def _speech(name):
    p = SPEECH / name
    if not p.is_file():
        pytest.skip(f"{p} is absent (CI provides it)")
    return p


def test_every_mpeg4_viseme_has_an_entry():
    assert sorted(MPEG4_VISEMES) == list(range(15))
    for _, entry in MPEG4_VISEMES.values():
        assert entry in VISEME_TABLE


def test_tsv_times_and_gaps(tmp_path):
    p = tmp_path / "a.tsv"
    p.write_text("0.10\t0.30\tm\n0.30\t0.50\taa\n0.70\t0.80\tp\n")
    segs = read_phonemes(p)
    assert [(s.phoneme, s.viseme) for s in segs] == [
        ("sil", "rest"), ("m", "bilabial"), ("aa", "open"), ("sil", "rest"), ("p", "bilabial"), ("sil", "rest")]
    assert segs[0].start == 0.0 and segs[1].start == pytest.approx(0.1) and segs[3].end == pytest.approx(0.7)
    for a, b in zip(segs, segs[1:]):
        assert a.end == pytest.approx(b.start)  # contiguous
    track = segments_track(segs, fps=100)
    lip_open = track.column("lip_open")
    assert lip_open[20] < -1.0        # inside the m: lips closed
    assert lip_open[40] > 0.5         # inside the aa: lips apart (the m still pulls)
    assert abs(lip_open[2]) < 0.5     # leading rest: near neutral (the m is anticipated)


def test_english_file_lip_syncs():
    path = _speech("demoEnglish.txt")
    segs = read_phonemes(path)
    # first unit "g 0.22 0.073708": 0.22 s of pause, then g
    assert segs[0].viseme == "rest" and segs[0].end == pytest.approx(0.22)
    assert segs[1].phoneme == "g" and segs[1].end == pytest.approx(0.22 + 0.073708)
    track = phoneme_track(path, fps=25)
    assert track.parameters == PARAMETER_NAMES
    assert track.duration > 3.6 and np.all(np.abs(track.values) <= 3.0)
    assert np.abs(np.diff(track.values, axis=0)).max() < 1.0  # smooth at 25 fps
    for s in segs:
        if s.phoneme == "m":  # both m's close the lips
            assert track.column("lip_open")[int(round((s.start + s.end) / 2 * 25))] < -0.5, s


def test_pinyin_syllables_split_into_initial_and_final():
    segs = read_phonemes(_speech("demoPutonghua.txt"))
    zhei = [s for s in segs if s.phoneme == "zhei"]
    assert [s.viseme for s in zhei] == ["postalveolar", "mid", "spread"]
    assert zhei[0].end - zhei[0].start == pytest.approx(0.35 * 0.291)


def test_package_viseme_frames_override_targets():
    pkg = ConformationPackage(
        speaker="s", mean=np.zeros((3, 3), np.float32), basis=np.zeros((6, 3, 3), np.float32),
        faces=np.array([[0, 1, 2]], np.int32), uv=np.zeros((3, 2), np.float32),
        parameters=[Parameter(n) for n in PARAMETER_NAMES],
        provenance={"visemes": {"1": {"lip_open": -2.5}, "open": {"jaw_open": 2.5}}})
    table = viseme_table(pkg)
    assert table["bilabial"]["targets"] == {"lip_open": -2.5}
    assert table["open"]["targets"] == {"jaw_open": 2.5}
    assert VISEME_TABLE["bilabial"]["targets"]["lip_open"] == -1.5  # defaults untouched


@pytest.mark.parametrize("text, line, words", [
    ("g 0.1\n", 1, "3"),
    ("# c\nxx 0 0.1\n", 2, "unknown phoneme"),
    ("g 0 -1\n", 1, ">= 0"),
    ("g 0 abc\n", 1, "number"),
    ("", None, "found none"),
])
def test_errors(tmp_path, text, line, words):
    p = tmp_path / "bad.txt"
    p.write_text(text)
    with pytest.raises(PhonemeFormatError) as info:
        read_phonemes(p)
    assert info.value.line == line and words in str(info.value)
