"""The .fap format: golden files read, written back and read again identically; errors."""

from pathlib import Path

import numpy as np
import pytest

from runtime.mpeg4.fap_files import (FAP_COUNT, FAP_GEOMETRY, FAP_NAMES, FAP_UNITS, FapFormatError,
                               FapStream, fap_number, fap_text, read_fap, write_fap)

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
FAP_DIR = DATA / "mpeg4" / "fap"


def goldens(folder=FAP_DIR, pattern="*.fap"):
    if not folder.is_dir():
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"{folder} is absent (CI provides it)"))]
    return sorted(folder.glob(pattern))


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


def test_69_flag_mask_reads_flag_k_as_fap_k(tmp_path):
    # Greta's form: flag k is FAP k for k = 1..68, the 69th an unused trailing entry.
    p = _write(tmp_path, f"2.0 x 30 2\n{_mask(3, 5)} 0\n0 12 -3\n{_mask(3, 19)} 1\n1 7 40 99\n")
    s = read_fap(p)
    assert s.version == "2.0" and s.fps == 30.0
    assert np.flatnonzero(s.mask[0]).tolist() == [2, 4]                 # open_jaw, raise_b_midlip
    assert s.column(3)[0] == 12 and s.column(5)[0] == -3.0
    # a set 69th flag: its value is read and dropped, the others keep their FAPs
    assert np.flatnonzero(s.mask[1]).tolist() == [2, 18] and s.column(19)[1] == 40


def test_header_name_may_hold_spaces(tmp_path):
    p = _write(tmp_path, f"2.1 AU Interpolation_1111.fap 25 1\n{_mask(19, 20)} 0\n0 5 6\n")
    s = read_fap(p)
    assert (s.version, s.name, s.fps, s.n_frames) == ("2.1", "AU Interpolation_1111.fap", 25.0, 1)
    out = tmp_path / "back.fap"
    write_fap(s, out)
    assert read_fap(out).same_as(s)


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


# ------------------------------------------------------------------ the peers' dialects


def test_xface_multi_value_viseme_and_expression_read_and_write_back(tmp_path):
    text = (
        "2.1 Xface::FapFile 25 3\n"
        f"{_mask(1, 2, 3)}\n0 10 4 40 0 3 50 1 20 0 0 120\n"      # viseme 10/4 blend 40; anger 50 + joy 20
        f"{_mask(1, 3)}\n1 7 100\n"                                 # a one-value viseme (Greta's form)
        f"{_mask(2)}\n2 6 63 0 0 0 1\n"                             # surprise at full intensity
    )
    s = read_fap(_write(tmp_path, text))
    assert s.column(1).tolist() == [10, 7, 0] and s.column(2).tolist() == [3, 0, 6] and s.column(3)[0] == 120
    np.testing.assert_array_equal(s.viseme[0], [10, 4, 40, 0])
    assert np.isnan(s.viseme[1:]).all()
    np.testing.assert_array_equal(s.expression[[0, 2]], [[3, 50, 1, 20, 0, 0], [6, 63, 0, 0, 0, 1]])
    assert np.isnan(s.expression[1]).all()
    out = tmp_path / "back.fap"
    write_fap(s, out)
    assert read_fap(out).same_as(s)
    assert out.read_text().splitlines()[2] == "0 10 4 40 0 3 50 1 20 0 0 120"


def test_a_value_line_of_neither_form_names_both_counts(tmp_path):
    p = _write(tmp_path, f"2.1 x 25 1\n{_mask(1, 3)}\n0 1 2 3\n")
    with pytest.raises(FapFormatError, match=r"2 or 5 values \(FAP 1 as 4 values, FAP 2 as 6") as info:
        read_fap(p)
    assert info.value.line == 3


def test_greta_form_writes_69_flags_of_integers_and_reads_back_identically(tmp_path):
    mask = np.zeros((2, FAP_COUNT), bool)
    mask[:, [0, 2, 18, 49]] = True
    values = np.where(mask, [[3] + [0] * 67], 0.0) + np.where(mask, np.arange(FAP_COUNT) * 10.0, 0.0)
    s = FapStream(fps=25, mask=mask, values=values, frames=[0, 4], name="AU Interpolation_1.fap")
    out = tmp_path / "g.fap"
    write_fap(s, out, form="greta")
    lines = out.read_text().splitlines()
    assert lines[0] == "2.1 AU Interpolation_1.fap 25 2"
    assert len(lines[1].split()) == 69 and lines[1].split()[-1] == "0"
    assert lines[2] == "0 3 20 180 490"
    assert read_fap(out).same_as(s)
    with pytest.raises(FapFormatError, match="integers only.*FAP 1 \\(viseme\\) of frame 0 is 0.5"):
        write_fap(FapStream(fps=25, mask=mask, values=np.where(mask, 0.5, 0)), out, form="greta")
    multi = read_fap(_write(tmp_path, f"2.1 x 25 1\n{_mask(1)}\n0 1 2 30 0\n"))
    with pytest.raises(FapFormatError, match="FAP 1 \\(viseme\\) as 4 values"):
        write_fap(multi, out, form="greta")
    assert read_fap(out).same_as(s)  # a refused write leaves the file as it was


def test_greta_form_says_what_it_leaves_out(tmp_path):
    from runtime.mpeg4.fap_files import FapFormWarning

    labelled = read_fap(_write(tmp_path, f"# made by hand\n2.1 x 25 1\n# anger\n{_mask(3)}\n0 5\n"))
    with pytest.warns(FapFormWarning, match="2 comments and frame labels left out"):
        write_fap(labelled, tmp_path / "g.fap", form="greta")


PEERS = DATA / "mpeg4" / "peers"


@pytest.mark.data
@pytest.mark.parametrize("path", goldens(PEERS, "*/*.fap"), ids=lambda p: getattr(p, "name", "absent"))
def test_every_peer_file_reads_and_writes_back(path, tmp_path):
    s = read_fap(path)
    header = path.read_text().splitlines()[0].split()
    assert s.name == " ".join(header[1:-2]) and s.n_frames == int(header[-1])
    for form in ("mpeg4", "greta"):
        out = tmp_path / f"{form}.fap"
        write_fap(s, out, form=form)
        assert read_fap(out).same_as(s)
    if path.parent.name == "greta":
        # our Greta form is Greta's own text (it ends its lines with a space)
        ours = (tmp_path / "greta.fap").read_text().splitlines()
        assert ours == [line.rstrip() for line in path.read_text().splitlines() if line.strip()]


@pytest.mark.data
def test_greta_masks_read_flag_k_as_fap_k():
    path = PEERS / "greta" / "AU Interpolation_1111.fap"
    if not path.is_file():
        pytest.skip(f"{path} is absent (CI provides it)")
    s = read_fap(path)
    # the eyelids, 19-22 (close_t_l_eyelid ... close_b_r_eyelid), not 18-21
    assert [FAP_NAMES[n] for n in np.flatnonzero(s.mask[0])] == [
        "close_t_l_eyelid", "close_t_r_eyelid", "close_b_l_eyelid", "close_b_r_eyelid"]
    welcome = read_fap(PEERS / "greta" / "1-Welcome_1.fap")
    assert np.flatnonzero(welcome.mask[0]).tolist() == [0] and welcome.column("viseme")[0] == 0
