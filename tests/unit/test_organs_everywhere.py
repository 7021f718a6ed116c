"""Organs beyond the renderer: glTF nodes animated by the jaw, MPEG-4 jaw FAPs, ``info``."""

import numpy as np
import pytest

from render.gltf import accessor_array, glb_bytes, read_glb
from runtime.organs import organ_vertices, rigid_transform
from runtime.tracks import Track


@pytest.fixture(scope="module")
def phantom():
    from conformation.phantom.fdp import with_mpeg4
    from conformation.phantom.head import phantom_package

    # The mouth's organs only (the eyes' have their tests in test_eyes.py).
    return with_mpeg4(phantom_package(0, texture_size=32, n_samples=40, eyes=False))


def quaternion_matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_organs_are_nodes_under_the_face_with_their_meshes_and_materials(phantom):
    doc, blob = read_glb(glb_bytes(phantom))
    names = [n["name"] for n in doc["nodes"]]
    assert names[1:] == [o.name for o in phantom.organs]
    assert doc["nodes"][0]["children"] == list(range(1, 1 + len(phantom.organs)))
    for k, organ in enumerate(phantom.organs, start=1):
        mesh = doc["meshes"][doc["nodes"][k]["mesh"]]
        primitive = mesh["primitives"][0]
        positions = accessor_array(doc, blob, primitive["attributes"]["POSITION"])
        np.testing.assert_allclose(positions * 1e3, organ.vertices, atol=1e-3)
        pbr = doc["materials"][primitive["material"]]["pbrMetallicRoughness"]
        if organ.texture is None:
            np.testing.assert_allclose(pbr["baseColorFactor"][:3], organ.colour)
        else:                                   # the shaded organs: their gradient and its UVs
            assert "baseColorTexture" in pbr
            uv = accessor_array(doc, blob, primitive["attributes"]["TEXCOORD_0"])
            np.testing.assert_allclose(uv[:, 0], organ.uv[:, 0], atol=1e-6)
    cavity = doc["meshes"][doc["nodes"][names.index("mouth_cavity")]["mesh"]]["primitives"][0]
    assert len(cavity["targets"]) == phantom.n_parameters
    delta = accessor_array(doc, blob, cavity["targets"][0]["POSITION"])
    np.testing.assert_allclose(delta * 1e3, phantom.organ("mouth_cavity").motion.basis[0], atol=1e-3)


def test_the_lower_teeths_node_turns_and_advances_with_the_jaw_in_the_animation(phantom):
    names = phantom.parameter_names
    times = np.linspace(0.0, 1.0, 6)
    values = np.zeros((6, len(names)))
    values[:, names.index("jaw_open")] = [0.0, 0.5, 1.5, 2.5, 1.0, -1.0]
    values[:, names.index("jaw_advance")] = [0.0, 0.0, 1.0, -1.0, 2.0, 0.0]
    doc, blob = read_glb(glb_bytes(phantom, track=Track(times=times, parameters=list(names), values=values)))
    node = [n["name"] for n in doc["nodes"]].index("lower_teeth")
    animation = doc["animations"][0]
    paths = {c["target"]["path"]: animation["samplers"][c["sampler"]]
             for c in animation["channels"] if c["target"]["node"] == node}
    assert set(paths) == {"rotation", "translation"}
    quats = accessor_array(doc, blob, paths["rotation"]["output"])
    shifts = accessor_array(doc, blob, paths["translation"]["output"]) * 1e3
    organ = phantom.organ("lower_teeth")
    for alpha, q, t in zip(values, quats, shifts):
        placed = organ.vertices @ quaternion_matrix(q).T + t
        np.testing.assert_allclose(placed, organ_vertices(organ, alpha, names), atol=2e-3)
    # The upper teeth are fixed to the skull: no channel moves them.
    upper = [n["name"] for n in doc["nodes"]].index("upper_teeth")
    assert all(c["target"]["node"] != upper for c in animation["channels"])


