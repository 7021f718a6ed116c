"""Teeth where a person's are: the mandible from the lip and chin, the incisors' depth, the shade."""

import numpy as np
import pytest

from conformation.organs.build import FaceModel
from conformation.organs.fitting import INCISOR_AGREE_MM, INCISOR_BEHIND_MM, incisor_depth
from conformation.organs.mandible import (CONDYLE_BELOW_MM, CONDYLE_FORWARD_MM, condyles_from_tragions,
                                          jaw_from_face, lower_incisor_edge)
from conformation.organs.shading import SHADES, gradient, shaded
from runtime.gl.organs import merged_by_motion
from conformation.organs.jaw import jaw_motion
from runtime.organs import rigid_transform, rotation_matrix
from runtime.package import Organ, Parameter, RigidMotion

# A toy face: landmark vertices only (mm; x left, y up, z forward), no faces needed.
POINTS = {
    "tragion_l": (70.0, 0.0, -40.0), "tragion_r": (-70.0, 0.0, -40.0),
    "cheilion_l": (22.0, -55.0, 60.0), "cheilion_r": (-22.0, -55.0, 60.0),
    "stomion_upper": (0.0, -54.0, 72.0), "stomion_lower": (0.0, -56.0, 72.0),
    "labrale_superius": (0.0, -46.0, 78.0), "subnasale": (0.0, -30.0, 78.0),
    "fdp:2.2": (0.0, -54.5, 73.0), "fdp:2.3": (0.0, -57.0, 73.5), "fdp:2.10": (0.0, -85.0, 70.0),
}


def _toy_face(open_column):
    """FaceModel with jaw_open moving the vertices by ``open_column`` (V, 3) mm per SD."""
    names = list(POINTS)
    mean = np.array([POINTS[n] for n in names], dtype=np.float64)
    landmarks = {n: i for i, n in enumerate(names) if not n.startswith("fdp:")}
    fdp = {n[4:]: i for i, n in enumerate(names) if n.startswith("fdp:")}
    basis = np.asarray(open_column, dtype=np.float64)[None]
    return FaceModel(mean=mean, basis=basis, faces=np.zeros((0, 3), np.int64), parameters=[Parameter("jaw_open")],
                     landmarks=landmarks, fdp=fdp)


def test_the_condyles_sit_in_front_of_and_below_the_tragions():
    face = _toy_face(np.zeros((len(POINTS), 3)))
    pivot, axis = condyles_from_tragions(face.mean, face.landmarks)
    assert axis == pytest.approx([1.0, 0.0, 0.0])
    assert pivot == pytest.approx([0.0, -CONDYLE_BELOW_MM, -40.0 + CONDYLE_FORWARD_MM])
    assert condyles_from_tragions(face.mean, {}) is None


def test_the_jaw_fit_recovers_a_turn_and_glide_that_carry_the_lower_lip():
    # Known answer: the lower lip (FDP 2.3) and the chin ride a mandible that turns 12 degrees per
    # SD about the anatomical condyles and glides 2 mm forward per SD: with the lip's witness at
    # the incisors' edge (where the placement puts them), the fit gives back that motion.
    face = _toy_face(np.zeros((len(POINTS), 3)))
    pivot, axis = condyles_from_tragions(face.mean, face.landmarks)
    theta, glide = np.deg2rad(12.0), np.array([0.0, 0.0, 2.0])
    edge = lower_incisor_edge(face.mean, face.landmarks, face.fdp)
    column = np.zeros((len(POINTS), 3))
    for name, point in (("fdp:2.3", edge), ("fdp:2.10", face.mean[list(POINTS).index("fdp:2.10")])):
        # The face is linear in alpha: its column is the motion's chord over one SD.
        moved = pivot + rotation_matrix(axis, np.rad2deg(theta)) @ (point - pivot) + glide
        column[list(POINTS).index(name)] = moved - point
    estimate = jaw_from_face(_toy_face(column), face.fdp, occlusion=np.zeros(1))
    assert estimate.source == "lip and chin"
    assert estimate.pivot == pytest.approx(pivot)
    # The face is linear (the chord), the mandible turns (the arc): over the jaw's range the
    # fitted motion carries the incisors' edge with the lower lip within 2.5 mm of its 50 mm travel.
    motion = jaw_motion(estimate, ["jaw_open"])
    lip = column[list(POINTS).index("fdp:2.3")]
    for a in np.linspace(0.5, 2.5, 5):
        t = rigid_transform(motion, [a], ["jaw_open"])
        assert np.linalg.norm(t[:3, :3] @ edge + t[:3, 3] - (edge + a * lip)) < 2.5
    assert 8.0 < estimate.degrees_per_sd < 14.0 and estimate.residual_fraction < 0.1


