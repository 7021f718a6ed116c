"""The one rule for every output (talkinghead.outputs) and the CLI's words for hostile inputs."""

import errno
import os
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from runtime.errors import OutputError
from talkinghead.cli import main
from talkinghead.outputs import OutputClashError, outputs_together, refuse_clashes, same_file

TRACK = "time,jaw_open\n0,0\n0.04,1\n"


def run(argv, capsys):
    """Exit status and the one error line of ``talkinghead ARGV`` (no traceback)."""
    status = main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "warning:" not in line]
    assert len(lines) == 1 and ": error: " in lines[0], err
    return status, lines[0]


def parser_error(argv, capsys):
    """The message of an option the parser refuses (exit 2 before any work)."""
    with pytest.raises(SystemExit) as stop:
        main([str(a) for a in argv])
    assert stop.value.code == 2
    return capsys.readouterr().err.strip().splitlines()[-1]


def files(folder):
    return sorted(p.name for p in Path(folder).iterdir())


# ------------------------------------------------------------------------------- item 1: long text


def test_text_too_long_for_a_file_name_is_text(tmp_path, capsys):
    # 86 Chinese characters are 258 bytes, over a file name's 255: the output check took the
    # text for a possible input file and died of "File name too long".
    text = "你好" * 43
    status, line = run(["say", text, "-o", tmp_path / "x.avi"], capsys)
    assert status == 2 and "expected a video" in line and "too long" not in line
    status, line = run(["lipsync", tmp_path / "a.wav", "--text", text, "-o", tmp_path / "x.avi"], capsys)
    assert status == 2 and "expected a track, .fap or video" in line


def test_text_that_is_not_utf8_is_refused_in_words(tmp_path, capsys):
    # A byte 0xff in the argument reaches Python as the lone surrogate U+DCFF.
    status, line = run(["say", "hello \udcff world", "-o", tmp_path / "x.mp4"], capsys)
    assert status == 2 and line.endswith("TEXT: expected UTF-8 text, found byte 0xff at character 6")
    assert files(tmp_path) == []


# ------------------------------------------------------------------------------- item 9: outputs over inputs


def test_a_side_output_over_an_input_is_refused(tmp_path, capsys):
    transcript = tmp_path / "t.txt"
    transcript.write_text("hello there\n")
    status, line = run(["lipsync", tmp_path / "a.wav", "--transcript", transcript, "--timings", transcript,
                        "-o", tmp_path / "x.csv"], capsys)
    assert status == 2 and "the output is also an input (--transcript); writing it as --timings" in line
    assert transcript.read_text() == "hello there\n"


def test_track_side_outputs_over_inputs_and_each_other(tmp_path, capsys):
    package, mocap = tmp_path / "p.cpkg", tmp_path / "m.c3d"
    package.write_bytes(b"package"), mocap.write_bytes(b"capture")
    status, line = run(["track", package, mocap, "-o", tmp_path / "p.csv", "--fit-report", tmp_path / "p.csv"], capsys)
    assert status == 2 and "-o and --fit-report name the same file: give each output its own name" in line
    for victim, name in ((mocap, "MOCAP"), (package, "PACKAGE")):
        status, line = run(["track", package, mocap, "-o", tmp_path / "t.csv", "--fit-report", victim], capsys)
        assert status == 2 and f"the output is also an input ({name}); writing it as --fit-report" in line
    # Through a symbolic link, and the default fit report (OUTPUT.fit.csv) derived by the command.
    (tmp_path / "link.csv").symlink_to(mocap)
    status, line = run(["track", package, mocap, "-o", tmp_path / "t.csv", "--fit-report", tmp_path / "link.csv"], capsys)
    assert status == 2 and "(MOCAP)" in line
    derived = tmp_path / "t.fit.csv"
    derived.write_bytes(b"capture")
    status, line = run(["track", package, derived, "-o", tmp_path / "t.csv"], capsys)
    assert status == 2 and "(MOCAP); writing it as --fit-report" in line
    assert mocap.read_bytes() == b"capture" == derived.read_bytes() and package.read_bytes() == b"package"