def test_the_rest_pose_of_a_rigid_organ_is_its_alpha_zero_matrix(phantom):
    doc, _ = read_glb(glb_bytes(phantom))
    node = doc["nodes"][[n["name"] for n in doc["nodes"]].index("lower_teeth")]
    m = rigid_transform(phantom.organ("lower_teeth").motion, np.zeros(phantom.n_parameters), phantom.parameter_names)
    np.testing.assert_allclose(quaternion_matrix(node["rotation"]), m[:3, :3], atol=1e-7)
    np.testing.assert_allclose(np.array(node["translation"]) * 1e3, m[:3, 3], atol=1e-6)


@pytest.mark.parametrize("fap, axis, sign", [(3, 1, -1), (14, 2, +1)])
def test_the_jaw_faps_move_the_lower_teeth_through_the_parameters(phantom, fap, axis, sign):
    from runtime.mpeg4.basis import fap_basis, faps_to_alpha

    basis = fap_basis(phantom)
    values, mask = np.zeros((1, 68)), np.zeros((1, 68), bool)
    values[0, fap - 1], mask[0, fap - 1] = 600.0, True          # open_jaw / thrust_jaw, FAPU units
    alpha = faps_to_alpha(values, mask, basis)[0]
    names = phantom.parameter_names
    parameter = "jaw_open" if fap == 3 else "jaw_advance"
    assert alpha[names.index(parameter)] > 0.3
    lower = phantom.organ("lower_teeth")
    moved = organ_vertices(lower, alpha, names) - organ_vertices(lower, np.zeros(len(names)), names)
    assert sign * moved[:, axis].mean() > 0.5                   # down for open_jaw, forward for thrust_jaw
    upper = phantom.organ("upper_teeth")
    np.testing.assert_array_equal(organ_vertices(upper, alpha, names), organ_vertices(upper, np.zeros(6), names))


def test_info_lists_the_organs(phantom):
    from talkinghead.playback import describe

    text = describe(phantom)
    assert "organs      6" in text
    assert "lower_teeth" in text and "rigid: jaw_open, jaw_advance" in text and "mouth_cavity" in text


def test_organs_follow_the_head_node_of_a_track_with_head_pose(phantom):
    from runtime.camera import articulation_bounds

    from .test_gltf import _rotation

    names = tuple(phantom.parameter_names) + ("head_yaw", "head_pitch", "head_x")
    row = [2.0, 0, 0, 0, 1.0, 0, 20.0, -8.0, 5.0]
    doc, blob = read_glb(glb_bytes(phantom, track=Track([0.0, 1.0], [[0.0] * 9, row], names)))
    (anim,) = doc["animations"]
    nodes = [n["name"] for n in doc["nodes"]]
    head = nodes.index("head")
    assert doc["scenes"][0]["nodes"] == [head] and doc["nodes"][head]["children"] == [0]
    lower = nodes.index("lower_teeth")
    out = {(c["target"]["node"], c["target"]["path"]): accessor_array(doc, blob, anim["samplers"][c["sampler"]]["output"])
           for c in anim["channels"]}
    q_head, t_head = out[(head, "rotation")][1], out[(head, "translation")][1]
    q_org, t_org = out[(lower, "rotation")][1], out[(lower, "translation")][1]
    organ = phantom.organ("lower_teeth")
    local = organ.vertices * 1e-3 @ quaternion_matrix(q_org).T + t_org + doc["nodes"][0]["translation"]
    world = local @ quaternion_matrix(q_head).T + t_head
    lo, hi = articulation_bounds(phantom.mean, phantom.basis)
    centre = 0.5 * (lo + hi)
    placed = organ_vertices(organ, np.array(row[:6]), phantom.parameter_names)
    expect = ((placed - centre) @ _rotation(-8.0, 20.0, 0.0).T + centre + [5.0, 0, 0]) * 1e-3
    np.testing.assert_allclose(world, expect, atol=2e-6)
