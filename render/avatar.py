"""A user's own avatar (glTF 2.0 binary): its morph-target mesh read, and the file written back
with an animation of its own morph targets by name and its head turned by the head pose.

Reading (:func:`read_avatar`, :func:`morph_mesh`) understands what avatar tools write: accessors
of any component type (normalised integers included), interleaved buffer views (byteStride),
sparse accessors (how Ready Player Me and VRoid store morph targets), several primitives, and
target names in ``mesh.extras.targetNames`` or per primitive. Positions are taken through the
node's world transform (metres), so a rig scaled or turned in its scene reads upright.

Writing (:func:`write_avatar_animation`) keeps *everything* of the user's file (meshes,
materials, textures, skins, other animations, extensions) byte for byte in its BIN chunk and
appends the animation's accessors after it: one sampler of morph weights per mesh node that has
the named targets (weights in the mesh's own target order, 0 for names the animation lacks),
and the head node's rotation (the head pose composed on its rest rotation). The head node is a
skin joint or node named ``Head``/``head`` that is not a mesh's own node, else the parent of
the morph mesh's node, else that node.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.atomic import atomic_path
from runtime.errors import InputError

__all__ = ["Avatar", "AvatarError", "MorphMesh", "export_avatar", "glb_of", "morph_mesh", "read_avatar", "speaker_with_shapes",
           "with_morph_targets",
           "write_avatar_animation"]

_MAGIC, _JSON, _BIN = 0x46546C67, 0x4E4F534A, 0x004E4942
_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_FLOAT = 5126


class AvatarError(InputError):
    """An avatar file that cannot be read or used; the message names file, field, expected, found."""


@dataclass
class Avatar:
    """A parsed GLB: ``doc`` (the JSON), ``blob`` (the BIN chunk), ``path``."""

    path: str
    doc: dict
    blob: bytes


@dataclass
class MorphMesh:
    """One mesh's rest geometry and morph targets, all primitives joined.

    Attributes
    ----------
    name : str, the glTF mesh's name
    index : int, its index in ``doc['meshes']``
    vertices : (V, 3) float64, metres, world space of its first node
    faces : (F, 3) int64
    deltas : (K, V, 3) float64, metres, world space (rotated and scaled as the node)
    names : list of K str, the target names
    """

    name: str
    index: int
    vertices: np.ndarray
    faces: np.ndarray
    deltas: np.ndarray
    names: list


def read_avatar(path):
    """Read a ``.glb`` avatar; :class:`AvatarError` for anything that is not one."""
    path = Path(path)
    data = path.read_bytes()

    def bad(field, expected, found):
        return AvatarError(f"{path}: {field}: expected {expected}, found {found}")

    if len(data) < 20 or struct.unpack_from("<I", data, 0)[0] != _MAGIC:
        raise bad("header", "a glTF binary (.glb, magic 'glTF')", repr(data[:4]))
    _, version, total = struct.unpack_from("<III", data, 0)
    if version != 2 or total != len(data):
        raise bad("header", "version 2 and the file's length", f"version {version}, length {total} of {len(data)}")
    n_json, kind = struct.unpack_from("<II", data, 12)
    if kind != _JSON or 20 + n_json > total:
        raise bad("JSON chunk", "a JSON chunk inside the file", "another chunk")
    try:
        doc = json.loads(data[20:20 + n_json].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise bad("JSON chunk", "a JSON document", f"invalid JSON ({exc})") from None
    blob = b""
    offset = 20 + n_json
    if offset + 8 <= total:
        n_bin, kind = struct.unpack_from("<II", data, offset)
        if kind != _BIN or offset + 8 + n_bin > total:
            raise bad("BIN chunk", "a BIN chunk inside the file", "another chunk")
        blob = data[offset + 8:offset + 8 + n_bin]
    if any("uri" in b for b in doc.get("buffers", [])):
        raise bad("buffers", "one embedded buffer (a self-contained .glb)", "an external buffer uri")
    return Avatar(str(path), doc, blob)


def _accessor(avatar, index, field):
    doc = avatar.doc
    try:
        acc = doc["accessors"][index]
        width = _WIDTH[acc["type"]]
        dtype = np.dtype(_COMPONENTS[acc["componentType"]]).newbyteorder("<")
        count = int(acc["count"])
        out = np.zeros((count, width), dtype=np.float64)
        if "bufferView" in acc:
            view = doc["bufferViews"][acc["bufferView"]]
            stride = view.get("byteStride") or dtype.itemsize * width
            start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
            need = start + stride * (count - 1) + dtype.itemsize * width if count else start
            if need > len(avatar.blob):
                raise AvatarError(f"{avatar.path}: {field}: expected data inside the BIN chunk, found it past the end")
            raw = np.ndarray((count, width), dtype=dtype, buffer=avatar.blob, offset=start, strides=(stride, dtype.itemsize))
            out = raw.astype(np.float64)
            if acc.get("normalized") and dtype.kind in "iu":
                out = np.maximum(out / np.iinfo(dtype).max, -1.0)
        sparse = acc.get("sparse")
        if sparse:
            n = int(sparse["count"])
            iv = doc["bufferViews"][sparse["indices"]["bufferView"]]
            idt = np.dtype(_COMPONENTS[sparse["indices"]["componentType"]]).newbyteorder("<")
            idx = np.frombuffer(avatar.blob, dtype=idt, count=n,
                                offset=iv.get("byteOffset", 0) + sparse["indices"].get("byteOffset", 0))
            vv = doc["bufferViews"][sparse["values"]["bufferView"]]
            vals = np.frombuffer(avatar.blob, dtype=dtype, count=n * width,
                                 offset=vv.get("byteOffset", 0) + sparse["values"].get("byteOffset", 0))
            vals = vals.reshape(n, width).astype(np.float64)
            if acc.get("normalized") and dtype.kind in "iu":
                vals = np.maximum(vals / np.iinfo(dtype).max, -1.0)
            out[idx.astype(np.int64)] = vals
    except AvatarError:
        raise
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise AvatarError(f"{avatar.path}: {field}: expected a readable accessor {index}, found an error ({exc})") from None
    return out


def _local_matrix(node):
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T
    m = np.eye(4)
    x, y, z, w = node.get("rotation", [0.0, 0.0, 0.0, 1.0])
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, :3] = m[:3, :3] * np.asarray(node.get("scale", [1.0, 1.0, 1.0]))[None, :]
    m[:3, 3] = node.get("translation", [0.0, 0.0, 0.0])
    return m


def _parents(doc):
    parent = {}
    for i, node in enumerate(doc.get("nodes", [])):
        for c in node.get("children", []):
            parent[c] = i
    return parent


def world_matrix(doc, node_index):
    """(4, 4) world transform of a node (its ancestors' transforms composed)."""
    parent = _parents(doc)
    m = np.eye(4)
    i = node_index
    while i is not None:
        m = _local_matrix(doc["nodes"][i]) @ m
        i = parent.get(i)
    return m


def _target_names(mesh):
    names = (mesh.get("extras") or {}).get("targetNames")
    if not names and mesh.get("primitives"):
        names = (mesh["primitives"][0].get("extras") or {}).get("targetNames")
    return [str(n) for n in names] if names else None


def morph_mesh(avatar, name=None):
    """The avatar's mesh with morph targets (``name``, or the one with the most targets).

    Raises
    ------
    AvatarError
        No mesh with morph targets, no mesh called ``name``, or targets without names.
    """
    meshes = avatar.doc.get("meshes", [])
    listed = ", ".join(repr(m.get("name", f"#{i}")) for i, m in enumerate(meshes)) or "none"
    counts = [max((len(p.get("targets", [])) for p in m.get("primitives", [])), default=0) for m in meshes]
    if name is not None:
        found = [i for i, m in enumerate(meshes) if m.get("name") == name]
        if not found:
            raise AvatarError(f"{avatar.path}: meshes: expected a mesh named {name!r}, found {listed}")
        index = found[0]
        if counts[index] == 0:
            raise AvatarError(f"{avatar.path}: meshes[{index}] ({name!r}): expected morph targets, found none")
    else:
        if not any(counts):
            raise AvatarError(f"{avatar.path}: meshes: expected a mesh with morph targets (blend shapes), "
                              f"found none among {listed}")
        index = int(np.argmax(counts))
    mesh = meshes[index]
    names = _target_names(mesh)
    where = f"meshes[{index}].extras.targetNames"
    if names is None or len(names) != counts[index] or len(set(names)) != len(names):
        raise AvatarError(f"{avatar.path}: {where}: expected {counts[index]} distinct target names, "
                          f"found {names if names is None else len(names)}")
    vertices, deltas, faces, offset = [], [], [], 0
    for p, prim in enumerate(mesh["primitives"]):
        at = f"meshes[{index}].primitives[{p}]"
        if len(prim.get("targets", [])) != counts[index]:
            raise AvatarError(f"{avatar.path}: {at}.targets: expected {counts[index]} targets, found "
                              f"{len(prim.get('targets', []))}")
        v = _accessor(avatar, prim["attributes"]["POSITION"], f"{at}.attributes.POSITION")
        d = np.stack([_accessor(avatar, t["POSITION"], f"{at}.targets[{k}].POSITION") if "POSITION" in t
                      else np.zeros_like(v) for k, t in enumerate(prim["targets"])])
        if "indices" in prim:
            idx = _accessor(avatar, prim["indices"], f"{at}.indices").astype(np.int64).ravel()
        else:
            idx = np.arange(len(v))
        if prim.get("mode", 4) == 4:
            faces.append(idx[: len(idx) // 3 * 3].reshape(-1, 3) + offset)
        vertices.append(v)
        deltas.append(d)
        offset += len(v)
    node = next((i for i, n in enumerate(avatar.doc.get("nodes", [])) if n.get("mesh") == index), None)
    m = world_matrix(avatar.doc, node) if node is not None else np.eye(4)
    v = np.concatenate(vertices) @ m[:3, :3].T + m[:3, 3]
    d = np.concatenate(deltas, axis=1) @ m[:3, :3].T
    f = np.concatenate(faces) if faces else np.zeros((0, 3), dtype=np.int64)
    return MorphMesh(mesh.get("name", f"mesh{index}"), index, v, f, d, names)


def head_node(doc, mesh_index):
    """The node the head pose turns (see the module docstring)."""
    nodes = doc.get("nodes", [])
    joints = {j for s in doc.get("skins", []) for j in s.get("joints", [])}
    named = [i for i, n in enumerate(nodes) if str(n.get("name", "")).lower() == "head" and "mesh" not in n]
    preferred = [i for i in named if i in joints] or named
    if preferred:
        return preferred[0]
    own = next((i for i, n in enumerate(nodes) if n.get("mesh") == mesh_index), None)
    return _parents(doc).get(own, own)


def _quaternion_multiply(a, b):
    """Hamilton products of (N, 4) x, y, z, w quaternions."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def write_avatar_animation(avatar, path, times, weights, names, *, head_rotation=None, animation="talkinghead"):
    """Write the avatar with one more animation, atomically.

    Parameters
    ----------
    avatar : Avatar
    path : str or Path, the ``.glb`` to write
    times : (N,) float, seconds, increasing
    weights : (N, K) float in [0, 1], one column per entry of ``names``
    names : list of K str, morph-target names as the avatar spells them
    head_rotation : (N, 4) float or None, x, y, z, w quaternions of the head pose in the head
        node's parent frame, composed before the node's rest rotation
    animation : str, the new animation's name

    Returns
    -------
    list of str, the mesh names animated

    Raises
    ------
    AvatarError
        When no mesh of the avatar has any of ``names`` as a target.
    """
    doc = json.loads(json.dumps(avatar.doc))
    blob = bytearray(avatar.blob)
    times = np.asarray(times, dtype=np.float32)
    weights = np.asarray(weights, dtype=np.float64)
    column = {n: k for k, n in enumerate(names)}
    doc.setdefault("accessors", [])
    doc.setdefault("bufferViews", [])

    def add(array, kind, bounds=False):
        data = np.ascontiguousarray(array, dtype="<f4")
        blob.extend(b"\0" * ((-len(blob)) % 4))
        doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": data.nbytes})
        blob.extend(data.tobytes())
        acc = {"bufferView": len(doc["bufferViews"]) - 1, "componentType": _FLOAT, "count": int(len(data)), "type": kind}
        if bounds:
            acc["min"], acc["max"] = [float(data.min())], [float(data.max())]
        doc["accessors"].append(acc)
        return len(doc["accessors"]) - 1

    time_acc = add(times, "SCALAR", bounds=True)
    samplers, channels, animated = [], [], []
    for node_index, node in enumerate(doc.get("nodes", [])):
        if "mesh" not in node:
            continue
        mesh = doc["meshes"][node["mesh"]]
        mesh_names = _target_names(mesh) or []
        hits = [column.get(n) for n in mesh_names]
        if not any(h is not None for h in hits):
            continue
        values = np.zeros((len(times), len(mesh_names)))
        for j, h in enumerate(hits):
            if h is not None:
                values[:, j] = np.clip(weights[:, h], 0.0, 1.0)
        samplers.append({"input": time_acc, "output": add(values.reshape(-1), "SCALAR"), "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": node_index, "path": "weights"}})
        animated.append(mesh.get("name", f"mesh{node['mesh']}"))
    if not animated:
        raise AvatarError(f"{avatar.path}: meshes: expected a mesh with targets named like {', '.join(names[:3])} ..., "
                          "found none")
    if head_rotation is not None:
        mesh_index = next(doc["nodes"][c["target"]["node"]]["mesh"] for c in channels)
        head = head_node(doc, mesh_index)
        rest = np.asarray(doc["nodes"][head].get("rotation", [0.0, 0.0, 0.0, 1.0]), dtype=np.float64)
        if "matrix" in doc["nodes"][head]:
            raise AvatarError(f"{avatar.path}: nodes[{head}].matrix: expected translation/rotation/scale "
                              "(an animated node has no matrix), found a matrix")
        q = _quaternion_multiply(np.asarray(head_rotation, dtype=np.float64), np.broadcast_to(rest, (len(times), 4)))
        samplers.append({"input": time_acc, "output": add(q, "VEC4"), "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": head, "path": "rotation"}})
    doc.setdefault("animations", []).append({"name": animation, "samplers": samplers, "channels": channels})
    data = glb_of(doc, blob)
    with atomic_path(Path(path), suffix=".tmp") as tmp:
        Path(tmp).write_bytes(data)
    return animated


def glb_of(doc, blob):
    """GLB bytes of a document and its BIN chunk (the buffer's length set, chunks padded)."""
    blob = bytes(blob) + b"\0" * ((-len(blob)) % 4)
    doc = dict(doc)
    doc["buffers"] = [dict((doc.get("buffers") or [{}])[0], byteLength=len(blob))]
    text = json.dumps(doc, separators=(",", ":"), allow_nan=False).encode("utf-8")
    text += b" " * ((-len(text)) % 4)
    total = 12 + 8 + len(text) + 8 + len(blob)
    return (struct.pack("<III", _MAGIC, 2, total) + struct.pack("<II", len(text), _JSON) + text
            + struct.pack("<II", len(blob), _BIN) + blob)


def with_morph_targets(data, mesh_index, deltas, normal_deltas, names):
    """GLB bytes with more morph targets on one mesh (every primitive shares its vertices).

    Parameters
    ----------
    data : bytes, a GLB whose mesh ``mesh_index`` has one primitive
    deltas, normal_deltas : (K, V, 3) float, metres and unit-normal deltas
    names : K str, appended to the mesh's ``extras.targetNames``
    """
    avatar = Avatar("glb", *_split(data))
    doc = json.loads(json.dumps(avatar.doc))
    blob = bytearray(avatar.blob)
    mesh = doc["meshes"][mesh_index]

    def add(array, bounds=False):
        flat = np.ascontiguousarray(array, dtype="<f4")
        blob.extend(b"\0" * ((-len(blob)) % 4))
        doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": flat.nbytes, "target": 34962})
        blob.extend(flat.tobytes())
        acc = {"bufferView": len(doc["bufferViews"]) - 1, "componentType": _FLOAT, "count": int(len(flat)), "type": "VEC3"}
        if bounds:
            acc["min"], acc["max"] = flat.min(axis=0).tolist(), flat.max(axis=0).tolist()
        doc["accessors"].append(acc)
        return len(doc["accessors"]) - 1

    for prim in mesh["primitives"]:
        targets = prim.setdefault("targets", [])
        for d, n in zip(deltas, normal_deltas):
            targets.append({"POSITION": add(d, bounds=True), "NORMAL": add(n)})
    mesh.setdefault("extras", {})
    mesh["extras"]["targetNames"] = list(mesh["extras"].get("targetNames", [])) + list(names)
    mesh["weights"] = list(mesh.get("weights", [])) + [0.0] * len(names)
    return glb_of(doc, blob)


def _split(data):
    n_json = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + n_json])
    offset = 20 + n_json
    n_bin = struct.unpack_from("<I", data, offset)[0] if offset + 8 <= len(data) else 0
    return doc, bytes(data[offset + 8:offset + 8 + n_bin])


def _columns_for(avatar, calibration):
    """(names, columns): each morph-target name of the avatar that means one of the calibration's
    shapes (the same name, or the same ARKit shape in another spelling) and that shape's column."""
    from runtime.rigs.names import arkit_name

    own = {n: k for k, n in enumerate(calibration.names)}
    canonical = {arkit_name(n): k for k, n in enumerate(calibration.names) if arkit_name(n)}
    names, columns = [], []
    for mesh in avatar.doc.get("meshes", []):
        for target in _target_names(mesh) or []:
            k = own.get(target, canonical.get(arkit_name(target)))
            if k is not None and target not in names:
                names.append(target)
                columns.append(k)
    return names, columns


def export_avatar(package, track, avatar_path, path, *, where="package"):
    """Write the user's avatar animated by a track through the package's calibration.

    Parameters
    ----------
    package : runtime.package.ConformationPackage with a calibration
    track : runtime.tracks.Track on the package (:func:`runtime.tracks.map_to_package`)
    avatar_path, path : the user's ``.glb`` and the ``.glb`` to write

    Returns
    -------
    list of str, the meshes animated
    """
    from runtime.pose import pose_quaternions
    from runtime.rigs.capture import track_to_capture

    avatar = read_avatar(avatar_path)
    capture = track_to_capture(track, package, where=where)
    from runtime.rigs.output import BlendShapes

    rig_weights = BlendShapes(package, "arkit", where=where).rig_weights(
        np.stack([track.column(n) if n in track.parameters else np.zeros(track.n_samples)
                  for n in package.parameter_names], axis=1))
    names, columns = _columns_for(avatar, package.calibration)
    if not names:
        raise AvatarError(f"{avatar_path}: meshes: expected morph targets named as the calibration's shapes "
                          f"({', '.join(package.calibration.names[:3])} ...), found none")
    head = None
    if any(h in track.parameters for h in ("head_pitch", "head_yaw", "head_roll")):
        yaw, pitch, roll = capture.head.T
        head = pose_quaternions(np.degrees(np.stack([pitch, yaw, roll], axis=1)))
    return write_avatar_animation(avatar, path, track.times, rig_weights[:, columns], names, head_rotation=head)


def speaker_with_shapes(package, data):
    """The package's own GLB (``data``, from :func:`render.gltf.glb_bytes`) with the calibration's
    shapes as more morph targets on its face, named in Apple's ARKit spelling where they are ARKit's."""
    from runtime.geometry.model import vertex_normals
    from runtime.rigs.names import arkit_name

    calibration = package.calibration
    mean = np.asarray(package.mean, dtype=np.float64)
    faces = np.asarray(package.faces)
    normals = vertex_normals(mean, faces)
    shapes = np.asarray(calibration.shapes, dtype=np.float64)
    normal_deltas = np.stack([vertex_normals(mean + s, faces) - normals for s in shapes])
    names = [arkit_name(n) or n for n in calibration.names]
    return with_morph_targets(data, 0, shapes * 1e-3, normal_deltas, names)
