"""Live Link Face takes as tracks and tracks as takes, through a calibration (no data needed)."""

import numpy as np
import pytest

from runtime.pose import pose_matrix
from runtime.package import Calibration
from runtime.rigs.capture import capture_to_track, head_angles, read_capture_track, track_to_capture, write_weights
from runtime.rigs.livelink import LiveLinkCapture, write_livelink_csv
from runtime.rigs.names import ARKIT
from runtime.rigs.output import CalibrationMissing
from runtime.tracks.timeline import Track

from .test_package import make_package


def arkit_package(rotation=np.eye(3)):
    """Rig shapes = the package's basis (the first six ARKit names): weights = 0.2 + alpha, alpha = w - 0.2."""
    package = make_package()
    p = package.n_parameters
    d = np.asarray(package.basis, dtype=np.float64).reshape(p, -1)
    c = 0.2 * d.sum(axis=0)
    normal = d @ d.T
    package.calibration = Calibration(
        scheme="arkit", names=list(ARKIT[:p]), rig={}, method="geometry", shapes=package.basis, normal=normal,
        rhs=np.concatenate([(d @ c)[:, None], normal], axis=1),
        inverse=np.concatenate([-np.linalg.solve(normal, d @ c)[:, None], np.eye(p)], axis=1),
        fit={"rotation": np.asarray(rotation).tolist()})
    return package


def test_head_angles_are_the_pose_composed_with_the_rig_placement():
    turn = pose_matrix(0.0, 10.0, 0.0, 0, 0, 0)[:3, :3]                 # the rig sits turned 10 degrees
    yaw, pitch, roll = head_angles([[0.0, 5.0, 0.0]], turn)[0]
    assert np.degrees(yaw) == pytest.approx(15.0) and abs(pitch) < 1e-12 and abs(roll) < 1e-12


def test_track_to_take_and_back():
    rotation = pose_matrix(2.0, -3.0, 1.0, 0, 0, 0)[:3, :3]
    package = arkit_package(rotation)
    t = np.arange(4) / 30
    alpha = np.array([[0.1, 0.3, 0.0, 0.2, 0.5, 0.0]] * 4) * np.arange(1, 5)[:, None] / 4
    pose = np.array([[4.0, -6.0, 2.0]] * 4)
    track = Track(t, np.concatenate([alpha, pose], axis=1), package.parameter_names + ("head_pitch", "head_yaw", "head_roll"))
    take = track_to_capture(track, package)
    assert take.fps == 30 and take.weights.shape == (4, 52)
    np.testing.assert_allclose(take.weights[:, :6], alpha + 0.2, atol=1e-9)
    assert not take.weights[:, 6:].any()
    back = capture_to_track(take, package)
    np.testing.assert_allclose(back.values[:, :6], alpha, atol=1e-9)
    np.testing.assert_allclose(back.values[:, 6:], pose, atol=1e-9)


def test_a_take_through_a_file(tmp_path):
    package = arkit_package()
    take = LiveLinkCapture(times=np.arange(3) / 60, weights=np.full((3, 52), 0.25), head=np.zeros((3, 3)),
                           eyes=np.zeros((3, 6)), fps=60)
    path = tmp_path / "take.csv"
    write_livelink_csv(take, path)
    track = read_capture_track(path, package, fps=60)
    np.testing.assert_allclose(track.values[:, :6], 0.05, atol=1e-6)
    np.testing.assert_allclose(track.times, [0, 1 / 60, 2 / 60])
    with pytest.raises(CalibrationMissing, match=r"take\.csv: calibration: expected a package calibrated against an "
                                                 r"ARKit rig .*found none"):
        read_capture_track(path, make_package())


def test_viseme_weights_written_as_csv(tmp_path):
    package = arkit_package()
    track = Track(np.array([0.0, 0.5]), np.zeros((2, 6)), package.parameter_names)
    names = write_weights(track, package, tmp_path / "v.csv", "vrm")
    lines = (tmp_path / "v.csv").read_text().splitlines()
    assert names == ("aa", "ih", "ou", "ee", "oh") and lines[0] == "time,aa,ih,ou,ee,oh" and len(lines) == 3
