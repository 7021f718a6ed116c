"""What a hostile new user tries: full disks, closed pipes, signals, huge values, outputs over
inputs. Every case ends in one line (or a warning) and a non-zero status, never a traceback, a
hang, or a file under its final name that is not whole.
"""

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conformation.phantom.fdp import MOUTH_FDP
from runtime import package as pk
from talkinghead.cli import main

pytestmark = pytest.mark.render

TALKINGHEAD = str(Path(sys.executable).parent / "talkinghead")


@pytest.fixture(scope="module")
def speaker(tmp_path_factory):
    """A small package (octahedron, textured) that renders in milliseconds."""
    folder = tmp_path_factory.mktemp("speaker")
    mean = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32) * 50
    faces = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
                     np.int32)
    rng = np.random.default_rng(0)
    package = pk.ConformationPackage(
        speaker="octa", mean=mean, basis=rng.normal(size=(6, 6, 3)).astype(np.float32), faces=faces,
        uv=rng.uniform(size=(6, 2)).astype(np.float32),
        parameters=[pk.Parameter(n, pk.PARAMETER_DESCRIPTIONS[n]) for n in pk.PARAMETER_NAMES],
        textures=pk.Textures("convex", rng.integers(0, 256, (1, 16, 16, 3), dtype=np.uint8), np.c_[np.ones(1), np.zeros((1, 6))]),
        # MPEG-4 points on its vertices, so .fap streams go through it.
        fdp={name: int(k) for name, k in zip(MOUTH_FDP, np.resize([4, 3, 0, 1, 2], len(MOUTH_FDP)))},
        fapu={"MNS": 0.02, "MW": 0.1, "ENS": 0.05, "ES": 0.1, "IRISD": 0.01, "AU": 1e-5},
        provenance={"generator": "tests"})
    path = folder / "octa.cpkg"
    pk.save_package(package, path)
    track = folder / "track.csv"
    track.write_text("time,jaw_open\n0,0\n0.2,2\n0.4,0\n")
    return path, track


def run(argv, capsys):
    status = main([str(a) for a in argv])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return status, captured.err


def one_line_error(err):
    lines = [line for line in err.splitlines() if "warning:" not in line]
    assert len(lines) == 1 and ": error: " in lines[0], err
    return lines[0]


def leftovers(folder):
    """Hidden temporary files the atomic writers use (``.name.XXXX.ext``)."""
    return sorted(p.name for p in Path(folder).rglob(".*") if p.is_file())


