"""GLB export: container layout and morph targets, checked against the package (no texture)."""

import struct

import numpy as np
import pytest

from render.gltf import GltfError, accessor_array, glb_bytes, read_glb
from runtime.geometry.model import vertex_normals
from runtime.package import PARAMETER_NAMES, ConformationPackage, Parameter
from runtime.tracks import Track


@pytest.fixture(scope="module")
def package():
    # A square of two triangles, lifted and pushed by the parameters.
    mean = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]], np.float32)
    basis = np.zeros((6, 4, 3), np.float32)
    basis[0, 2] = (0, 0, 5)       # jaw_open raises one corner 5 mm in z
    basis[1, :, 0] = 1.0          # lip_round shifts everything 1 mm in x
    return ConformationPackage(
        speaker="square", mean=mean, basis=basis, faces=np.array([[0, 1, 2], [0, 2, 3]], np.int32),
        uv=np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32),
        parameters=[Parameter(n) for n in PARAMETER_NAMES])


def test_container_and_alignment(package):
    data = glb_bytes(package)
    magic, version, total = struct.unpack_from("<III", data)
    assert (magic, version, total) == (0x46546C67, 2, len(data)) and len(data) % 4 == 0
    doc, blob = read_glb(data)
    assert doc["asset"]["version"] == "2.0" and doc["buffers"][0]["byteLength"] == len(blob)
    for view in doc["bufferViews"]:
        assert view["byteOffset"] % 4 == 0 and view["byteOffset"] + view["byteLength"] <= len(blob)
    with pytest.raises(GltfError, match="magic"):
        read_glb(b"xxxx" + data[4:])
    with pytest.raises(GltfError, match="length"):
        read_glb(data[:-4])


def test_geometry_morphs_and_uv(package):
    doc, blob = read_glb(glb_bytes(package))
    prim = doc["meshes"][0]["primitives"][0]
    pos = accessor_array(doc, blob, prim["attributes"]["POSITION"])
    np.testing.assert_allclose(pos, package.mean * 1e-3)          # metres
    acc = doc["accessors"][prim["attributes"]["POSITION"]]
    assert acc["min"] == pytest.approx([0, 0, 0]) and acc["max"] == pytest.approx([0.01, 0.01, 0])
    uv = accessor_array(doc, blob, prim["attributes"]["TEXCOORD_0"])
    np.testing.assert_allclose(uv[:, 1], 1 - package.uv[:, 1])     # glTF v from the top
    np.testing.assert_array_equal(accessor_array(doc, blob, prim["indices"]), package.faces.ravel())
    assert len(prim["targets"]) == 6
    assert doc["meshes"][0]["extras"]["targetNames"] == list(PARAMETER_NAMES)
    d0 = accessor_array(doc, blob, prim["targets"][0]["POSITION"])
    np.testing.assert_allclose(d0[2], [0, 0, 0.005], atol=1e-9)
    np.testing.assert_allclose(d0[[0, 1, 3]], 0)
    # normal delta: the exact normals at +1 SD minus the neutral ones
    dn = accessor_array(doc, blob, prim["targets"][0]["NORMAL"])
    expect = vertex_normals(package.mean + package.basis[0], package.faces) - vertex_normals(package.mean, package.faces)
    np.testing.assert_allclose(dn, expect, atol=1e-6)
    assert np.abs(dn[2]).max() > 0.1
    # a pure translation leaves the normals alone
    np.testing.assert_allclose(accessor_array(doc, blob, prim["targets"][1]["NORMAL"]), 0, atol=1e-7)
    assert "images" not in doc and "animations" not in doc


def test_track_becomes_weight_animation(package):
    track = Track([0.0, 0.5, 1.0], [[0, 0], [1, -1], [0.5, 2]], ("jaw_open", "lip_open"))
    doc, blob = read_glb(glb_bytes(package, track=track))
    (anim,) = doc["animations"]
    sampler = anim["samplers"][0]
    assert sampler["interpolation"] == "LINEAR" and anim["channels"][0]["target"] == {"node": 0, "path": "weights"}
    np.testing.assert_allclose(accessor_array(doc, blob, sampler["input"]), [0, 0.5, 1])
    w = accessor_array(doc, blob, sampler["output"]).reshape(3, 6)
    k = PARAMETER_NAMES.index("lip_open")
    np.testing.assert_allclose(w[:, 0], [0, 1, 0.5])
    np.testing.assert_allclose(w[:, k], [0, -1, 2])
    assert np.all(w[:, [1, 3, 4, 5]] == 0)
    assert doc["accessors"][sampler["input"]]["max"] == [1.0]


def _rotation(pitch, yaw, roll):
    """The renderer's head rotation (runtime.pose.pose_matrix), degrees."""
    from runtime.pose import pose_matrix

    return pose_matrix(pitch, yaw, roll)[:3, :3]


def _quaternion_matrix(q):
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_pose_quaternions_are_the_rotations_and_take_the_short_way():
    from render.gltf import pose_quaternions

    rng = np.random.default_rng(4)
    angles = rng.uniform(-170, 170, (50, 3))
    q = pose_quaternions(angles)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1)
    for a, qi in zip(angles, q):
        np.testing.assert_allclose(_quaternion_matrix(qi), _rotation(*a), atol=1e-12)
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) >= 0) and q[0, 3] >= 0
    # pitch +90: the face (+z) turns down (-y)
    np.testing.assert_allclose(_quaternion_matrix(pose_quaternions([[90, 0, 0]])[0]) @ [0, 0, 1], [0, -1, 0],
                               atol=1e-12)


def test_head_channels_animate_a_head_node_about_the_pose_centre(package):
    from runtime.camera import articulation_bounds

    names = PARAMETER_NAMES + ("head_yaw", "head_pitch", "head_x")
    track = Track([0.0, 1.0], [[1, 0, 0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0, 30, -10, 4]], names)
    doc, blob = read_glb(glb_bytes(package, track=track))
    (anim,) = doc["animations"]
    assert [c["target"] for c in anim["channels"]] == [
        {"node": 0, "path": "weights"}, {"node": 1, "path": "rotation"}, {"node": 1, "path": "translation"}]
    assert doc["scenes"][0]["nodes"] == [1] and doc["nodes"][1]["children"] == [0]
    lo, hi = articulation_bounds(package.mean, package.basis)
    centre = 0.5 * (lo + hi)
    q = accessor_array(doc, blob, anim["samplers"][1]["output"])
    t = accessor_array(doc, blob, anim["samplers"][2]["output"])
    np.testing.assert_allclose(q[0], [0, 0, 0, 1], atol=1e-7)
    # the whole chain at the last sample: T(c + t) R T(-c) p == R (p - c) + c + t, in metres
    p = package.mean.astype(np.float64) * 1e-3
    offset = np.array(doc["nodes"][0]["translation"])
    world = (p + offset) @ _quaternion_matrix(q[1]).T + t[1]
    expect = ((package.mean - centre) @ _rotation(-10, 30, 0).T + centre + [4, 0, 0]) * 1e-3
    np.testing.assert_allclose(world, expect, atol=1e-6)
    w = accessor_array(doc, blob, anim["samplers"][0]["output"]).reshape(2, 6)
    assert w[0, 0] == 1 and np.all(w[1] == 0)


def test_no_head_channels_no_head_node(package):
    doc, _ = read_glb(glb_bytes(package, track=Track([0.0], [[1.0]], ("jaw_open",))))
    assert len(doc["nodes"]) == 1 and len(doc["animations"][0]["channels"]) == 1
