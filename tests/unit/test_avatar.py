"""render.avatar: a user's GLB read (morph targets, sparse accessors, node transforms) and written
back with an animation of its own morph targets and head node."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from render.avatar import AvatarError, morph_mesh, read_avatar, write_avatar_animation


def glb(doc, blob):
    """GLB bytes of a glTF document and its BIN chunk."""
    blob = blob + b"\0" * ((-len(blob)) % 4)
    doc = dict(doc, buffers=[{"byteLength": len(blob)}])
    text = json.dumps(doc).encode()
    text += b" " * ((-len(text)) % 4)
    return (struct.pack("<III", 0x46546C67, 2, 28 + len(text) + len(blob)) + struct.pack("<II", len(text), 0x4E4F534A)
            + text + struct.pack("<II", len(blob), 0x004E4942) + blob)


def small_rig(tmp_path, *, names=("jawOpen", "mouthSmile_L"), sparse=False, node=None, targets=True):
    """A quad face with morph targets; the second target stored sparse when asked. Returns (path, deltas)."""
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=np.float32)
    f = np.array([0, 1, 2, 0, 2, 3], dtype=np.uint16)
    d = np.zeros((len(names), 4, 3), dtype=np.float32)
    d[0, 0, 1] = -0.5
    if len(names) > 1:
        d[1, 2, 0] = 0.25
    views, accessors, chunks = [], [], []

    def add(array, kind, ctype=5126, target=None):
        offset = sum(len(c) for c in chunks)
        chunks.append(array.tobytes() + b"\0" * ((-array.nbytes) % 4))
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": array.nbytes})
        if target:
            views[-1]["target"] = target
        accessors.append({"bufferView": len(views) - 1, "componentType": ctype, "count": len(array), "type": kind})
        if kind == "VEC3":
            accessors[-1].update(min=array.min(0).tolist(), max=array.max(0).tolist())
        return len(accessors) - 1

    position = add(v, "VEC3", target=34962)
    indices = add(f, "SCALAR", 5123, target=34963)
    primitive = {"attributes": {"POSITION": position}, "indices": indices}
    if targets:
        primitive["targets"] = []
        for k in range(len(names)):
            if sparse and k == 1:
                idx = add(np.array([2], dtype=np.uint32), "SCALAR", 5125)
                val = add(d[1, 2:3], "VEC3")
                accessors.append({"componentType": 5126, "count": 4, "type": "VEC3",
                                  "min": d[1].min(0).tolist(), "max": d[1].max(0).tolist(),
                                  "sparse": {"count": 1, "indices": {"bufferView": accessors[idx]["bufferView"], "componentType": 5125},
                                             "values": {"bufferView": accessors[val]["bufferView"]}}})
                primitive["targets"].append({"POSITION": len(accessors) - 1})
            else:
                primitive["targets"].append({"POSITION": add(d[k], "VEC3", target=34962)})
    mesh = {"name": "face", "primitives": [primitive]}
    if targets:
        mesh["extras"] = {"targetNames": list(names)}
    nodes = [dict({"name": "face", "mesh": 0}, **(node or {})), {"name": "root", "children": [0]}]
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [1]}], "nodes": nodes, "meshes": [mesh],
           "bufferViews": views, "accessors": accessors}
    path = tmp_path / "rig.glb"
    path.write_bytes(glb(doc, b"".join(chunks)))
    return path, d


def test_morph_mesh_reads_targets_and_names(tmp_path):
    path, d = small_rig(tmp_path)
    mesh = morph_mesh(read_avatar(path))
    assert mesh.name == "face" and mesh.names == ["jawOpen", "mouthSmile_L"]
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    np.testing.assert_allclose(mesh.deltas, d)


def test_sparse_targets_and_node_transforms(tmp_path):
    path, d = small_rig(tmp_path, sparse=True, node={"scale": [2, 2, 2], "translation": [0, 1, 0]})
    mesh = morph_mesh(read_avatar(path))
    np.testing.assert_allclose(mesh.deltas, 2 * d)
    np.testing.assert_allclose(mesh.vertices[2], [2, 3, 0])


def test_a_rig_without_morph_targets_is_one_line(tmp_path):
    path, _ = small_rig(tmp_path, targets=False)
    with pytest.raises(AvatarError, match=r"rig\.glb: meshes: expected a mesh with morph targets \(blend shapes\), "
                                          r"found none among 'face'"):
        morph_mesh(read_avatar(path))
    with pytest.raises(AvatarError, match=r"meshes: expected a mesh named 'head', found 'face'"):
        morph_mesh(read_avatar(small_rig(tmp_path)[0]), "head")


def test_not_a_glb(tmp_path):
    path = tmp_path / "rig.glb"
    path.write_bytes(b"not a glb at all, just text")
    with pytest.raises(AvatarError, match=r"header: expected a glTF binary"):
        read_avatar(path)


def test_written_avatar_keeps_the_file_and_adds_the_animation(tmp_path):
    path, _ = small_rig(tmp_path)
    avatar = read_avatar(path)
    out = tmp_path / "out.glb"
    times = np.array([0.0, 0.5])
    weights = np.array([[0.0, 1.0, 0.3], [0.5, 0.2, 2.0]])     # a third name the rig lacks
    turn = np.array([[0, 0, 0, 1.0], [0, np.sin(0.1), 0, np.cos(0.1)]])
    animated = write_avatar_animation(avatar, out, times, weights, ["mouthSmile_L", "jawOpen", "other"],
                                      head_rotation=turn)
    assert animated == ["face"]
    back = read_avatar(out)
    assert back.blob[:len(avatar.blob)] == avatar.blob         # the user's data untouched
    assert back.doc["meshes"] == avatar.doc["meshes"] and back.doc["nodes"] == avatar.doc["nodes"]
    (animation,) = back.doc["animations"]
    paths = {c["target"]["path"]: c for c in animation["channels"]}
    assert paths["weights"]["target"]["node"] == 0 and paths["rotation"]["target"]["node"] == 1   # root: the mesh's parent
    from render.avatar import _accessor

    w = _accessor(back, animation["samplers"][paths["weights"]["sampler"]]["output"], "w").reshape(2, 2)
    np.testing.assert_allclose(w, [[1.0, 0.0], [0.2, 0.5]], atol=1e-7)   # the mesh's order: jawOpen, mouthSmile_L
    q = _accessor(back, animation["samplers"][paths["rotation"]["sampler"]]["output"], "q")
    np.testing.assert_allclose(q, turn, atol=1e-7)


def test_no_matching_names_is_an_error(tmp_path):
    path, _ = small_rig(tmp_path)
    with pytest.raises(AvatarError, match=r"expected a mesh with targets named like aa, ih"):
        write_avatar_animation(read_avatar(path), tmp_path / "o.glb", [0.0], [[0.1, 0.2]], ["aa", "ih"])
