"""The organ wing: generic meshes, the clearance measure, the jaw fit, the placement."""

import numpy as np
import pytest

from conformation.organs.build import MAX_PUSH_MM
from conformation.organs.clearance import column_clearance, sweep_alphas
from conformation.organs.dentition import LOWER_TEETH, OVERBITE, UPPER_TEETH, arch_point, dentition
from conformation.organs.jaw import estimate_jaw, rotation_fit
from conformation.organs.meshes import signed_volume
from conformation.organs.soft import cavity, tongue
from runtime.organs import organ_vertices
from runtime.package import PARAMETER_NAMES, Parameter


def closed(mesh):
    """Every edge in exactly two faces, once each way (closed, consistently oriented)."""
    f = mesh.faces
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    pairs, counts = np.unique(directed, axis=0, return_counts=True)
    if (counts != 1).any():
        return False
    reverse = {tuple(p) for p in pairs}
    return all((b, a) in reverse for a, b in pairs)


@pytest.mark.parametrize("jaw", ["upper", "lower"])
def test_arches_are_closed_outward_meshes_of_teeth_and_gums(jaw):
    arch = dentition(jaw)
    for mesh in (arch.teeth, arch.gums):
        assert closed(mesh) and signed_volume(mesh.vertices, mesh.faces) > 0
    assert len(arch.names) == 2 * len(UPPER_TEETH) == 14
    assert arch.names[0] == "r_second_molar" and arch.names[-1] == "l_second_molar"
    # Symmetric about the midline.
    np.testing.assert_allclose(np.sort(arch.teeth.vertices[:, 0]), np.sort(-arch.teeth.vertices[:, 0]), atol=1e-9)


def test_the_upper_incisal_edges_meet_at_the_origin_behind_the_lower_labial_faces():
    upper, lower = dentition("upper"), dentition("lower")
    v = upper.teeth.vertices
    near = np.abs(v[:, 0]) < 3.0
    assert abs(v[near, 1].min()) < 0.5                          # the incisal edges at y = 0
    assert abs(v[near & (v[:, 1] < 2.5), 2].max()) < 1e-9        # labial faces touch z = 0
    # Lower incisors behind the upper ones (overjet), their edges above the upper edges (overbite).
    w = lower.teeth.vertices
    front = np.abs(w[:, 0]) < 3.0
    assert abs(w[front, 1].max() - OVERBITE) < 0.3
    lingual = v[near & (np.abs(v[:, 1] - OVERBITE) < 1.0), 2].min()
    assert -0.5 < lingual - w[front & (np.abs(w[:, 1] - OVERBITE) < 1.0), 2].max() < 0.5


def test_arch_widths_are_those_of_mean_adult_arches():
    upper = dentition("upper")
    canine = upper.centres[[upper.names.index("r_canine"), upper.names.index("l_canine")]]
    molar = upper.centres[[upper.names.index("r_first_molar"), upper.names.index("l_first_molar")]]
    assert 27.0 < np.ptp(canine[:, 0]) < 36.0 and 45.0 < np.ptp(molar[:, 0]) < 56.0
    assert sum(t.width for t in LOWER_TEETH) < sum(t.width for t in UPPER_TEETH)
    points, tangents, normals = arch_point(np.array([-20.0, 0.0, 20.0]))
    np.testing.assert_allclose(np.linalg.norm(tangents, axis=1), 1.0)
    np.testing.assert_allclose(np.einsum("ij,ij->i", tangents, normals), 0.0, atol=1e-12)
    np.testing.assert_allclose(normals[1], [0, 0, 1])


def test_the_cavity_faces_inward_and_the_tongue_outward():
    assert closed(cavity()) and signed_volume(cavity().vertices, cavity().faces) < 0
    assert closed(tongue()) and signed_volume(tongue().vertices, tongue().faces) > 0


def slab(z, *, facing_back=True):
    """Two triangles covering [-10, 10]^2 at depth z, facing -z (an inner surface) or +z."""
    v = np.array([[-10, -10, z], [10, -10, z], [10, 10, z], [-10, 10, z]], float)
    f = np.array([[0, 2, 1], [0, 3, 2]]) if facing_back else np.array([[0, 1, 2], [0, 2, 3]])
    return v, f


