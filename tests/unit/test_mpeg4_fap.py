"""The .fap format: golden files read, written back and read again identically; errors."""

from pathlib import Path

import numpy as np
import pytest

from runtime.mpeg4_fap import (FAP_COUNT, FAP_GEOMETRY, FAP_NAMES, FAP_UNITS, FapFormatError,
                               FapStream, fap_number, fap_text, read_fap, write_fap)

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
FAP_DIR = DATA / "mpeg4" / "fap"


def goldens():
    if not FAP_DIR.is_dir():
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"{FAP_DIR} is absent (CI provides it)"))]
    return sorted(FAP_DIR.glob("*.fap"))


@pytest.mark.data
@pytest.mark.parametrize("path", goldens(), ids=lambda p: getattr(p, "name", "absent"))
def test_golden_round_trip(path, tmp_path):
    stream = read_fap(path)
    out = tmp_path / path.name
    write_fap(stream, out)
    again = read_fap(out)
    assert again.same_as(stream)
    # and a second write is byte-identical to the first
    out2 = tmp_path / ("2" + path.name)
    write_fap(again, out2)
    assert out.read_bytes() == out2.read_bytes()


@pytest.mark.data
def test_basic_emotion_content():
    path = FAP_DIR / "basic_emotion.fap"
    if not path.is_file():
        pytest.skip(f"{path} is absent (CI provides it)")
    s = read_fap(path)
    assert (s.version, s.name, s.fps, s.n_frames) == ("2.1", "Xface::FapFile", 25.0, 13)
    np.testing.assert_array_equal(s.frames, np.arange(13))
    # frame 0: FAPs 4 5 8 9 10 11 51 52 55 56 57 58 all 10 (from the file's first two lines)
    set0 = [4, 5, 8, 9, 10, 11, 51, 52, 55, 56, 57, 58]
    assert np.flatnonzero(s.mask[0]).tolist() == [n - 1 for n in set0]
    assert s.values[0, [n - 1 for n in set0]].tolist() == [10.0] * 12
    # frame 1 sets FAPs 4.. (not 3): lower_t_midlip -154.8 first, raise_b_midlip -44.8 second
    assert not s.mask[1, 2]
    assert s.column("lower_t_midlip")[1] == -154.8 and s.column(5)[1] == -44.8
    labelled = read_fap(FAP_DIR / "7_basic_emotion.fap")
    assert labelled.labels[0] == "anger" and labelled.n_frames == 7


def test_table_is_consistent():
    assert len(FAP_NAMES) == FAP_COUNT == len(FAP_UNITS)
    assert sorted(FAP_GEOMETRY) == list(range(3, 19)) + list(range(51, 61))
    assert fap_number("open_jaw") == 3 and fap_number("raise_r_cornerlip_o") == 60
    for n, g in FAP_GEOMETRY.items():
        assert g.name == FAP_NAMES[n - 1] and g.unit == FAP_UNITS[n]
        # outer-lip FAPs mirror the inner ones: same axis and sign, group 8 point
        if n >= 51:
            inner = FAP_GEOMETRY[n - 47]
            assert (g.axis, g.sign, g.unit) == (inner.axis, inner.sign, inner.unit), n
            assert g.fdp.startswith("8.")
    # directions: "left" is +x, "right" -x, up +y, down -y, forward +z
    assert (FAP_GEOMETRY[3].axis, FAP_GEOMETRY[3].sign) == (1, -1)
    assert (FAP_GEOMETRY[6].axis, FAP_GEOMETRY[6].sign) == (0, +1)
    assert (FAP_GEOMETRY[7].axis, FAP_GEOMETRY[7].sign) == (0, -1)
    assert (FAP_GEOMETRY[14].axis, FAP_GEOMETRY[14].sign) == (2, +1)
    assert FAP_UNITS[6] == "MW" and FAP_UNITS[3] == "MNS" and FAP_UNITS[48] == "AU"


def _write(tmp_path, text, name="s.fap"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _mask(*numbers, n=FAP_COUNT):
    return " ".join("1" if i + 1 in numbers else "0" for i in range(n))


def test_69_flag_mask_with_leading_null_fap(tmp_path):
    m69 = "1 " + _mask(3, 5)
    p = _write(tmp_path, f"2.0 x 30 1\n{m69}\n0 0 12.5 -3\n")
    s = read_fap(p)
    assert s.version == "2.0" and s.fps == 30.0
    assert np.flatnonzero(s.mask[0]).tolist() == [2, 4]
    assert s.column(3)[0] == 12.5 and s.column(5)[0] == -3.0


def test_write_is_atomic_and_exact(tmp_path):
    rng = np.random.default_rng(1)
    mask = rng.random((5, FAP_COUNT)) < 0.3
    values = np.where(mask, rng.normal(0, 100, (5, FAP_COUNT)), 0.0)
    mask[0, :2] = False
    values[0, 2], mask[0, 2] = 10.0, True
    s = FapStream(fps=25, mask=mask, values=values, frames=[0, 2, 3, 7, 9], labels=("a", "", "b\nc", "", ""))
    p = tmp_path / "w.fap"
    write_fap(s, p)
    assert read_fap(p).same_as(s)
    # integers are written as integers: frame 0's first value (FAP 3) is "10"
    lines = fap_text(s).split("\n")
    assert lines[1] == "# a" and lines[3].split()[:2] == ["0", "10"]
    assert [x.name for x in tmp_path.iterdir()] == ["w.fap"]


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("", None, "empty file"),
        ("3.0 x 25 1\n", 1, "version"),
        ("2.1 x 25\n", 1, "4 fields"),
        ("2.1 x -5 1\n", 1, "fps"),
        (f"2.1 x 25 1\n{_mask(3)} 0 0\n0 1\n", 2, "68 flags"),
        (f"2.1 x 25 1\n{_mask(3).replace('1', '2')}\n0 1\n", 2, "flags 0 or 1"),
        (f"2.1 x 25 1\n{_mask(3, 4)}\n0 1\n", 3, "2 values"),
        (f"2.1 x 25 1\n{_mask(3)}\n0 abc\n", 3, "expected a number"),
        (f"2.1 x 25 1\n{_mask(3)}\n0 nan\n", 3, "finite"),
        (f"2.1 x 25 2\n{_mask(3)}\n1 1\n{_mask(3)}\n1 2\n", 5, "increasing"),
        (f"2.1 x 25 2\n{_mask(3)}\n0 1\n", None, "announces 2 frames"),
        (f"2.1 x 25 1\n{_mask(3)}\n", 2, "no value line"),
    ],
)
def test_errors_name_the_line(tmp_path, text, line, words):
    p = _write(tmp_path, text)
    with pytest.raises(FapFormatError) as info:
        read_fap(p)
    assert info.value.line == line
    assert words in str(info.value) and str(p) in str(info.value)
