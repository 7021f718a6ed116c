"""glTF 2.0 binary (.glb) export of a conformation package, for avatar applications.

What the file holds (Khronos glTF 2.0 specification, sections 3.6-3.11):

- one mesh, one primitive: POSITION, NORMAL, TEXCOORD_0 and triangle indices. glTF units are
  metres, so the package's millimetres are scaled by 1e-3. glTF puts the UV origin at the top
  left, so ``v_gltf = 1 - v_package``.
- one morph target per articulation parameter, in the package's order (their names in
  ``mesh.extras.targetNames``, which three.js reads): POSITION delta ``A_k`` (so weight 1 is
  +1 SD) and NORMAL delta ``n(M + A_k) - n(M)`` (the normal model is linearised by glTF's
  morphing; the exact normals at +1 SD are reproduced at weight 1).
- a base-colour texture (PNG): the package textures blended at alpha = 0.
- optionally a track as an animation of the morph weights (LINEAR sampler, input in seconds),
  and, when the track has head-pose channels, of a ``head`` node's rotation and translation:
  the mesh node sits under the head node, offset by ``-c`` (c: the centre of the package's
  articulation bounds, the renderer's pose centre), and the head node is at ``c + t`` turned by
  ``R = Rz(roll) Ry(yaw) Rx(pitch)``, so a vertex p lands at ``R (p - c) + c + t`` as in the
  renderer (angles as :mod:`runtime.tracks` defines them).
- the speech organs, one node each under the mesh's node (:mod:`render.gltf_organs`): the
  lower teeth's node turned and moved by the jaw parameters in the animation, the eyeballs' and
  lids' nodes turned by the track's eye channels (gaze, blink) about the eyeballs' centres.

The GLB container: a 12-byte header (magic ``glTF``, version 2, total length), a JSON chunk
padded with spaces and a BIN chunk padded with zeros, each to 4 bytes; every buffer view starts
on a 4-byte boundary. Writes are atomic.
"""

from __future__ import annotations

import json
import struct
import tempfile
from pathlib import Path

import numpy as np

from runtime.atomic import atomic_path
from runtime.errors import InputError
from runtime.geometry.model import blend_textures, texture_weights, vertex_normals
from runtime.pose import eye_samples, head_pose_centre, pose_quaternions, split_head_pose
from runtime.tracks.mapping import map_to_package, on_package

__all__ = ["GENERATOR", "GltfError", "glb_bytes", "pose_quaternions", "read_glb", "write_glb"]

GENERATOR = "talkinghead render.gltf 1"
MM_TO_M = 1e-3
_MAGIC, _JSON, _BIN = 0x46546C67, 0x4E4F534A, 0x004E4942
_FLOAT, _UINT, _USHORT = 5126, 5125, 5123
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


class GltfError(InputError):
    """A GLB file is malformed (reading), or a package cannot be exported."""


class _Builder:
    """Accumulates the BIN chunk, buffer views and accessors."""

    def __init__(self):
        self.chunks, self.size = [], 0
        self.views, self.accessors = [], []

    def view(self, data, *, target=None):
        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.chunks.append(data)
        self.size += len(data)
        self.views.append(view)
        return len(self.views) - 1

    def accessor(self, array, kind, *, target=None, bounds=False):
        array = np.ascontiguousarray(array)
        ctype = {np.dtype(np.float32): _FLOAT, np.dtype(np.uint32): _UINT,
                 np.dtype(np.uint16): _USHORT}[array.dtype]
        acc = {"bufferView": self.view(array.tobytes(), target=target), "componentType": ctype,
               "count": int(array.shape[0]), "type": kind}
        if bounds:
            flat = array.reshape(array.shape[0], -1)
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
            if ctype != _FLOAT:
                acc["min"] = [int(x) for x in acc["min"]]
                acc["max"] = [int(x) for x in acc["max"]]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def blob(self):
        data = b"".join(self.chunks)
        return data + b"\0" * ((-len(data)) % 4)