def test_build_report_over_the_session_or_landmarks_is_refused(tmp_path, capsys):
    session = tmp_path / "sess"
    session.mkdir()
    (session / "generic_landmarks.json").write_text("{}")
    landmarks = tmp_path / "landmarks.json"
    landmarks.write_text("{}")
    status, line = run(["build", session, "-o", tmp_path / "b.cpkg", "--report", session / "generic_landmarks.json"],
                       capsys)
    assert status == 2 and "the output is also an input (SESSION); writing it as --report" in line
    status, line = run(["build", session, "-o", tmp_path / "b.cpkg", "--landmarks", landmarks, "--report", landmarks],
                       capsys)
    assert status == 2 and "(--landmarks); writing it as --report" in line
    assert landmarks.read_text() == "{}" == (session / "generic_landmarks.json").read_text()


def test_same_file_follows_links_and_inodes(tmp_path):
    a = tmp_path / "a.txt"
    a.write_text("x")
    os.link(a, tmp_path / "hard.txt")
    (tmp_path / "soft.txt").symlink_to(a)
    assert same_file(a, tmp_path / "hard.txt") and same_file(tmp_path / "soft.txt", tmp_path / "." / "a.txt")
    assert not same_file(a, tmp_path / "new.txt") and not same_file(a, "x" * 300)
    with pytest.raises(OutputClashError, match="-o and --report name the same file"):
        refuse_clashes({"output": tmp_path / "new.txt", "report": tmp_path / "." / "new.txt"}, {})


# ------------------------------------------------------------------------------- item 13: all outputs or none


def fake_tracking(monkeypatch):
    from runtime.tracks import Track

    track = Track(np.array([0.0, 0.04]), np.zeros((2, 1)), ["jaw_open"])
    info = {"frames": 2, "points": 3, "fit_rms_mm": 0.1, "frame_fit_rms_mm": np.array([0.1, 0.1]),
            "unexplained_frames": [], "outside_range_frames": []}
    monkeypatch.setattr("runtime.package.load_package", lambda path: "package")
    monkeypatch.setattr("conformation.speaker.mocap.read_mocap", lambda path: "capture")
    monkeypatch.setattr("conformation.speaker.tracking.track_mocap", lambda *a, **k: (track, info))


def test_track_whose_fit_report_fails_writes_no_track(tmp_path, capsys, monkeypatch):
    fake_tracking(monkeypatch)
    status, line = run(["track", tmp_path / "p.cpkg", tmp_path / "m.c3d", "-o", tmp_path / "tk.csv",
                        "--fit-report", tmp_path / "missing" / "f.csv"], capsys)
    assert status == 2 and "missing/f.csv" in line
    assert files(tmp_path) == []
    assert main(["track", str(tmp_path / "p.cpkg"), str(tmp_path / "m.c3d"), "-o", str(tmp_path / "tk.csv")]) == 0
    assert files(tmp_path) == ["tk.csv", "tk.fit.csv"]


def fake_build(monkeypatch, tmp_path, *, report_fails=False):
    built = []
    session = SimpleNamespace(generic_mesh=tmp_path / "g.npz", generic_landmarks=tmp_path / "g.json")
    monkeypatch.setattr("conformation.speaker.sessions.load_session", lambda *a, **k: session)
    monkeypatch.setattr("conformation.speaker.generic.load_generic", lambda *a, **k: "generic")
    monkeypatch.setattr("conformation.speaker.pipeline.build_session",
                        lambda *a, **k: built.append(1) or SimpleNamespace(package="package"))
    monkeypatch.setattr("runtime.package.save_package", lambda package, path: Path(path).write_bytes(b"zip"))

    def write_report(result, path):
        if report_fails:
            raise OutputError(errno.ENOSPC, "No space left on device", str(path))
        Path(path).write_text("<html>")

    monkeypatch.setattr("conformation.speaker.report.write_report", write_report)
    return built


def test_build_refuses_an_unwritable_report_before_building(tmp_path, capsys, monkeypatch):
    built = fake_build(monkeypatch, tmp_path)
    (tmp_path / "sess").mkdir()
    status, line = run(["build", tmp_path / "sess", "-o", tmp_path / "b.cpkg", "--report", tmp_path / "no" / "r.html"],
                       capsys)
    assert status == 2 and "no/r.html" in line and built == []
    assert files(tmp_path) == ["sess"]


def test_build_whose_report_fails_writes_no_package(tmp_path, capsys, monkeypatch):
    built = fake_build(monkeypatch, tmp_path, report_fails=True)
    (tmp_path / "sess").mkdir()
    status, line = run(["build", tmp_path / "sess", "-o", tmp_path / "b.cpkg", "--report", tmp_path / "r.html"], capsys)
    assert status == 2 and "No space left on device" in line and built == [1]
    assert files(tmp_path) == ["sess"]


