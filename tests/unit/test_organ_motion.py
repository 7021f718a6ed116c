"""The numpy reference of organ motion: rotations, their order, ranges, linear organs."""

import numpy as np
import pytest

from runtime.geometry.model import articulate
from runtime.organs import organ_normals, organ_vertices, rigid_transform, rotation_matrix
from runtime.package import PARAMETER_NAMES, LinearMotion, Organ, RigidMotion, RigidStep

X, Y, Z = np.eye(3)


def test_rotation_matrix_known_answers():
    np.testing.assert_allclose(rotation_matrix(Z, 90) @ X, Y, atol=1e-15)
    np.testing.assert_allclose(rotation_matrix(X, 90) @ Y, Z, atol=1e-15)
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    r = rotation_matrix(axis, 37.0)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(r @ axis, axis, atol=1e-15)
    assert np.isclose(np.linalg.det(r), 1.0)
    np.testing.assert_allclose(np.trace(r), 1 + 2 * np.cos(np.deg2rad(37.0)))


def test_the_pivot_stays_and_translations_add():
    pivot = np.array([3.0, -10.0, 6.0])
    motion = RigidMotion(pivot=pivot, steps=[
        RigidStep("jaw_open", axis=X, degrees_per_sd=3.0),
        RigidStep("jaw_advance", axis=X, degrees_per_sd=0.0, translation_mm_per_sd=np.array([0, 0, 1.6]))])
    alpha = np.zeros(6)
    alpha[0], alpha[4] = 2.0, -1.5
    t = rigid_transform(motion, alpha, PARAMETER_NAMES)
    np.testing.assert_allclose(t[:3, :3] @ pivot + t[:3, 3], pivot + [0, 0, -2.4])
    np.testing.assert_allclose(t[:3, :3], rotation_matrix(X, 6.0))
    np.testing.assert_allclose(rigid_transform(motion, np.zeros(6), PARAMETER_NAMES), np.eye(4))


def test_rotations_compose_in_parameter_order_first_applied_first():
    motion = RigidMotion(pivot=np.zeros(3), steps=[
        RigidStep("jaw_open", axis=Z, degrees_per_sd=90.0), RigidStep("lip_round", axis=X, degrees_per_sd=90.0)])
    t = rigid_transform(motion, [1, 1, 0, 0, 0, 0], PARAMETER_NAMES)
    # x -> (Rz 90) y -> (Rx 90) z; the other order would give x -> x -> y.
    np.testing.assert_allclose(t[:3, :3] @ X, Z, atol=1e-15)


def test_a_range_clamps_the_parameter_before_it_moves_the_organ():
    motion = RigidMotion(pivot=np.zeros(3), steps=[
        RigidStep("jaw_open", axis=X, degrees_per_sd=3.0, translation_mm_per_sd=np.array([0, 1.0, 0]),
                  range=(0.0, 2.0))])
    at = {a: rigid_transform(motion, [a, 0, 0, 0, 0, 0], PARAMETER_NAMES) for a in (-3.0, 0.0, 2.0, 3.0)}
    np.testing.assert_allclose(at[-3.0], at[0.0])
    np.testing.assert_allclose(at[3.0], at[2.0])
    assert not np.allclose(at[2.0], at[0.0])


def test_unknown_step_parameter_is_a_key_error():
    motion = RigidMotion(pivot=np.zeros(3), steps=[RigidStep("tongue_tip", axis=X, degrees_per_sd=1.0)])
    with pytest.raises(KeyError, match="tongue_tip"):
        rigid_transform(motion, np.zeros(6), PARAMETER_NAMES)


def test_a_rigid_organ_follows_the_phantoms_jaw_where_the_jaw_weight_is_one():
    from conformation.phantom.head import make_phantom
    from conformation.phantom.motion import AMPLITUDES

    phantom = make_phantom(0, texture_size=16)
    rig = phantom.rig
    rigid = np.flatnonzero(rig.w_jaw == 1.0)
    assert len(rigid) > 100
    jaw = RigidMotion(pivot=np.array([0.0, rig.condyle[0], rig.condyle[1]]), steps=[
        RigidStep("jaw_open", axis=X, degrees_per_sd=AMPLITUDES["jaw_open_deg"]),
        RigidStep("jaw_advance", axis=X, translation_mm_per_sd=np.array([0, 0, AMPLITUDES["jaw_advance_z"]]))])
    faces = np.array([[0, 1, 2]], np.int32)
    organ = Organ("lower_teeth", phantom.neutral[rigid].astype(np.float32), faces, jaw, colour=(1, 1, 1))
    for alpha in ([2.5, 0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 1.5, 0], [3.0, 0, 0, 0, -2.0, 0]):
        # The rig's advance is added after its rotation, as the organ's translation is.
        truth = phantom.shape(np.array(alpha, float))[rigid]
        np.testing.assert_allclose(organ_vertices(organ, alpha, PARAMETER_NAMES), truth, atol=1e-4)


def test_a_linear_organ_is_articulated_as_the_face():
    rng = np.random.default_rng(3)
    vertices = rng.normal(size=(5, 3)).astype(np.float32)
    basis = rng.normal(size=(6, 5, 3)).astype(np.float32)
    faces = np.array([[0, 1, 2], [1, 3, 2], [2, 3, 4]], np.int32)
    organ = Organ("tongue", vertices, faces, LinearMotion(basis=basis), colour=(0.7, 0.3, 0.3))
    alpha = rng.normal(size=6)
    np.testing.assert_allclose(organ_vertices(organ, alpha, PARAMETER_NAMES), articulate(vertices, basis, alpha))
    normals = organ_normals(organ, alpha, PARAMETER_NAMES)
    np.testing.assert_allclose(np.linalg.norm(normals[:5], axis=1), 1.0)
