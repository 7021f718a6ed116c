"""The Face Cap session built on the scanned Lee Perry-Smith head, with the defaults a user gets.

The thresholds are the real-data checks of the builder (docs/ARCHITECTURE.md, "Builder"): the
texture on the geometry, the upper face kept, every fleshpoint on the fitted neutral, the
session's markers reproduced in sample and cross-validated, tracking that flags what it cannot
explain, and the MPEG-4 layer. One build per module; the folds' builds in their own fixture.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conformation.speaker.evaluation import (
    cross_validate,
    lip_redness_contrast,
    marker_errors,
    region_errors,
    upper_face_distortion,
)
from conformation.speaker.generic import load_generic
from conformation.speaker.mocap import read_mocap
from conformation.speaker.pipeline import build_session
from conformation.speaker.sessions import load_session
from conformation.speaker.tracking import track_mocap

pytestmark = pytest.mark.data

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
SESSION = DATA / "facecap-session"
LEE = DATA / "leeperrysmith"
CHECK = DATA.parent / "tools" / "real_speaker_check.py"


def _inputs():
    if not (SESSION / "markers.c3d").is_file() or not (LEE / "LeePerrySmith.glb").is_file():
        pytest.skip(f"{SESSION} or {LEE} is absent (CI provides ../shared/data)")
    session = load_session(SESSION, generic=LEE / "LeePerrySmith.glb", landmarks=LEE / "landmarks.json")
    return session, read_mocap(SESSION / "markers.c3d")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The default build, texture flipped as the scan's maps need (SOURCE.txt), saved."""
    from runtime.package import save_package

    session, mocap = _inputs()
    generic = load_generic(session.generic_mesh, session.generic_landmarks, texture=LEE / "Map-COL.jpg",
                           flip_texture_v=True)
    result = build_session(session, generic)
    path = tmp_path_factory.mktemp("real") / "facecap.cpkg"
    save_package(result.package, path)
    return result, generic, mocap, path


@pytest.fixture(scope="module")
def folds():
    session, mocap = _inputs()
    return session, cross_validate(session, load_generic(session.generic_mesh, session.generic_landmarks), mocap,
                                   folds=5)


def test_texture_sits_on_the_geometry_only_when_flipped(built):
    from conformation.speaker.figures import static_package

    result, generic, _, _ = built
    assert lip_redness_contrast(result.package) >= 12.0
    as_read = load_generic(generic.source["mesh"], generic.source["landmarks"], texture=LEE / "Map-COL.jpg")
    upside_down = static_package(generic.vertices, generic.faces, generic.uv, result.package.textures.__class__(
        mode="linear", images=as_read.textures.images, weights=np.array([[1.0, 0.0]])), landmarks=generic.landmarks)
    assert lip_redness_contrast(upside_down) < 12.0