def test_outputs_together_commits_all_or_none(tmp_path):
    with pytest.raises(RuntimeError), outputs_together() as stage:
        stage(tmp_path / "a.txt", lambda tmp: Path(tmp).write_text("a"))
        stage.reserve(tmp_path / "b.txt")
        raise RuntimeError("the command failed")
    assert files(tmp_path) == []
    with outputs_together() as stage:
        stage(tmp_path / "a.txt", lambda tmp: Path(tmp).write_text("a"))
        Path(stage.reserve(tmp_path / "b.txt")).write_text("b")
    assert files(tmp_path) == ["a.txt", "b.txt"] and (tmp_path / "b.txt").read_text() == "b"


# ------------------------------------------------------------------------------- item 12: no traceback


@pytest.mark.parametrize("rate", ["nan", "inf", "1e400", "-1"])
def test_serve_max_rate_must_be_finite(tmp_path, capsys, rate):
    line = parser_error(["serve", tmp_path / "p.cpkg", "--max-rate", rate], capsys)
    assert line.endswith(f"argument --max-rate: expected a finite number >= 0, found '{rate}'")


@pytest.mark.parametrize("levels", ["20", "-3", "7"])
def test_build_levels_are_bounded_up_front(tmp_path, capsys, levels):
    line = parser_error(["build", tmp_path, "-o", tmp_path / "b.cpkg", "--levels", levels], capsys)
    assert line.endswith(f"argument --levels: expected lattice levels 0 to 6, found '{levels}'")


@pytest.mark.parametrize("opening", ['{"a":', "["])
def test_json_track_nested_too_deep_is_a_format_error(tmp_path, capsys, opening):
    deep = tmp_path / "deep.json"
    deep.write_text(opening * 100_000 + "1" + ("}" if opening != "[" else "]") * 100_000)
    status, line = run(["convert", deep, tmp_path / "d.csv"], capsys)
    assert status == 2 and f"{deep}: expected a JSON object of lists of numbers" in line
    from runtime.tracks import TrackFormatError, read_track

    with pytest.raises(TrackFormatError, match="nested too deeply"):
        read_track(deep)


def test_image_with_a_non_utf8_name_is_written(tmp_path):
    from render.images import read_image, write_image

    name = tmp_path / "img\udcff.png"          # the file name byte 0xff
    write_image(name, np.full((4, 4, 3), 7, np.uint8))
    assert os.listdir(os.fsencode(tmp_path)) == [b"img\xff.png"]
    (tmp_path / "plain.png").symlink_to(name)          # read_image, too, takes only UTF-8 names
    assert read_image(tmp_path / "plain.png")[0, 0, 0] == 7


# ------------------------------------------------------------------------------- item 14: the right words


def test_inputs_that_are_no_file_say_what_they_are(tmp_path, capsys):
    folder = tmp_path / "dir.cpkg"
    folder.mkdir()
    os.mkfifo(tmp_path / "pipe.cpkg")
    for path, kind in ((folder, "a folder"), (tmp_path / "pipe.cpkg", "a named pipe (FIFO)"),
                       ("/dev/zero", "a character device")):
        status, line = run(["info", path], capsys)
        assert status == 2 and line.endswith(f"{path}: file: expected a package file (.cpkg), found {kind}")
    (tmp_path / "zero.csv").symlink_to("/dev/zero")       # read whole, it would fill the memory
    status, line = run(["convert", tmp_path / "zero.csv", tmp_path / "x.json"], capsys)
    assert status == 2 and line.endswith("zero.csv: expected a text file, found a character device")


def test_convert_duration_error_names_the_file(tmp_path, capsys):
    phones = tmp_path / "long.tsv"
    phones.write_text("0.0 0.1 AA\n0.1 1e9 B\n")
    status, line = run(["convert", phones, tmp_path / "x.csv"], capsys)
    assert status == 2 and f"error: {phones}: duration 1e+09 s at 25 fps is" in line


class FullStdout:
    """A stdout on a full disk (``> /dev/full``)."""

    def write(self, text):
        raise OSError(errno.ENOSPC, "No space left on device")

    def flush(self):
        pass


def test_stdout_on_a_full_disk_says_stdout(tmp_path, capsys, monkeypatch):
    track = tmp_path / "t.csv"
    track.write_text(TRACK)
    monkeypatch.setattr(sys, "stdout", FullStdout())
    status, line = run(["convert", track, tmp_path / "t.json"], capsys)
    assert status == 2 and line.endswith("error: stdout: No space left on device: what the command printed "
                                         "could not be written whole")