@contextlib.contextmanager
def tmpfs(where, size="64k", options=""):
    """A small tmpfs mounted at ``where`` (root only: skips otherwise)."""
    where.mkdir()
    opts = f"size={size}" + (f",{options}" if options else "")
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)], capture_output=True)
    if result.returncode:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {result.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


@pytest.fixture
def full_disk(tmp_path):
    """A folder on a file system with a few KiB left."""
    with tmpfs(tmp_path / "full", "64k") as where:
        with contextlib.suppress(OSError):
            (where / "filler").write_bytes(b"\0" * 62 * 1024)
        yield where


@pytest.fixture
def read_only(tmp_path):
    """A read-only folder (a read-only mount: root ignores permission bits)."""
    with tmpfs(tmp_path / "ro", "64k", "ro") as where:
        yield where


# ------------------------------------------------------------------------------- disk full


@pytest.mark.parametrize("name", ["frame.png", "frame.exr", "frame.tif", "frame.jpg"])
def test_render_to_a_full_disk(speaker, full_disk, capsys, name):
    status, err = run(["render", speaker[0], "-o", full_disk / name, "--size", "256x256", "-q"], capsys)
    assert status == 2 and f"{full_disk / name}: No space left on device" in one_line_error(err)
    assert not (full_disk / name).exists() and leftovers(full_disk) == []


@pytest.mark.parametrize("name", ["talk.mp4", "frames/%05d.png"])
def test_play_to_a_full_disk(speaker, full_disk, capsys, name):
    status, err = run(["play", *speaker, "-o", full_disk / name, "--size", "256x256", "-q"], capsys)
    assert status == 2 and "No space left on device" in one_line_error(err)
    assert not (full_disk / "talk.mp4").exists() and not (full_disk / "frames").exists()
    assert leftovers(full_disk) == []


@pytest.mark.parametrize("argv", [["phantom", "-o", "{}/p.cpkg"], ["export", "{pkg}", "-o", "{}/x.glb"]])
def test_packages_and_glb_to_a_full_disk(speaker, full_disk, capsys, argv):
    argv = [a.replace("{pkg}", str(speaker[0])).replace("{}", str(full_disk)) for a in argv]
    status, err = run(argv, capsys)
    assert status == 2 and "No space left on device" in one_line_error(err)
    assert [p.name for p in full_disk.iterdir()] == ["filler"]


def test_stream_to_a_full_stdout(speaker):
    with open("/dev/full", "wb") as full:
        result = subprocess.run([TALKINGHEAD, "stream", str(speaker[0]), "-o", "-", "--size", "32x32", "-q"],
                                input=b'{"t": 0, "alpha": {"jaw_open": 1}}\n', stdout=full,
                                stderr=subprocess.PIPE, timeout=120)
    assert result.returncode == 2
    assert result.stderr.decode().strip() == "talkinghead stream: error: stdout: No space left on device"


# ------------------------------------------------------------------------------- folders


def test_a_read_only_output_folder(speaker, read_only, capsys):
    status, err = run(["render", speaker[0], "-o", read_only / "a.png", "-q"], capsys)
    assert status == 2 and f"{read_only / 'a.png'}: Read-only file system" in one_line_error(err)


def test_a_missing_output_folder_names_the_users_path(speaker, tmp_path, capsys):
    status, err = run(["play", *speaker, "-o", tmp_path / "nodir" / "o.mp4", "-q"], capsys)
    line = one_line_error(err)
    assert status == 2 and f"{tmp_path / 'nodir' / 'o.mp4'}: No such file or directory" in line
    assert ".o." not in line                                   # no temporary name


def test_diff_to_a_missing_folder_is_a_file_error(tmp_path, capsys):
    from render.images import write_image

    write_image(tmp_path / "a.png", np.zeros((8, 8, 3), np.uint8))
    write_image(tmp_path / "b.png", np.full((8, 8, 3), 255, np.uint8))
    status, _ = run(["diff", tmp_path / "a.png", tmp_path / "b.png", "-o", tmp_path / "nodir" / "d.png"], capsys)
    assert status == 4


# ------------------------------------------------------------------------------- stream


def test_stream_with_a_closed_stdin_ends_at_once(speaker, tmp_path):
    started = time.monotonic()
    result = subprocess.run([TALKINGHEAD, "stream", str(speaker[0]), "-o", str(tmp_path / "s.mp4")],
                            stderr=subprocess.PIPE, timeout=60,
                            preexec_fn=lambda: os.close(0))
    assert result.returncode == 2 and "stdin is closed" in result.stderr.decode()
    assert time.monotonic() - started < 60 and list(tmp_path.iterdir()) == []


def test_stream_with_no_valid_frame(speaker, tmp_path):
    result = subprocess.run([TALKINGHEAD, "stream", str(speaker[0]), "-o", str(tmp_path / "s.mp4"), "-q"],
                            input=b"not a frame\n", stderr=subprocess.PIPE, timeout=120)
    err = result.stderr.decode()
    assert result.returncode == 2 and "no valid frame in the input" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_stream_clamps_a_head_moved_out_of_the_picture(speaker, tmp_path):
    lines = b'{"t": 0, "alpha": {"head_x": 1e300, "head_yaw": -1e9}}\n{"t": 0.04, "alpha": {"jaw_open": 1}}\n'
    result = subprocess.run([TALKINGHEAD, "stream", str(speaker[0]), "-o", str(tmp_path / "f_%03d.png"), "-q",
                             "--as-fast-as-possible", "--size", "32x32"], input=lines, stderr=subprocess.PIPE,
                            timeout=120)
    err = result.stderr.decode()
    assert result.returncode == 0 and "clamped 2 stream values" in err and "overflow" not in err, err


def test_stream_as_fast_as_possible_skips_a_line_a_billion_seconds_ahead(speaker, tmp_path):
    lines = b'{"t": 0, "alpha": {"jaw_open": 1}}\n{"t": 1e9, "alpha": {"jaw_open": 2}}\n'
    result = subprocess.run([TALKINGHEAD, "stream", str(speaker[0]), "-o", str(tmp_path / "f_%03d.png"), "-q",
                             "--as-fast-as-possible", "--size", "32x32"], input=lines, stderr=subprocess.PIPE,
                            timeout=120)
    assert result.returncode == 0 and "over the limit of 1,000,000" in result.stderr.decode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f_000.png"]


# ------------------------------------------------------------------------------- bounds


@pytest.mark.parametrize("case", ["fps", "time", "json_fps"])
def test_requests_for_billions_of_frames_are_refused_before_work(speaker, tmp_path, capsys, case):
    track = speaker[1]
    extra = []
    if case == "fps":
        extra = ["--fps", "1e9"]
    elif case == "time":
        track = tmp_path / "far.csv"
        track.write_text("time,jaw_open\n0,0\n1e9,1\n")
    else:
        track = tmp_path / "slow.json"
        track.write_text('{"fps": 1e-300, "parameters": ["jaw_open"], "frames": [[0], [1]]}')
    status, err = run(["play", speaker[0], track, "-o", tmp_path / "o.mp4", *extra], capsys)
    assert status == 2 and "over the limit of 1,000,000" in one_line_error(err)
    # convert resamples on its way to a .fap stream (and phoneme timings to any track).
    status, err = run(["convert", track, tmp_path / "o.fap", "--package", speaker[0], *extra], capsys)
    assert status == 2 and "over the limit" in one_line_error(err)
    timings = tmp_path / "far.tsv"
    timings.write_text("0.0 0.1 sil\n0.1 1e9 ah\n")
    status, err = run(["convert", timings, tmp_path / "o.csv"], capsys)
    assert status == 2 and "over the limit" in one_line_error(err)
    assert not (tmp_path / "o.fap").exists() and not (tmp_path / "o.csv").exists()


def test_max_frames_raises_the_limit(speaker, tmp_path, capsys):
    status, _ = run(["play", *speaker, "-o", tmp_path / "f%d.png", "--fps", "100", "--max-frames", "30",
                     "--size", "16x16", "-q"], capsys)
    assert status == 2
    status, _ = run(["play", *speaker, "-o", tmp_path / "f%d.png", "--fps", "100", "--max-frames", "41",
                     "--size", "16x16", "-q"], capsys)
    assert status == 0 and len(list(tmp_path.glob("f*.png"))) == 41


# ------------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("argv, expected", [
    (["play", "{pkg}", "{track}", "-o", "{tmp}/x%d%d.png"], "exactly one integer field"),
    (["play", "{pkg}", "{track}", "-o", "{tmp}/x%s.png"], "exactly one integer field"),
    (["play", "{pkg}", "{track}", "-o", "{tmp}/o.mp4", "--size", "17x17"], "needs an even width and height"),
    (["play", "{pkg}", "{track}", "-o", "{tmp}/o.mp4", "--fps", "inf"], None),
    (["render", "{pkg}", "--param", "jaw_open=nan", "-o", "{tmp}/r.png"], "expected a finite value"),
    (["track", "{pkg}", "{tmp}/m.c3d", "-o", "{tmp}/t.xyz"], "expected a track output"),
    (["diff", "{tmp}/a.png", "{tmp}/b.png", "-o", "{tmp}/d.xyz"], "no image writer for extension '.xyz'"),
    (["phantom", "--seed", "-1", "-o", "{tmp}/p.cpkg"], None),
    (["phantom", "--session", "{track}"], "expected a folder to write"),
    (["convert", "{track}", "{tmp}/o.fap", "--package", "{pkg}", "--fps", "inf"], None),
    (["play", "{pkg}", "{track}", "-o", "{tmp}/o.mp4", "--fps", "1e-9"], None),
    (["play", "{pkg}", "--phonemes", "{track}", "-o", "{tmp}/o.mp4"], "expected a phoneme timing file"),
    (["phantom", "-o", "{tmp}/t.csv"], None),
    (["render", "{pkg}", "-o", "{tmp}/x.jpg", "--background", "transparent"], "has no alpha channel"),
    (["track", "{pkg}", "{tmp}/latin.csv", "-o", "{tmp}/t.csv"], "expected UTF-8 text, found byte 0xe9"),
    (["diff", "{tmp}/a.png", "{tmp}/b.png", "--hardfail", "nan"], None),
    (["diff", "{tmp}/a.png"], None),
])
def test_bad_input_is_one_line(speaker, tmp_path, capsys, argv, expected):
    from render.images import write_image

    write_image(tmp_path / "a.png", np.zeros((8, 8, 3), np.uint8))
    write_image(tmp_path / "b.png", np.full((8, 8, 3), 200, np.uint8))
    (tmp_path / "m.c3d").write_bytes(b"")
    (tmp_path / "latin.csv").write_bytes(b"time,p.x,p.y,p.z\n0,\xe9,1,2\n")
    before = set(tmp_path.iterdir())
    argv = [a.replace("{pkg}", str(speaker[0])).replace("{track}", str(speaker[1])).replace("{tmp}", str(tmp_path))
            for a in argv]
    try:
        status, err = run(argv, capsys)
    except SystemExit as stop:                    # argparse's usage errors: exit 2, one message
        status, err = stop.code, capsys.readouterr().err
        assert "Traceback" not in err and "error:" in err
    else:
        line = one_line_error(err)
        if expected:
            assert expected in line
    # diff keeps idiff's codes: 2 is its FAIL verdict, so its usage errors are file errors (4).
    assert status == (4 if argv[0] == "diff" else 2)
    assert set(tmp_path.iterdir()) == before


