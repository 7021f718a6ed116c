"""The head pose's numpy reference: conventions, composition order, rigidity checks (known answers)."""

import numpy as np
import pytest

from runtime.pose import PoseError, apply_pose, check_pose, pose_matrix
from runtime.errors import InputError

NOSE = np.array([0.0, 0.0, 1.0])  # the face looks toward +z
LEFT_EAR = np.array([1.0, 0.0, 0.0])  # x toward the subject's left
TOP = np.array([0.0, 1.0, 0.0])


def rotate(pose, direction):
    return np.asarray(pose)[:3, :3] @ direction


def test_zero_pose_is_the_identity():
    np.testing.assert_array_equal(pose_matrix(), np.eye(4))
    np.testing.assert_array_equal(pose_matrix(centre=(3.0, -4.0, 5.0)), np.eye(4))


def test_positive_pitch_nods_the_chin_down():
    nose = rotate(pose_matrix(pitch_deg=30.0), NOSE)
    np.testing.assert_allclose(nose, [0.0, -0.5, np.sqrt(0.75)], atol=1e-12)  # the face turns toward -y
    chin = rotate(pose_matrix(pitch_deg=30.0), np.array([0.0, -1.0, 0.5]))
    assert chin[1] < -1.0 and chin[2] < 0.5  # the chin moves down and back, toward the chest


def test_positive_yaw_turns_the_head_to_its_left():
    np.testing.assert_allclose(rotate(pose_matrix(yaw_deg=90.0), NOSE), LEFT_EAR, atol=1e-12)
    np.testing.assert_allclose(rotate(pose_matrix(yaw_deg=90.0), TOP), TOP, atol=1e-12)


def test_positive_roll_lifts_the_left_ear():
    np.testing.assert_allclose(rotate(pose_matrix(roll_deg=90.0), LEFT_EAR), TOP, atol=1e-12)
    np.testing.assert_allclose(rotate(pose_matrix(roll_deg=90.0), NOSE), NOSE, atol=1e-12)


def test_composition_is_roll_after_yaw_after_pitch():
    # R = Rz(roll) Ry(yaw) Rx(pitch), pitch applied first: pitch 90 takes the nose to -y, and yaw
    # (about y) keeps it there; with pitch applied last the nose would end at +x.
    np.testing.assert_allclose(rotate(pose_matrix(pitch_deg=90.0, yaw_deg=90.0), NOSE), -TOP, atol=1e-12)
    # Roll 90 about z then takes -y to +x.
    np.testing.assert_allclose(rotate(pose_matrix(90.0, 90.0, 90.0), NOSE), LEFT_EAR, atol=1e-12)
    roll, yaw, pitch = (pose_matrix(**{name: 90.0})[:3, :3] for name in ("roll_deg", "yaw_deg", "pitch_deg"))
    np.testing.assert_allclose(pose_matrix(90.0, 90.0, 90.0)[:3, :3], roll @ yaw @ pitch, atol=1e-12)


def test_rotation_is_about_the_centre_then_translated():
    centre = np.array([10.0, -20.0, 30.0])
    pose = pose_matrix(17.0, -41.0, 63.0, 1.0, 2.0, 3.0, centre=centre)
    np.testing.assert_allclose(apply_pose(centre[None], pose)[0], centre + [1.0, 2.0, 3.0], atol=1e-12)
    points = np.random.default_rng(0).normal(size=(20, 3)) * 50.0
    rot = pose[:3, :3]
    expected = (points - centre) @ rot.T + centre + [1.0, 2.0, 3.0]
    np.testing.assert_allclose(apply_pose(points, pose), expected, atol=1e-12)
    homogeneous = np.c_[points, np.ones(len(points))] @ pose.T
    np.testing.assert_allclose(apply_pose(points, pose), homogeneous[:, :3], atol=1e-12)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_array_equal(pose[3], [0.0, 0.0, 0.0, 1.0])


def test_check_pose_accepts_rigid_transforms_and_refuses_the_rest():
    assert check_pose(None) is None
    pose = pose_matrix(10.0, 20.0, 30.0, 4.0, 5.0, 6.0)
    np.testing.assert_array_equal(check_pose(pose), pose)
    check_pose(pose.astype(np.float32))  # a float32 round trip is still rigid enough
    scaled = pose.copy()
    scaled[:3, :3] *= 1.01
    mirrored = pose.copy()
    mirrored[:3, 0] *= -1.0
    projective = pose.copy()
    projective[3, 2] = 0.1
    for bad, what in ((np.eye(3), "shape"), (np.full((4, 4), np.nan), "finite"), (scaled, "rigid"),
                      (mirrored, "det"), (projective, "last row")):
        with pytest.raises(PoseError, match=what):
            check_pose(bad)
    assert issubclass(PoseError, InputError)
    with pytest.raises(PoseError, match="finite"):
        pose_matrix(np.nan)