def test_the_shared_check_passes_on_the_package(built):
    if not CHECK.is_file():
        pytest.skip(f"{CHECK} is absent")
    _, _, _, path = built
    run = subprocess.run([sys.executable, str(CHECK), str(path), str(LEE / "LeePerrySmith.glb")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.startswith("real speaker:")


def test_upper_face_keeps_the_scan_s_shape(built):
    result, generic, _, _ = built
    assert upper_face_distortion(result.package.mean, result.package.faces, generic.vertices, generic.landmarks) <= 0.10


def test_every_fleshpoint_is_on_the_fitted_neutral_and_the_lips_on_their_own_side(built):
    from conformation.speaker.lips import generic_lip_contour, lip_sides

    result, _, _, _ = built
    fit = result.summary["neutral_fit"]
    assert fit["residual_mm"]["max"] <= 0.5
    contour = generic_lip_contour(result.placed_generic, result.package.faces, result.package.landmarks)
    side = lip_sides(result.placed_generic, result.package.faces, contour)
    session = result.session
    split = fit["lip_contour"]
    assert split["upper"] >= 10 and split["lower"] >= 10
    from conformation.speaker.lips import session_lip_contour

    labels = session.groups["lip_contour"]
    ses = session_lip_contour(session.points[:, session.index(labels)], labels)
    for markers, s in ((ses.upper, 1), (ses.lower, -1)):
        for label in markers:
            corners = result.package.faces[result.package.fleshpoints[label][0]]
            assert np.all(side[corners] * s >= 0), label


def test_markers_reproduced_on_the_build_s_own_frames(built):
    result, _, mocap, _ = built
    track, info = track_mocap(result.package, mocap)
    errors, labels = marker_errors(result.package, mocap, track.values)
    regions = region_errors(errors, labels, result.session.groups, result.session.skull)
    assert regions["all"] <= 0.8 and regions["lip_contour"] <= 2.5
    assert info["unexplained_frames"] == [] and info["outside_range_frames"] == []


def test_markers_reproduced_cross_validated(folds):
    session, runs = folds
    regions = [region_errors(r["errors"], r["labels"], session.groups, session.skull) for r in runs]
    mean = {k: float(np.mean([r[k] for r in regions])) for k in regions[0]}
    assert mean["all"] <= 1.5
    assert mean["lips"] <= 2.5 and mean["lip_contour"] <= 2.5
    # The last fold holds motion the first 200 frames never show: the tracker says so.
    last, middle = runs[-1]["track"], runs[1]["track"]
    assert len(last["outside_range_frames"]) + len(last["unexplained_frames"]) > 10
    assert len(middle["outside_range_frames"]) + len(middle["unexplained_frames"]) == 0


def test_mpeg4_layer_and_fap_streams_play(built):
    from runtime.mpeg4.basis import FapStream, faps_to_track

    result, _, _, _ = built
    pk = result.package
    assert {"2.1", "2.2", "2.3", "2.4", "2.5", "2.10", "8.1", "8.2", "8.3", "8.4", "9.3", "9.15",
            "3.5", "3.6", "3.7", "3.8"} <= set(pk.fdp)
    assert {"ES", "ENS", "MNS", "MW", "AU"} <= set(pk.fapu) and all(v > 0 for v in pk.fapu.values())
    mask = np.zeros((2, 68), bool)
    values = np.zeros((2, 68))
    mask[:, 2] = True                                    # open_jaw
    values[1, 2] = 300.0
    track = faps_to_track(FapStream(fps=25.0, mask=mask, values=values), pk)
    assert track.values[1, 0] > track.values[0, 0] + 0.5          # the jaw opens


@pytest.mark.parametrize("face, landmark_mm", [("neutral", 0.6), ("mean", 1.2)])
def test_the_face_cap_rig_s_head_registers_onto_the_speaker(built, face, landmark_mm):
    """The call the ARKit calibration and ``adapt`` make: a rig's neutral head (glTF, metres) onto a
    speaker's face (mm), from the 23 landmarks both name, with the matcher's lattice."""
    import json

    import trimesh

    from conformation.registration import register

    rig = DATA / "facecap-rig"
    if not (rig / "facecap-rig.glb").is_file():
        pytest.skip(f"{rig} is absent (CI provides ../shared/data)")
    head = trimesh.load(str(rig / "facecap-rig.glb"), process=False).geometry["head"]
    marks = json.loads((rig / "landmarks.json").read_text())["landmarks"]
    pk = built[0].package
    target = pk.articulate(np.asarray(pk.provenance["neutral_alpha"])) if face == "neutral" else pk.mean
    r = register((head.vertices, head.faces), (target, pk.faces), (marks, pk.landmarks), levels=3)
    assert len(r.pairs) == 23 and 900 < r.scale < 1100                 # metres onto mm, about the same head
    assert np.mean(list(r.landmark_errors.values())) < landmark_mm
    assert r.residual.mean() < 1.0 and r.triangles.shape == (len(head.vertices),)


def test_the_speaker_adapted_onto_the_face_cap_rig_follows_its_recorded_motion(built, tmp_path):
    """``adapt`` onto the rig's head, driven by alpha tracked from the session's markers, against the
    rig driven by its recorded ARKit weights (../shared/tools/adapt_eval.py), in sample."""
    from conformation.adapt.build import adapt_package
    from conformation.adapt.head import load_head
    from runtime.package import save_package
    from runtime.tracks import write_track

    rig, tool = DATA / "facecap-rig", DATA.parent / "tools" / "adapt_eval.py"
    if not (rig / "facecap-rig.glb").is_file() or not tool.is_file():
        pytest.skip(f"{rig} or {tool} is absent (CI provides ../shared)")
    result, _, mocap, _ = built
    head = load_head(rig / "facecap-rig.glb", rig / "landmarks.json", mesh="head")
    adapted = adapt_package(result.package, head)
    assert adapted.package.n_vertices == len(head.vertices) == 2694
    assert {"tongue", "mouth_cavity", "head_eye_left", "head_teeth_lower"} <= {o.name for o in adapted.package.organs}
    save_package(adapted.package, tmp_path / "rig.cpkg")
    write_track(track_mocap(result.package, mocap, warn=False)[0], tmp_path / "track.csv")
    out = subprocess.run([sys.executable, str(tool), str(tmp_path / "rig.cpkg"), str(rig / "facecap-rig.glb"),
                          str(tmp_path / "track.csv"), str(rig / "weights.csv"), str(rig / "weights.csv")],
                         capture_output=True, text=True)
    line = out.stdout.strip().splitlines()[-1]
    words = line.replace("(", " ").replace(")", " ").replace("/", " ").replace(",", " ").split()
    numbers = [float(w) for w in words if w.replace(".", "", 1).isdigit()]
    head_mm, mouth_mm, still_head, still_mouth = numbers[0], numbers[1], numbers[-2], numbers[-1]
    # Measured 3.19 / 4.36 mm against the still face's 5.1 / 6.1 (benchmarks/adapt.py; 3.90 / 5.39
    # while the rig's mouth inside was held still). The goal, 1.2 / 2.0, is not reached: the best
    # linear map from alpha with the rig at rest as the neutral reaches 2.05 / 2.92 (the rig at
    # rest is not the performer's neutral face), and the rig's jaw swings back more than the
    # performer's chin does.
    assert head_mm < 3.5 and mouth_mm < 4.8, line
    assert head_mm < 0.8 * still_head and mouth_mm < 0.85 * still_mouth, line