def test_a_generic_that_is_an_image(tmp_path, capsys):
    from conformation.phantom.session import write_phantom_session
    from render.images import write_image

    write_phantom_session(tmp_path / "s", 0, n_frames=20, photos=False)
    write_image(tmp_path / "g.png", np.zeros((8, 8, 3), np.uint8))
    status, err = run(["build", tmp_path / "s", "-o", tmp_path / "b.cpkg", "--generic", tmp_path / "g.png",
                       "--landmarks", tmp_path / "s" / "generic_landmarks.json", "-q"], capsys)
    assert status == 2 and "expected a mesh file" in one_line_error(err)


@pytest.mark.parametrize("kind", ["track", "fap", "phonemes"])
def test_files_that_are_not_utf8(speaker, tmp_path, capsys, kind):
    bad = tmp_path / {"track": "t.csv", "fap": "t.fap", "phonemes": "t.txt"}[kind]
    bad.write_bytes(b"\xff\xfe time 0.1 p\n")
    argv = ["play", speaker[0]] + (["--phonemes", bad] if kind == "phonemes" else [bad]) + ["-o", tmp_path / "o.mp4"]
    status, err = run(argv, capsys)
    assert status == 2 and "expected UTF-8 text, found byte 0xff at offset 0" in one_line_error(err)