def test_column_clearance_known_answers():
    v, f = slab(5.0)
    points = np.array([[0, 0, 0.0], [3, -4, 7.0], [20, 0, 0.0], [9.9, 9.9, 4.5]])
    np.testing.assert_allclose(column_clearance(points, v, f), [5.0, -2.0, np.inf, 0.5])
    # A surface facing forward (skin leaving tissue) is no inner surface.
    v2, f2 = slab(5.0, facing_back=False)
    assert np.isinf(column_clearance(points, v2, f2)).all()
    # Inner surfaces behind z_min do not count; the nearest one in front does.
    both_v = np.concatenate([v, slab(-30.0)[0], slab(2.0)[0]])
    both_f = np.concatenate([f, f + 4, f + 8])
    np.testing.assert_allclose(column_clearance(points[:1], both_v, both_f, z_min=-20.0), [2.0])
    np.testing.assert_allclose(column_clearance(points[:1], both_v, both_f), [-30.0])


def test_sweep_alphas_visits_each_parameter_over_its_range_and_the_floor():
    params = [Parameter(n) for n in PARAMETER_NAMES[:3]]
    alphas = sweep_alphas(params, steps=5, floor={"jaw_open": -0.5})
    assert alphas[:, 0].min() == -0.5 and alphas[:, 0].max() == 3.0 and alphas[:, 1].min() == -3.0
    assert len(alphas) == 1 + 3 * 5 + 8


def test_box_corners_are_all_up_to_8_parameters_then_256_seeded_ones():
    from conformation.organs.clearance import box_corners

    every = box_corners(-np.ones(8), np.ones(8))
    assert every.shape == (256, 8) and len(np.unique(every, axis=0)) == 256
    lo, hi = -np.arange(1.0, 11.0), np.arange(1.0, 11.0)
    some = box_corners(lo, hi)
    assert some.shape == (256, 10) and len(np.unique(some, axis=0)) == 256
    assert np.all((some == lo) | (some == hi))
    np.testing.assert_array_equal(some, box_corners(lo, hi))                # the same every call
    params = [Parameter(f"p{k}") for k in range(12)]
    assert len(sweep_alphas(params, steps=3)) == 1 + 12 * 3 + 256


def rotation_case(seed=0, n=60, noise=0.02):
    rng = np.random.default_rng(seed)
    points = rng.uniform([-50, -110, -20], [50, -40, 90], size=(n, 3))
    axis = np.array([0.99, 0.1, -0.05])
    axis /= np.linalg.norm(axis)
    pivot = np.array([1.0, -12.0, 4.0])
    omega = np.deg2rad(3.0) * axis
    column = np.cross(omega, points - pivot) + rng.normal(scale=noise, size=(n, 3))
    return points, column, axis, pivot


def test_rotation_fit_recovers_a_known_twist():
    points, column, axis, pivot = rotation_case(noise=0.0)
    omega, v, residual = rotation_fit(points, column)
    np.testing.assert_allclose(omega, np.deg2rad(3.0) * axis, atol=1e-12)
    np.testing.assert_allclose(v, -np.cross(omega, pivot), atol=1e-10)
    assert residual.max() < 1e-10


def test_the_jaw_fit_drops_points_that_only_partly_follow_the_bone():
    points, column, axis, pivot = rotation_case()
    column[:12] *= 0.4                                          # skin near the jaw's edge
    estimate = estimate_jaw(points, column, np.tile([0.0, 0.0, 1.6], (len(points), 1)))
    assert estimate.points_used == len(points) - 12
    assert np.degrees(np.arccos(estimate.axis @ axis)) < 0.2
    offset = estimate.pivot - pivot
    assert np.linalg.norm(offset - (offset @ axis) * axis) < 0.2
    assert abs(estimate.degrees_per_sd - 3.0) < 0.02
    np.testing.assert_allclose(estimate.advance_mm_per_sd, [0, 0, 1.6])


def test_a_jaw_that_does_not_turn_is_refused():
    points, _, _, _ = rotation_case()
    with pytest.raises(ValueError, match="do not rotate"):
        estimate_jaw(points, np.zeros_like(points))


@pytest.fixture(scope="module")
def phantom_with_organs():
    from conformation.phantom.head import make_phantom, phantom_package

    return make_phantom(0, texture_size=16), phantom_package(0, texture_size=16)


