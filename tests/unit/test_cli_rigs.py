"""The avatar commands as a user runs them: convert --to, a Live Link Face take read as a track,
export --avatar / --arkit, calibrate's one-line errors (synthetic packages; the real rig's figures
are in test_calibration_real.py)."""

import csv

import numpy as np
import pytest

from runtime.package import load_package, save_package
from runtime.rigs.livelink import read_livelink_csv
from runtime.tracks import Track, write_track
from talkinghead.cli import main

from .test_avatar import small_rig
from .test_package import make_package
from .test_rig_capture import arkit_package


@pytest.fixture
def files(tmp_path):
    package = tmp_path / "arkit.cpkg"
    save_package(arkit_package(), package)
    track = tmp_path / "track.csv"
    # 1.2 s at 25 fps: a take that passes a whole second tells its rate by its frame numbers
    t = np.arange(31) / 25
    values = np.zeros((31, 7))
    values[:, 0], values[:, 1], values[:, 6] = 0.1 + 0.01 * np.arange(31), 0.1, 5.0 * np.cos(t)
    write_track(Track(t, values, ("jaw_open", "lip_round", "lip_open", "lip_raise", "jaw_advance", "larynx",
                                  "head_yaw")), track)
    return tmp_path, package, track


def test_convert_to_arkit_writes_live_link_face_csv(files, capsys):
    folder, package, track = files
    out = folder / "arkit.csv"
    assert main(["convert", str(track), str(out), "--package", str(package), "--to", "arkit"]) == 0
    assert "wrote" in capsys.readouterr().out
    take = read_livelink_csv(out)
    np.testing.assert_allclose(take.weights[:, 0], 0.3 + 0.01 * np.arange(31), atol=1e-6)   # eyeBlinkLeft = 0.2 + jaw_open
    np.testing.assert_allclose(np.degrees(take.head[:, 0]), 5.0 * np.cos(np.arange(31) / 25), atol=1e-4)
    assert take.fps == 25 and take.times[-1] == pytest.approx(1.2)


@pytest.mark.parametrize("scheme, first", [("oculus", "sil"), ("vrm", "aa")])
def test_convert_to_visemes(files, scheme, first):
    folder, package, track = files
    out = folder / f"{scheme}.csv"
    assert main(["convert", str(track), str(out), "--package", str(package), "--to", scheme]) == 0
    rows = list(csv.reader(out.read_text().splitlines()))
    assert rows[0][:2] == ["time", first] and len(rows) == 32


def test_a_live_link_take_is_a_track_everywhere_tracks_are_read(files):
    folder, package, track = files
    take = folder / "take.csv"
    assert main(["convert", str(track), str(take), "--package", str(package), "--to", "arkit"]) == 0
    back = folder / "back.csv"
    assert main(["convert", str(take), str(back), "--package", str(package)]) == 0
    rows = list(csv.reader(back.read_text().splitlines()))
    assert rows[0][:3] == ["time", "jaw_open", "lip_round"] and "head_yaw" in rows[0]
    np.testing.assert_allclose([float(r[1]) for r in rows[1:]], 0.1 + 0.01 * np.arange(31), atol=1e-5)
    from runtime.tracks import read_any_track

    assert read_any_track(take, package=load_package(package)).n_samples == 31


@pytest.mark.parametrize("argv, message", [
    (lambda f: ["convert", str(f[2]), str(f[0] / "o.csv"), "--to", "arkit"], "give --package PKG"),
    (lambda f: ["convert", str(f[2]), str(f[0] / "o.json"), "--package", str(f[1]), "--to", "arkit"], "expected a .csv output"),
    (lambda f: ["export", str(f[1]), "-o", str(f[0] / "o.glb"), "--avatar", str(f[0] / "a.glb")], "give --track TRACK"),
])
def test_avatar_command_errors_are_one_line(files, capsys, argv, message):
    assert main(argv(files)) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and err.count("\n") == 1


def test_header_neither_track_nor_take_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,value\n0,1\n")
    assert main(["convert", str(bad), str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert ("bad.csv, line 1, column 'frame': expected a header whose first column is 'time' (a track: "
            "time,<parameter names...>) or 'Timecode,BlendShapeCount,EyeBlinkLeft,...' (a Live Link Face take), "
            "found 'frame,value'") in err


def test_a_take_on_an_uncalibrated_package_is_one_line(files, capsys):
    folder, package, track = files
    take = folder / "take.csv"
    main(["convert", str(track), str(take), "--package", str(package), "--to", "arkit"])
    plain = folder / "plain.cpkg"
    save_package(make_package(), plain)
    assert main(["play", str(plain), str(take), "-o", str(folder / "x.mp4")]) == 2
    assert "calibration: expected a package calibrated against an ARKit rig" in capsys.readouterr().err


def test_export_onto_their_avatar_and_our_arkit_speaker(files, tmp_path):
    from render.avatar import morph_mesh, read_avatar

    folder, package, track = files
    rig, _ = small_rig(tmp_path, names=("eyeBlinkLeft", "eyeLookDown_L"))
    out = folder / "their.glb"
    assert main(["export", str(package), "--track", str(track), "--avatar", str(rig), "-o", str(out)]) == 0
    doc = read_avatar(out).doc
    assert doc["animations"][-1]["channels"][0]["target"]["path"] == "weights"
    ours = folder / "ours.glb"
    assert main(["export", str(package), "--arkit", "-o", str(ours)]) == 0
    assert morph_mesh(read_avatar(ours)).names[6:8] == ["eyeBlinkLeft", "eyeLookDownLeft"]


def test_calibrate_refuses_a_rig_without_morph_targets(files, tmp_path, capsys):
    folder, package, _ = files
    rig, _ = small_rig(tmp_path, targets=False)
    marks = tmp_path / "marks.json"
    marks.write_text('{"landmarks": {"nasion": 0}}')
    assert main(["calibrate", str(package), "--avatar", str(rig), "--landmarks", str(marks), "-o",
                 str(folder / "c.cpkg")]) == 2
    err = capsys.readouterr().err
    assert "rig.glb: meshes: expected a mesh with morph targets (blend shapes), found none among 'face'" in err


def test_info_lists_the_calibration(files, capsys):
    assert main(["info", str(files[1])]) == 0
    out = capsys.readouterr().out
    assert "calibration arkit, 6 shapes (eyeBlinkLeft, eyeLookDownLeft" in out and "geometry fit" in out
