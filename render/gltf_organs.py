"""The speech organs in a glTF export: one node per organ, children of the face's node.

Each organ is a mesh of its own (POSITION and NORMAL in metres, TEXCOORD_0 where it is
textured) with its own material (its colour as ``baseColorFactor``, or its texture). A rigid
organ's node carries its model matrix as translation and rotation, ``x' = R x + t`` with
``R, t`` from :func:`runtime.organs.rigid_transform` (glTF's ``T * R`` of a node, no scale): at
rest the matrix of alpha = 0, and with a track one rotation and one translation sample per
track time, so the lower teeth's node turns and advances with jaw_open and jaw_advance. A
linear organ carries one morph target per parameter, as the face does, animated by the same
weights. Organ nodes are children of the face's node, so whatever moves the head moves them.
"""

from __future__ import annotations

import numpy as np

from runtime.geometry.model import vertex_normals
from runtime.organs import rigid_transform, step_indices
from runtime.package import LinearMotion

__all__ = ["add_organ_animation", "add_organ_nodes", "matrix_quaternion"]

MM_TO_M = 1e-3
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def matrix_quaternion(rotation):
    """Unit quaternion (x, y, z, w) of a (3, 3) rotation matrix, ``w >= 0``."""
    r = np.asarray(rotation, dtype=np.float64)
    # Shepperd's method: the largest of the four squared components first (stable).
    trace = np.trace(r)
    diag = np.diag(r)
    squares = np.array([1 + 2 * diag[0] - trace, 1 + 2 * diag[1] - trace, 1 + 2 * diag[2] - trace, 1 + trace])
    i = int(np.argmax(squares))
    q = np.empty(4)
    q[i] = 0.5 * np.sqrt(max(squares[i], 0.0))
    f = 0.25 / q[i]
    if i == 3:
        q[0], q[1], q[2] = (r[2, 1] - r[1, 2]) * f, (r[0, 2] - r[2, 0]) * f, (r[1, 0] - r[0, 1]) * f
    elif i == 0:
        q[1], q[2], q[3] = (r[0, 1] + r[1, 0]) * f, (r[0, 2] + r[2, 0]) * f, (r[2, 1] - r[1, 2]) * f
    elif i == 1:
        q[0], q[2], q[3] = (r[0, 1] + r[1, 0]) * f, (r[1, 2] + r[2, 1]) * f, (r[0, 2] - r[2, 0]) * f
    else:
        q[0], q[1], q[3] = (r[0, 2] + r[2, 0]) * f, (r[1, 2] + r[2, 1]) * f, (r[1, 0] - r[0, 1]) * f
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def _material(b, doc, organ, png):
    pbr = {"metallicFactor": 0.0, "roughnessFactor": 0.35 if organ.name.endswith("teeth") else 0.7}
    if organ.texture is not None:
        image = np.asarray(organ.texture, dtype=np.float64) / 255.0
        doc.setdefault("images", []).append({"bufferView": b.view(png(image)), "mimeType": "image/png"})
        doc.setdefault("samplers", []).append({"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071})
        doc.setdefault("textures", []).append({"sampler": len(doc["samplers"]) - 1, "source": len(doc["images"]) - 1})
        pbr["baseColorTexture"] = {"index": len(doc["textures"]) - 1}
    else:
        pbr["baseColorFactor"] = [float(c) for c in organ.colour] + [1.0]
    doc.setdefault("materials", []).append({"name": organ.name, "pbrMetallicRoughness": pbr})
    return len(doc["materials"]) - 1


def _trs(matrix):
    """glTF node fields of a rigid (4, 4) matrix in millimetres."""
    return {"translation": [float(v) * MM_TO_M for v in matrix[:3, 3]],
            "rotation": [float(v) for v in matrix_quaternion(matrix[:3, :3])]}


def rigid_motion_extras(motion, names):
    """A rigid organ's motion as JSON for a glTF node's ``extras`` (metres), so a client that sets
    the morph weights itself (the live viewer) can move the node as
    :func:`runtime.organs.rigid_transform` does.

    ``{"pivot": [x, y, z], "steps": [{"weight": k, "axis": [x, y, z], "degreesPerSd": d,
    "translationPerSd": [x, y, z], "range": [lo, hi] or null}, ...]}``: ``k`` indexes the morph
    weights (the package's parameter order); steps compose in order, each rotation about the
    pivot applied after the ones before it, then the summed translations. A step that follows an
    eye channel (:data:`runtime.pose.EYE_CHANNELS`) has ``"weight": null`` and ``"channel"``
    naming it (its value is not a morph weight; a client without it holds the rest pose).
    """
    steps = []
    for step, k in zip(motion.steps, step_indices(motion, names)):
        where = {"weight": int(k)} if k is not None else {"weight": None, "channel": str(step.parameter)}
        steps.append({**where, "axis": [float(v) for v in step.axis],
                      "degreesPerSd": float(step.degrees_per_sd),
                      "translationPerSd": [float(v) * MM_TO_M for v in step.translation_mm_per_sd],
                      "range": None if step.range is None else [float(v) for v in step.range]})
    return {"pivot": [float(v) * MM_TO_M for v in motion.pivot], "steps": steps}


def add_organ_nodes(b, doc, package, *, png, parent=0):
    """Append the organs' meshes, materials and nodes (children of node ``parent``).

    Parameters
    ----------
    b : render.gltf._Builder, the BIN chunk being written
    doc : dict, the glTF document being written
    package : runtime.package.ConformationPackage
    png : callable, (H, W, C) float image in [0, 1] -> PNG bytes (an organ's texture)

    Returns
    -------
    dict, organ name -> its node index
    """
    names = package.parameter_names
    nodes = {}
    for organ in package.organs:
        vertices = np.asarray(organ.vertices, dtype=np.float64)
        faces = np.asarray(organ.faces)
        normals = vertex_normals(vertices, faces)
        attributes = {
            "POSITION": b.accessor((vertices * MM_TO_M).astype(np.float32), "VEC3", target=_ARRAY_BUFFER, bounds=True),
            "NORMAL": b.accessor(normals.astype(np.float32), "VEC3", target=_ARRAY_BUFFER),
        }
        if organ.texture is not None:
            uv = np.asarray(organ.uv, dtype=np.float64)
            attributes["TEXCOORD_0"] = b.accessor(np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1).astype(np.float32),
                                                  "VEC2", target=_ARRAY_BUFFER)
        index_type = np.uint16 if len(vertices) < 65535 else np.uint32
        primitive = {"attributes": attributes, "mode": 4, "material": _material(b, doc, organ, png),
                     "indices": b.accessor(faces.reshape(-1).astype(index_type), "SCALAR",
                                           target=_ELEMENT_ARRAY_BUFFER, bounds=True)}
        mesh = {"name": organ.name, "primitives": [primitive]}
        node = {"name": organ.name, "mesh": len(doc["meshes"])}
        if isinstance(organ.motion, LinearMotion):
            basis = np.asarray(organ.motion.basis, dtype=np.float64)
            primitive["targets"] = [{
                "POSITION": b.accessor((basis[k] * MM_TO_M).astype(np.float32), "VEC3", target=_ARRAY_BUFFER,
                                       bounds=True),
                "NORMAL": b.accessor((vertex_normals(vertices + basis[k], faces) - normals).astype(np.float32), "VEC3",
                                     target=_ARRAY_BUFFER)} for k in range(len(basis))]
            mesh["weights"] = [0.0] * len(basis)
            mesh["extras"] = {"targetNames": list(names)}
        else:
            node.update(_trs(rigid_transform(organ.motion, np.zeros(len(names)), names)))
            node["extras"] = {"rigidMotion": rigid_motion_extras(organ.motion, names)}
        doc["meshes"].append(mesh)
        doc["nodes"].append(node)
        nodes[organ.name] = len(doc["nodes"]) - 1
    if nodes:
        doc["nodes"][parent].setdefault("children", []).extend(nodes.values())
    return nodes


def add_organ_animation(b, animation, package, nodes, times, values, eyes=None):
    """Channels moving the organs with a track: rigid organs' rotation and translation, linear
    organs' morph weights.

    Parameters
    ----------
    b : render.gltf._Builder
    animation : dict, the glTF animation to extend (``samplers``, ``channels``)
    package : runtime.package.ConformationPackage
    nodes : dict, organ name -> node index (:func:`add_organ_nodes`)
    times : int, the accessor of the track's times (seconds)
    values : (N, P) float array, the track on the package's parameters, SD units
    eyes : list of N dicts or None, optional
        The eye channels per sample (:func:`runtime.pose.eye_samples`): the eyeballs and lids
        turn with them, as rigid organs keyed by a channel.
    """
    names = package.parameter_names
    values = np.asarray(values, dtype=np.float64)
    weights = None
    for organ in package.organs:
        node = nodes[organ.name]
        if isinstance(organ.motion, LinearMotion):
            if weights is None:
                weights = b.accessor(values.reshape(-1).astype(np.float32), "SCALAR")
            samplers = [(weights, "weights")]
        elif organ.motion.steps:
            per_sample = eyes if eyes is not None else [None] * len(values)
            mats = [rigid_transform(organ.motion, alpha, names, eye) for alpha, eye in zip(values, per_sample)]
            quats = np.array([matrix_quaternion(m[:3, :3]) for m in mats])
            for i in range(1, len(quats)):       # the short way round between samples
                if quats[i] @ quats[i - 1] < 0:
                    quats[i] = -quats[i]
            shift = np.array([m[:3, 3] for m in mats]) * MM_TO_M
            samplers = [(b.accessor(quats.astype(np.float32), "VEC4"), "rotation"),
                        (b.accessor(shift.astype(np.float32), "VEC3"), "translation")]
        else:
            continue
        for output, path in samplers:
            animation["samplers"].append({"input": times, "output": output, "interpolation": "LINEAR"})
            animation["channels"].append({"sampler": len(animation["samplers"]) - 1,
                                          "target": {"node": node, "path": path}})
