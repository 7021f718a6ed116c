"""The Face Cap speaker calibrated against the Face Cap rig from the rig's geometry and landmarks
alone (head and mouth distance, jawOpen correlation): ARKit weights out, cross-validated; the
recorded weights in as a capture; one-line errors for a rig's bad landmarks."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conformation.calibration import CalibrationInputError, geometric_calibration, load_rig, load_rig_landmarks
from conformation.calibration.evaluation import cross_validated_weights, rig_errors
from runtime.rigs.livelink import read_livelink_csv
from runtime.rigs.names import ARKIT, arkit_name

pytestmark = pytest.mark.data

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
SESSION, LEE, RIG = DATA / "facecap-session", DATA / "leeperrysmith", DATA / "facecap-rig"
TOOL = DATA.parent / "tools" / "arkit_eval.py"


@pytest.fixture(scope="module")
def inputs():
    if not (RIG / "weights.csv").is_file() or not (SESSION / "markers.c3d").is_file() or not TOOL.is_file():
        pytest.skip(f"{RIG}, {SESSION} or {TOOL} is absent (CI provides ../shared)")
    from conformation.speaker.generic import load_generic
    from conformation.speaker.mocap import read_mocap
    from conformation.speaker.sessions import load_session

    session = load_session(SESSION, generic=LEE / "LeePerrySmith.glb", landmarks=LEE / "landmarks.json")
    generic = load_generic(LEE / "LeePerrySmith.glb", LEE / "landmarks.json")
    rig = load_rig(RIG / "facecap-rig.glb")
    landmarks = load_rig_landmarks(RIG / "landmarks.json", len(rig.vertices))
    recorded = read_livelink_csv(RIG / "weights.csv").weights[:, [ARKIT.index(arkit_name(n)) for n in rig.names]]
    return session, generic, read_mocap(SESSION / "markers.c3d"), rig, landmarks, recorded


@pytest.fixture(scope="module")
def calibrated(inputs, tmp_path_factory):
    from conformation.speaker.pipeline import build_session
    from runtime.package import load_package, save_package

    session, generic, _, rig, landmarks, _ = inputs
    package = build_session(session, generic).package
    package.calibration = geometric_calibration(package, rig, landmarks, rig_info={"file": "facecap-rig.glb"})
    path = tmp_path_factory.mktemp("arkit") / "facecap-arkit.cpkg"
    save_package(package, path)
    return load_package(path), path


def test_the_rig_is_placed_on_the_speaker(calibrated):
    c = calibrated[0].calibration
    assert c.scheme == "arkit" and len(c.names) == 52 and c.method == "geometry"
    assert abs(c.fit["scale"] - 1.0) < 0.01                   # the session is the rig in mm
    assert c.fit["points_fitted"] >= 250 and c.residual_mm < 0.5


def test_arkit_out_cross_validated(inputs):
    """Built and calibrated without each fold, measured on it: within 1.0 mm over the head and 1.6 mm
    over the mouth, jawOpen r >= 0.95; a still face is several times worse."""
    session, generic, mocap, rig, landmarks, recorded = inputs
    frames, ours, affine = cross_validated_weights(session, generic, mocap, rig, landmarks, recorded, folds=5)
    assert len(frames) == session.n_frames - 1
    e = rig_errors(rig.deltas, rig.names, ours, recorded[frames])
    assert e["head_mm"] <= 1.0 and e["mouth_mm"] <= 1.6 and e["jaw_open_r"] >= 0.95, e
    assert e["still_head_mm"] > 4 * e["head_mm"]
    a = rig_errors(rig.deltas, rig.names, affine, recorded[frames])
    assert e["head_mm"] < 1.3 * a["head_mm"], (e, a)           # the regression saw the weights; we did not


def test_recorded_weights_read_as_a_capture_land_on_the_markers(inputs, calibrated, tmp_path):
    from runtime.rigs.capture import capture_to_track
    from runtime.tracks import write_track

    session = inputs[0]
    package, path = calibrated
    track = capture_to_track(read_livelink_csv(RIG / "weights.csv"), package)
    alpha = tmp_path / "alpha.csv"
    write_track(track, alpha)
    truth = tmp_path / "truth.npz"
    np.savez(truth, marker_labels=np.array(session.labels), markers_stabilised_mm=session.points)
    run = subprocess.run([sys.executable, str(TOOL), str(RIG / "facecap-rig.glb"), str(RIG / "weights.csv"),
                          str(RIG / "weights.csv"), "--package", str(path), "--alpha", str(alpha), "--truth", str(truth),
                          "--first", "0"], capture_output=True, text=True, timeout=300, cwd=Path(__file__).parents[2])
    assert run.returncode == 0, run.stdout + run.stderr
    mm = float(run.stdout.split("capture -> alpha: fleshpoints ")[1].split(" mm")[0])
    assert mm <= 2.5


def test_landmarks_on_missing_vertices_are_one_line(tmp_path):
    if not (RIG / "landmarks.json").is_file():
        pytest.skip(f"{RIG} is absent")
    marks = json.loads((RIG / "landmarks.json").read_text())
    marks["landmarks"]["nasion"] = 99999
    path = tmp_path / "landmarks.json"
    path.write_text(json.dumps(marks))
    with pytest.raises(CalibrationInputError, match=r"landmarks\.json: landmarks\.nasion: expected a vertex index of "
                                                    r"the rig's mesh in \[0, 2694\), found 99999$"):
        load_rig_landmarks(path, 2694)


def test_the_commands_as_the_readme_runs_them(calibrated, inputs, tmp_path, capsys):
    """calibrate from the rig's landmarks, info, convert --to arkit scored by the shared tool (in sample),
    the recorded take read as a track; one line for landmarks on missing vertices."""
    from conformation.speaker.tracking import track_mocap
    from runtime.package import save_package
    from runtime.tracks import write_track
    from talkinghead.cli import main

    package, _ = calibrated
    plain = tmp_path / "facecap.cpkg"
    save_package(type(package)(**{**package.__dict__, "calibration": None}), plain)
    out = tmp_path / "facecap-arkit.cpkg"
    assert main(["calibrate", str(plain), "--avatar", str(RIG / "facecap-rig.glb"), "--landmarks",
                 str(RIG / "landmarks.json"), "-o", str(out)]) == 0
    assert main(["info", str(out)]) == 0
    assert "calibration arkit, 52 shapes (browInnerUp" in capsys.readouterr().out
    track, _ = track_mocap(package, inputs[2], warn=False)
    performance = tmp_path / "performance.csv"
    write_track(track, performance)
    arkit = tmp_path / "arkit.csv"
    assert main(["convert", str(performance), str(arkit), "--package", str(out), "--to", "arkit"]) == 0
    run = subprocess.run([sys.executable, str(TOOL), str(RIG / "facecap-rig.glb"), str(arkit), str(RIG / "weights.csv")],
                         capture_output=True, text=True, timeout=300)
    head, mouth = (float(v) for v in re.search(r"rig head ([\d.]+) mm, mouth region ([\d.]+) mm", run.stdout).groups())
    assert run.returncode == 0 and head <= 0.7 and mouth <= 1.0, run.stdout
    alpha = tmp_path / "alpha.csv"
    assert main(["convert", str(RIG / "weights.csv"), str(alpha), "--package", str(out)]) == 0
    marks = json.loads((RIG / "landmarks.json").read_text())
    marks["landmarks"]["pogonion"] = 5000
    bad = tmp_path / "landmarks.json"
    bad.write_text(json.dumps(marks))
    capsys.readouterr()
    assert main(["calibrate", str(plain), "--avatar", str(RIG / "facecap-rig.glb"), "--landmarks", str(bad),
                 "-o", str(tmp_path / "x.cpkg")]) == 2
    err = capsys.readouterr().err
    assert "landmarks.json: landmarks.pogonion: expected a vertex index of the rig's mesh in [0, 2694), found 5000" in err