def _png_bytes(image):
    """PNG bytes of an (H, W, C) float [0, 1] image through OpenImageIO (render.images)."""
    from .images import write_image

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "base.png"
        write_image(path, np.round(np.clip(image, 0, 1) * 255).astype(np.uint8))
        return path.read_bytes()


def base_color(package):
    """The package textures blended at alpha = 0: (H, W, C) float64 in [0, 1], or None."""
    tex = package.textures
    if tex is None or tex.mode == "none" or len(tex.images) == 0:
        return None
    w = texture_weights(tex.weights, np.zeros(package.n_parameters), tex.mode)
    return blend_textures(tex.images, w)


def glb_bytes(package, *, track=None, name=None):
    """The GLB file of a package (see the module docstring) as bytes.

    Parameters
    ----------
    package : runtime.package.ConformationPackage
    track : runtime.tracks.Track, optional
        Animated as morph weights, put on the package by :func:`runtime.tracks.map_to_package`
        (absent parameters are 0); its head-pose channels animate the head node.
    name : str, optional
        Node and mesh name; default the package's speaker.

    Returns
    -------
    bytes
    """
    name = name or package.speaker
    mean = np.asarray(package.mean, dtype=np.float64)
    basis = np.asarray(package.basis, dtype=np.float64)
    faces = np.asarray(package.faces)
    n_v = mean.shape[0]
    normals = vertex_normals(mean, faces)
    b = _Builder()
    attributes = {
        "POSITION": b.accessor((mean * MM_TO_M).astype(np.float32), "VEC3", target=_ARRAY_BUFFER, bounds=True),
        "NORMAL": b.accessor(normals.astype(np.float32), "VEC3", target=_ARRAY_BUFFER),
    }
    uv = np.asarray(package.uv, dtype=np.float64)
    attributes["TEXCOORD_0"] = b.accessor(np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1).astype(np.float32),
                                          "VEC2", target=_ARRAY_BUFFER)
    index_type = np.uint16 if n_v < 65535 else np.uint32
    indices = b.accessor(faces.reshape(-1).astype(index_type), "SCALAR", target=_ELEMENT_ARRAY_BUFFER,
                         bounds=True)
    targets = []
    for k in range(basis.shape[0]):
        d_pos = (basis[k] * MM_TO_M).astype(np.float32)
        d_nrm = (vertex_normals(mean + basis[k], faces) - normals).astype(np.float32)
        targets.append({
            "POSITION": b.accessor(d_pos, "VEC3", target=_ARRAY_BUFFER, bounds=True),
            "NORMAL": b.accessor(d_nrm, "VEC3", target=_ARRAY_BUFFER),
        })
    primitive = {"attributes": attributes, "indices": indices, "mode": 4}
    if targets:
        primitive["targets"] = targets
    doc = {
        "asset": {"version": "2.0", "generator": GENERATOR},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": name, "mesh": 0}],
        "meshes": [{"name": name, "primitives": [primitive],
                    "weights": [0.0] * len(targets),
                    "extras": {"targetNames": list(package.parameter_names)}}],
    }
    image = base_color(package)
    if image is not None:
        doc["images"] = [{"bufferView": b.view(_png_bytes(image)), "mimeType": "image/png"}]
        doc["samplers"] = [{"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071}]
        doc["textures"] = [{"sampler": 0, "source": 0}]
        doc["materials"] = [{"name": f"{name}-skin", "pbrMetallicRoughness": {
            "baseColorTexture": {"index": 0}, "metallicFactor": 0.0, "roughnessFactor": 0.8}}]
    else:
        doc["materials"] = [{"name": f"{name}-skin", "pbrMetallicRoughness": {
            "baseColorFactor": [0.8, 0.62, 0.52, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.8}}]
    primitive["material"] = 0
    from .gltf_organs import add_organ_animation, add_organ_nodes

    organ_nodes = add_organ_nodes(b, doc, package, png=_png_bytes)
    if track is not None:
        track = track if on_package(track, package) else map_to_package(track, package)
        eyes = eye_samples(track)
        track, pose = split_head_pose(track)
        times = b.accessor(track.times.astype(np.float32), "SCALAR", bounds=True)
        weights = b.accessor(track.values.reshape(-1).astype(np.float32), "SCALAR")
        samplers = [{"input": times, "output": weights, "interpolation": "LINEAR"}]
        channels = [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]
        if pose is not None:
            centre = head_pose_centre(package)
            doc["nodes"][0]["translation"] = list(-centre * MM_TO_M)
            head = len(doc["nodes"])
            doc["nodes"].append({"name": "head", "children": [0], "translation": list(centre * MM_TO_M)})
            doc["scenes"][0]["nodes"] = [head]
            rotation = b.accessor(pose_quaternions(pose[:, :3]).astype(np.float32), "VEC4")
            translation = b.accessor(((centre + pose[:, 3:]) * MM_TO_M).astype(np.float32), "VEC3")
            samplers += [{"input": times, "output": rotation, "interpolation": "LINEAR"},
                         {"input": times, "output": translation, "interpolation": "LINEAR"}]
            channels += [{"sampler": 1, "target": {"node": head, "path": "rotation"}},
                         {"sampler": 2, "target": {"node": head, "path": "translation"}}]
        doc["animations"] = [{"name": "speech", "samplers": samplers, "channels": channels}]
        add_organ_animation(b, doc["animations"][0], package, organ_nodes, times, track.values, eyes)
    blob = b.blob()
    doc["buffers"] = [{"byteLength": len(blob)}]
    doc["bufferViews"] = b.views
    doc["accessors"] = b.accessors
    text = json.dumps(doc, separators=(",", ":"), allow_nan=False).encode("utf-8")
    text += b" " * ((-len(text)) % 4)
    total = 12 + 8 + len(text) + 8 + len(blob)
    return (struct.pack("<III", _MAGIC, 2, total) + struct.pack("<II", len(text), _JSON) + text
            + struct.pack("<II", len(blob), _BIN) + blob)


def write_glb(package, path, *, track=None, name=None):
    """Write :func:`glb_bytes` to ``path`` atomically (temporary file, then rename)."""
    path = Path(path)
    data = glb_bytes(package, track=track, name=name)
    with atomic_path(path, suffix=".tmp") as tmp:
        Path(tmp).write_bytes(data)


def read_glb(data):
    """Split GLB bytes into (JSON document, BIN chunk bytes), checking the container.

    Raises
    ------
    GltfError
        Wrong magic, version other than 2, or chunk lengths that disagree with the file.
    """
    if len(data) < 20:
        raise GltfError(f"GLB: expected at least 20 bytes, found {len(data)}")
    magic, version, total = struct.unpack_from("<III", data, 0)
    if magic != _MAGIC:
        raise GltfError(f"GLB: expected magic 'glTF', found {data[:4]!r}")
    if version != 2:
        raise GltfError(f"GLB: expected version 2, found {version}")
    if total != len(data):
        raise GltfError(f"GLB: header length {total} != file length {len(data)}")
    n_json, kind = struct.unpack_from("<II", data, 12)
    if kind != _JSON or 20 + n_json > total:
        raise GltfError("GLB: first chunk must be JSON and fit in the file")
    doc = json.loads(data[20:20 + n_json])
    blob = b""
    offset = 20 + n_json
    if offset < total:
        n_bin, kind = struct.unpack_from("<II", data, offset)
        if kind != _BIN or offset + 8 + n_bin > total:
            raise GltfError("GLB: second chunk must be BIN and fit in the file")
        blob = data[offset + 8:offset + 8 + n_bin]
    return doc, blob


def accessor_array(doc, blob, index):
    """The numpy array of accessor ``index`` (tightly packed views, as written here)."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = {_FLOAT: np.float32, _UINT: np.uint32, _USHORT: np.uint16}[acc["componentType"]]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc["type"]]
    start = view["byteOffset"] + acc.get("byteOffset", 0)
    arr = np.frombuffer(blob, dtype=dtype, count=acc["count"] * width, offset=start)
    return arr.reshape(acc["count"], width) if width > 1 else arr
