"""The builder end to end on a small phantom session (known truth) and the CLI."""

import argparse
from pathlib import Path

import numpy as np
import pytest

from conformation.speaker.generic import load_generic

from conformation.speaker.pipeline import build_session

from conformation.speaker.settings import BuildSettings

from conformation.speaker.tracking import track_mocap
from conformation.speaker.mocap import read_mocap
from conformation.phantom.head import make_phantom
from conformation.phantom.session import write_phantom_session
from conformation.speaker.sessions import SessionError, load_session
from conformation.registration import place
from runtime.package import PARAMETER_NAMES, load_package, save_package
from runtime.parameters import HEAD_CHANNELS

@pytest.fixture(scope="module")
def phantom_build(tmp_path_factory):
    root = tmp_path_factory.mktemp("phantom")
    ph = make_phantom(1)
    info = write_phantom_session(root / "train", 1, n_frames=40, n_face=150, phantom=ph, with_textures=False,
                                 photos=False)
    held = write_phantom_session(root / "held", 1, n_frames=24, n_face=150, phantom=ph, with_textures=False,
                                 photos=False, trajectory_seed=101)
    session = load_session(root / "train")
    generic = load_generic(session.generic_mesh, session.generic_landmarks)
    result = build_session(session, generic, settings=BuildSettings(linear=None, levels=0))
    return ph, info, held, session, result, root


def test_session_reads_groups_gaps_and_removes_head_motion(phantom_build):
    _ph, _info, _, session, _, _ = phantom_build
    assert {"lips", "lip_contour", "jaw", "chin", "throat", "skull"} <= set(session.groups)
    assert len(session.groups["lip_contour"]) == 30
    assert len(session.gaps) == 4 and all(g.action == "interpolated" for g in session.gaps)
    # Head motion up to several degrees is removed down to the noise (0.2 mm per coordinate).
    assert session.head_motion.summary()["rotation_max_deg"] > 2
    clean = np.load(Path(session.root) / "truth.npz")["clean"]
    assert np.sqrt(np.nanmean((session.points - clean) ** 2)) < 0.4
    assert session.frame_labels[0] == "neutral" and "a" in session.frame_labels.values()


def test_guided_pca_matches_the_phantom_truth(phantom_build):
    _, info, _, _, result, _ = phantom_build
    m = result.model
    assert m.names == list(PARAMETER_NAMES)
    assert m.explained > 0.95
    corr = [np.corrcoef(m.scores[:, k], info["alpha"][:, k])[0, 1] for k in range(6)]
    assert min(corr) > 0.9, corr                     # signs by rule: every correlation positive


def test_package_round_trip_places_markers_and_tracks_held_out_frames(phantom_build, tmp_path):
    ph, _, held, session, result, root = phantom_build
    save_package(result.package, tmp_path / "s.cpkg")
    pk = load_package(tmp_path / "s.cpkg")
    assert set(pk.fleshpoints) == set(session.labels) and set(session.skull) <= set(pk.fleshpoints)
    # Markers placed from M + A alpha reproduce the training frames.
    loc = np.array([pk.fleshpoints[s] for s in session.labels])
    placed = place(pk.articulate(result.model.scores), pk.faces, loc[:, 0].astype(int), loc[:, 1:])
    assert np.mean(np.linalg.norm(placed - session.points, axis=-1)) < 1.0
    track, _info = track_mocap(pk, read_mocap(root / "held" / "markers.c3d"))
    truth = held["alpha"]
    for k in (0, 1, 2, 5):
        assert np.corrcoef(track.values[:, k], truth[:, k])[0, 1] > 0.95
    err = np.linalg.norm(pk.articulate(track.values) - ph.shape(truth), axis=-1)
    assert err.mean() < 1.0


def test_cli_build_and_track(phantom_build, tmp_path):
    from talkinghead.cmd_build import register_build, register_track

    _, _, _, _, _, root = phantom_build
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    register_build(sub, argparse.HelpFormatter)
    register_track(sub, argparse.HelpFormatter)
    args = parser.parse_args(["build", str(root / "train"), "-o", str(tmp_path / "p.cpkg"), "--levels", "0", "-q"])
    args.run(args)
    args = parser.parse_args(["track", str(tmp_path / "p.cpkg"), str(root / "held" / "markers.c3d"),
                              "-o", str(tmp_path / "t.csv")])
    args.run(args)
    header = (tmp_path / "t.csv").read_text().splitlines()[0]
    assert header == "time," + ",".join(PARAMETER_NAMES + HEAD_CHANNELS)


def test_track_writes_the_head_motion_the_phantom_made(phantom_build):
    from runtime.pose import pose_matrix
    from runtime.tracks import head_pose_centre

    _, _, held, _, result, root = phantom_build
    truth = np.load(root / "held" / "truth.npz")
    track, _ = track_mocap(result.package, read_mocap(root / "held" / "markers.c3d"), head_pose=True)
    assert track.parameters == PARAMETER_NAMES + HEAD_CHANNELS
    centre = head_pose_centre(result.package)
    for k, row in enumerate(track.values[:, 6:]):
        pose = pose_matrix(*row, centre=centre)
        rot, shift = pose[:3, :3], pose[:3, 3]
        # the phantom's room = R head + t, with the head frame the package's (neutral frame 0)
        angle = np.degrees(np.arccos(np.clip((np.trace(rot.T @ truth["rotations"][k]) - 1) / 2, -1, 1)))
        assert angle < 0.3, (k, angle)
        np.testing.assert_allclose(shift, truth["translations"][k], atol=0.5)
    assert np.abs(track.values[:, 6:9]).max() > 1.0  # the phantom turns its head by degrees


def test_landmark_naming_an_absent_point_is_refused(phantom_build, tmp_path):
    write_phantom_session(tmp_path, 1, n_frames=16, n_face=60, with_textures=False, phantom=phantom_build[0],
                          photos=False)
    text = (tmp_path / "session.toml").read_text().replace('pronasale = "pronasale"', 'pronasale = "nose_tip"')
    (tmp_path / "session.toml").write_text(text)
    with pytest.raises(SessionError, match="nose_tip"):
        load_session(tmp_path)


def test_without_photos_the_build_records_no_texture_model(phantom_build):
    result = phantom_build[4]
    assert result.package.textures is None           # generic without texture, session without photos
    assert result.summary["appearance"]["model"] == "none"
    assert "no photos" in result.summary["appearance"]["reason"]


def test_phantom_builds_carry_the_mpeg4_layer_and_fap_streams_play(phantom_build):
    from conformation.phantom.fdp import MOUTH_FDP
    from runtime.mpeg4.basis import FapStream, faps_to_track

    pk = phantom_build[4].package
    assert set(MOUTH_FDP) <= set(pk.fdp) and {"MNS", "MW", "ES", "ENS"} <= set(pk.fapu)
    assert pk.fdp["8.3"] == pk.landmarks["cheilion_l"] and pk.fdp["9.15"] == pk.landmarks["subnasale"]
    mask = np.zeros((2, 68), bool)
    mask[:, 2] = True                                   # open_jaw
    values = np.zeros((2, 68))
    values[1, 2] = 400.0
    track = faps_to_track(FapStream(fps=25.0, mask=mask, values=values), pk)
    assert track.values[1, 0] > track.values[0, 0] + 0.5