# ------------------------------------------------------------------------------- outputs over inputs


def test_an_output_that_is_an_input_is_refused(speaker, tmp_path, capsys):
    from render.images import write_image

    golden = tmp_path / "golden.png"
    write_image(golden, np.zeros((8, 8, 3), np.uint8))
    before = golden.read_bytes()
    write_image(tmp_path / "new.png", np.full((8, 8, 3), 9, np.uint8))
    status, err = run(["diff", golden, tmp_path / "new.png", "-o", golden], capsys)
    assert status == 4 and "the output is also an input (A)" in one_line_error(err)
    assert golden.read_bytes() == before
    track = tmp_path / "t.csv"
    track.write_text(speaker[1].read_text())
    status, err = run(["convert", track, track], capsys)
    assert status == 2 and "the output is also an input" in one_line_error(err)


# ------------------------------------------------------------------------------- huge values


def test_huge_values_are_clamped_with_a_word(speaker, tmp_path, capsys):
    status, err = run(["render", speaker[0], "--param", "jaw_open=1e300", "-o", tmp_path / "r.png", "--size",
                       "32x32"], capsys)
    assert status == 0 and "clamped to the package's parameter range: jaw_open=1e+300 to 3" in err
    status, err = run(["render", speaker[0], "--param", "head_x=1e300", "-o", tmp_path / "h.png", "--size",
                       "32x32"], capsys)
    assert status == 0 and "clamped to the head-pose range: head_x=1e+300 to 1000" in err and "overflow" not in err
    huge = tmp_path / "huge.csv"
    huge.write_text("time,jaw_open\n0,0\n0.5,1e300\n1,0\n")
    status, err = run(["export", speaker[0], "-o", tmp_path / "h.glb", "--track", huge], capsys)
    assert status == 0 and "clamped 1 of" in err
    from render.gltf import accessor_array, read_glb

    doc, blob = read_glb((tmp_path / "h.glb").read_bytes())
    weights = [accessor_array(doc, blob, s["output"]) for a in doc["animations"] for s in a["samplers"]
               if doc["accessors"][s["output"]]["type"] == "SCALAR"]
    assert weights and max(np.abs(w).max() for w in weights) <= 3.0