def test_phantom_organs_are_the_six_and_ride_its_true_jaw(phantom_with_organs):
    phantom, package = phantom_with_organs
    # The mouth's six, then the eyes' organs (conformation/phantom/eyes.py).
    assert [o.name for o in package.organs][:6] == ["upper_teeth", "lower_teeth", "upper_gums", "lower_gums",
                                                    "tongue", "mouth_cavity"]
    jaw = package.organ("lower_teeth").motion
    np.testing.assert_allclose(jaw.pivot[1:], phantom.rig.condyle)
    assert [s.parameter for s in jaw.steps] == ["jaw_open", "jaw_advance"]
    assert package.organ("upper_teeth").motion.steps == []
    # The jaw never closes past occlusion (alpha = 0 on the phantom).
    names = package.parameter_names
    closed_pose = organ_vertices(package.organ("lower_teeth"), [-2.5, 0, 0, 0, 0, 0], names)
    np.testing.assert_allclose(closed_pose, organ_vertices(package.organ("lower_teeth"), np.zeros(6), names))
    opened = organ_vertices(package.organ("lower_teeth"), [2.5, 0, 0, 0, 0, 0], names)
    assert opened[:, 1].mean() < closed_pose[:, 1].mean() - 5.0


def nearest_inner_surface(points, face, faces, z_min):
    """For each point, min (z_s - z_p) over the inner surfaces s (triangles facing backward) on
    its line along z in front of z_min: by brute force over every triangle, independent of the
    clearance module's grid (inf where the line meets none)."""
    tri = face[faces]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    d = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
    d = np.where(np.abs(d) > 1e-12, d, np.nan)
    inner = ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])) < 0
    out = np.full(len(points), np.inf)
    for i, (x, y, z0) in enumerate(points):
        w0 = ((b[:, 1] - c[:, 1]) * (x - c[:, 0]) + (c[:, 0] - b[:, 0]) * (y - c[:, 1])) / d
        w1 = ((c[:, 1] - a[:, 1]) * (x - c[:, 0]) + (a[:, 0] - c[:, 0]) * (y - c[:, 1])) / d
        w2 = 1.0 - w0 - w1
        z = w0 * a[:, 2] + w1 * b[:, 2] + w2 * c[:, 2]
        on = inner & (w0 >= 0) & (w1 >= 0) & (w2 >= 0) & (z >= z_min)
        if on.any():
            out[i] = float((z[on] - z0).min())
    return out


def test_phantom_teeth_stay_behind_the_lips_over_the_sweep(phantom_with_organs):
    _, package = phantom_with_organs
    report = package.provenance["organs"]
    stomion = np.array(report["placement"]["stomion_mm"])
    # The teeth sit at the landmarks' depth, moved back at most MAX_PUSH_MM by the sweep (a
    # retracted lip beyond that is reported, not paid for by teeth far behind the lips).
    depth = report["placement"]["incisor_depth"]["labial_z_mm"]
    assert depth - MAX_PUSH_MM - 0.05 <= report["placement"]["upper_labial_z_mm"] <= depth + 0.05
    # Known answer, by brute force: every front tooth point keeps the margin behind every inner
    # surface on its line (a tooth in or through a lip has one behind it: negative), at rest,
    # open and with the lips apart (within the sweep's 2 SD); and most of them do have a lip in
    # front.
    names = package.parameter_names
    z_min = stomion[2] - 60 * report["placement"]["scale"]
    checked = 0
    for values in ({}, {"jaw_open": 2.0}, {"lip_open": 2.0}):
        alpha = package.alpha_vector(values)
        face = package.articulate(alpha).astype(np.float64)
        for name in ("upper_teeth", "lower_teeth"):
            points = organ_vertices(package.organ(name), alpha, names)
            front = points[(np.abs(points[:, 0] - stomion[0]) < 10.0)
                           & (points[:, 2] > np.percentile(points[:, 2], 85))]
            clearance = nearest_inner_surface(front, face, package.faces, z_min)
            checked += int(np.isfinite(clearance).sum())
            assert clearance.min() >= report["margin_mm"] - 0.05, (values, name, clearance.min())
    assert checked > 50
    # The upper incisal edges at the stomion's height.
    upper = package.organ("upper_teeth").vertices
    front = np.abs(upper[:, 0] - stomion[0]) < 3.0
    assert abs(upper[front, 1].min() - stomion[1]) < 1.0