def test_without_tragions_the_face_fit_gives_way_to_the_fleshpoint_fit():
    face = _toy_face(np.zeros((len(POINTS), 3)))
    face.landmarks = {k: v for k, v in face.landmarks.items() if not k.startswith("tragion")}
    assert jaw_from_face(face, face.fdp, occlusion=np.zeros(1)) is None


def test_the_upper_incisors_sit_behind_the_inner_lip_near_what_the_outer_landmarks_say():
    face = _toy_face(np.zeros((len(POINTS), 3)))
    depth = incisor_depth(face.mean, face.landmarks, face.fdp)
    assert depth["estimates_mm"]["fdp:2.2"] == pytest.approx(73.0 - INCISOR_BEHIND_MM["fdp:2.2"])
    outer = [78.0 - INCISOR_BEHIND_MM["labrale_superius"], 78.0 - INCISOR_BEHIND_MM["subnasale"]]
    expected = np.clip(73.0 - INCISOR_BEHIND_MM["fdp:2.2"], min(outer) - INCISOR_AGREE_MM,
                       max(outer) + INCISOR_AGREE_MM)
    assert depth["labial_z_mm"] == pytest.approx(expected)
    # A mis-picked FDP 2.2 far in front cannot carry the teeth out of the lip.
    moved = face.mean.copy()
    moved[face.fdp["2.2"], 2] += 30.0
    assert incisor_depth(moved, face.landmarks, face.fdp)["labial_z_mm"] == pytest.approx(
        max(outer) + INCISOR_AGREE_MM)
    assert incisor_depth(face.mean, {}, {}) is None


def _tooth_organ(name, z):
    vertices = np.array([[0.0, 0.0, z[0]], [1.0, 0.0, z[1]], [0.0, 1.0, z[2]]], dtype=np.float32)
    return Organ(name=name, vertices=vertices, faces=np.array([[0, 1, 2]], np.int32),
                 motion=RigidMotion(pivot=np.zeros(3), steps=[]), colour=(1.0, 1.0, 1.0))


def test_the_shade_runs_from_the_front_colour_to_the_back_colour():
    organ = shaded(_tooth_organ("upper_teeth", (10.0, 0.0, 5.0)))
    front, back = SHADES["upper_teeth"]
    assert organ.colour is None and organ.texture.shape[0] == 1
    assert organ.uv[:, 0] == pytest.approx([0.0, 1.0, 0.5])
    assert organ.texture[0, 0] == pytest.approx(np.round(np.array(front) * 255), abs=0.5)
    assert organ.texture[0, -1] == pytest.approx(np.round(np.array(back) * 255), abs=0.5)
    # Never paper white, and the back darker than the front.
    assert organ.texture[0, 0].max() < 250 and organ.texture[0, -1].sum() < 0.6 * organ.texture[0, 0].sum()
    assert shaded(_tooth_organ("mouth_cavity", (0.0, 1.0, 2.0))).texture is None


def _bilinear_row(texture, u):
    """What a GL linear sampler returns on a one-row texture at u (clamped)."""
    width = texture.shape[1]
    x = np.clip(u * width - 0.5, 0.0, width - 1.0)
    i = np.floor(x).astype(int)
    j = np.minimum(i + 1, width - 1)
    f = (x - i)[:, None]
    return (1 - f) * texture[0, i].astype(float) + f * texture[0, j].astype(float)


def test_merged_organs_sample_each_part_from_its_own_strip():
    teeth = shaded(_tooth_organ("upper_teeth", (10.0, 0.0, 5.0)))
    gums = _tooth_organ("upper_gums", (0.0, 1.0, 2.0))
    gums = Organ(name=gums.name, vertices=gums.vertices, faces=gums.faces, motion=gums.motion, colour=(0.8, 0.4, 0.45))
    (merged,) = merged_by_motion([teeth, gums])
    got = _bilinear_row(merged.texture, merged.uv[:, 0].astype(np.float64))
    want_teeth = _bilinear_row(teeth.texture, teeth.uv[:, 0].astype(np.float64))
    assert got[:3] == pytest.approx(want_teeth, abs=1e-3)
    assert got[3:] == pytest.approx(np.tile(np.round(np.array([0.8, 0.4, 0.45]) * 255), (3, 1)), abs=1e-3)


def test_the_gradient_is_monotone():
    g = gradient((1.0, 1.0, 1.0), (0.0, 0.0, 0.0)).astype(int)[0, :, 0]
    assert np.all(np.diff(g) <= 0) and g[0] == 255 and g[-1] == 0