def test_outputs_get_ordinary_permissions(speaker, tmp_path, capsys):
    old = os.umask(0o022)
    try:
        run(["export", speaker[0], "-o", tmp_path / "x.glb"], capsys)
        run(["render", speaker[0], "-o", tmp_path / "r.png", "--size", "16x16", "-q"], capsys)
    finally:
        os.umask(old)
    for name in ("x.glb", "r.png"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o644, name


# ------------------------------------------------------------------------------- signals and sequences


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
@pytest.mark.parametrize("output", ["long.mp4", "frames/%04d.png"])
def test_a_signal_during_play_leaves_nothing(speaker, tmp_path, signum, output):
    track = tmp_path / "long.csv"
    track.write_text("time,jaw_open\n0,0\n120,2\n")
    out = tmp_path / "out"
    out.mkdir()
    process = subprocess.Popen([TALKINGHEAD, "play", str(speaker[0]), str(track), "-o", str(out / output), "-q",
                                "--size", "64x64"], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not any(out.rglob(".*")) and time.monotonic() < deadline:     # writing has started
        time.sleep(0.05)
    process.send_signal(signum)
    err = process.communicate(timeout=60)[1].decode()
    assert process.returncode == 128 + signum
    assert f"stopped by {signal.Signals(signum).name}" in err and "Traceback" not in err
    assert list(out.rglob("*")) == []


def test_a_shorter_sequence_replaces_a_longer_one_whole(speaker, tmp_path, capsys):
    pattern = tmp_path / "seq" / "f_%03d.png"
    long_track = tmp_path / "long.csv"
    long_track.write_text("time,jaw_open\n0,0\n0.4,1\n")
    assert run(["play", speaker[0], long_track, "-o", pattern, "--size", "16x16", "-q"], capsys)[0] == 0
    assert len(list(pattern.parent.iterdir())) == 11
    short = tmp_path / "short.csv"
    short.write_text("time,jaw_open\n0,0\n0.2,1\n")
    status, err = run(["play", speaker[0], short, "-o", pattern, "--size", "16x16", "-q"], capsys)
    assert status == 0 and "removed 5 frames left by an earlier, longer sequence" in err
    assert sorted(p.name for p in pattern.parent.iterdir()) == [f"f_{k:03d}.png" for k in range(6)]


def test_a_sequence_leaves_the_users_other_files_alone(speaker, tmp_path, capsys):
    folder = tmp_path / "seq"
    folder.mkdir()
    theirs = ["2024.png", "7.png", "f_7.png", "f_0001.png", "f_012.png", "f_003.jpg"]
    for name in theirs:
        (folder / name).write_bytes(b"not ours")
    (folder / "f_006.png").write_bytes(b"an earlier frame")      # right after the last one written
    short = tmp_path / "short.csv"
    short.write_text("time,jaw_open\n0,0\n0.2,1\n")
    status, err = run(["play", speaker[0], short, "-o", folder / "f_%03d.png", "--size", "16x16", "-q"], capsys)
    assert status == 0 and "removed 1 frames" in err
    assert sorted(p.name for p in folder.iterdir()) == sorted(theirs + [f"f_{k:03d}.png" for k in range(6)])
    assert all((folder / name).read_bytes() == b"not ours" for name in theirs)


def test_a_frame_field_in_the_folder_name_is_refused(speaker, tmp_path, capsys):
    short = tmp_path / "short.csv"
    short.write_text("time,jaw_open\n0,0\n0.2,1\n")
    status, err = run(["play", speaker[0], short, "-o", tmp_path / "out%02d" / "f.png", "-q"], capsys)
    assert status == 2 and "field must be in the file name" in one_line_error(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.csv"]


def test_an_interrupted_phantom_session_leaves_no_folder(tmp_path):
    process = subprocess.Popen([TALKINGHEAD, "phantom", "--session", str(tmp_path / "sess")], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    # Until the session's files are being written into its temporary folder.
    while not any(p.name.startswith(".sess.") and any(p.iterdir()) for p in tmp_path.iterdir() if p.is_dir()) \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    process.send_signal(signal.SIGTERM)
    err = process.communicate(timeout=60)[1].decode()
    assert "Traceback" not in err
    # Nothing half-written: no temporary folder left, and a session folder only if it is whole
    # (on a loaded machine the signal may land after the final rename).
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    if process.returncode == 143:
        assert not (tmp_path / "sess").exists() or (tmp_path / "sess" / "session.toml").is_file()
    else:
        assert process.returncode == 0 and (tmp_path / "sess" / "session.toml").is_file()


# ------------------------------------------------------------------------------- help


def test_help_shows_defaults_as_one_types_them(capsys):
    from talkinghead.cli import create_parser

    parser = create_parser()
    for command in ("play", "render", "stream", "demo", "phantom", "build", "convert", "export", "say"):
        with pytest.raises(SystemExit):
            parser.parse_args([command, "--help"])
        text = capsys.readouterr().out
        assert "(default: None)" not in text and "(default: False)" not in text and "(default: (" not in text, command
    with pytest.raises(SystemExit):
        parser.parse_args(["render", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 512x512)" in text and "(default: #ffffff)" in text and "-q, --quiet" in text


def test_the_python_api_and_the_cli_share_the_background(speaker):
    from runtime.renderer import Renderer
    from talkinghead.options import colour
    from talkinghead.playback import View

    package = pk.load_package(speaker[0])
    with Renderer(package, size=(16, 16), backend="auto") as renderer:
        corner = renderer.render(np.zeros(6))[0, 0]
    assert View().background == (1.0, 1.0, 1.0) and colour.show(View().background) == "#ffffff"
    assert corner.tolist() == [255, 255, 255]
