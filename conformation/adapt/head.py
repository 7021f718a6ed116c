"""The user's head: one mesh of a glTF, OBJ or PLY file, its landmarks, texture and the meshes beside it.

Units and axes are the file's: glTF is metres, +Y up, +Z the face's front (the package's axes),
so its coordinates are multiplied by 1000; OBJ and PLY carry no unit and are taken as mm unless
told (``units``), with the same axes. A glTF scene's node transforms are applied. The head keeps
its vertices in their order, its faces and UVs (v = 0 at the bottom, as trimesh reads every format
and the package stores them); its texture is the material's base colour image, or the one given.

Landmarks are a JSON object ``{"landmarks": {name: vertex index}}`` (the head's vertices) or
``{name: [x, y, z]}`` (points in the file's units, each taken to its nearest vertex). A file that
also lists ``"positions"`` beside the indices states where they are: the head must agree (the
same units), which catches a head exported at another scale than its landmarks were picked on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from runtime.errors import InputError

__all__ = ["AdaptError", "Head", "SideMesh", "load_head", "UNITS_MM"]

#: Millimetres per file unit.
UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
#: A landmark given as a point may lie this far (fraction of the head's size) from its vertex.
POINT_TOLERANCE = 0.02
#: The landmarks' stated positions may differ in spread from the head's vertices by this fraction.
SCALE_TOLERANCE = 0.05


class AdaptError(InputError):
    """A head, its landmarks or a speaker that ``adapt`` cannot use as given."""


@dataclass
class SideMesh:
    """A mesh the head's file has beside the head (eyes, teeth), in the head's frame, mm."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None


@dataclass
class Head:
    """The user's head, mm (module docstring).

    Attributes
    ----------
    vertices : (V, 3) float64, mm; faces : (F, 3) int64; uv : (V, 2) float64 or None
    texture : (H, W, 3) uint8 or None, row 0 the top
    landmarks : dict, name -> vertex index
    others : list of SideMesh
    source : dict, for provenance (file, mesh, units, counts)
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    texture: np.ndarray | None
    landmarks: dict
    others: list = field(default_factory=list)
    source: dict = field(default_factory=dict)


def _image(obj):
    return None if obj is None else np.ascontiguousarray(np.asarray(obj.convert("RGB"), dtype=np.uint8))


def _visual(geom):
    """(uv (V, 2) or None, texture (H, W, 3) uint8 or None) of a trimesh mesh."""
    visual = getattr(geom, "visual", None)
    uv = getattr(visual, "uv", None)
    uv = None if uv is None or len(uv) != len(geom.vertices) else np.asarray(uv, dtype=np.float64)
    material = getattr(visual, "material", None)
    image = getattr(material, "baseColorTexture", None)
    if image is None:
        image = getattr(material, "image", None)
    return uv, _image(image)


def _meshes(path):
    """{name: (vertices (V, 3) in file units with node transforms applied, faces, uv, texture)}."""
    import trimesh

    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many types for a file it cannot read: name it
        raise AdaptError(f"{path}: expected a mesh file (.glb, .gltf, .obj, .ply), cannot read it ({exc})") from exc
    if isinstance(loaded, trimesh.Scene):
        out = {}
        for node in loaded.graph.nodes_geometry:
            matrix, name = loaded.graph[node]
            geom = loaded.geometry[name]
            if name in out or not hasattr(geom, "faces"):
                continue
            v = np.asarray(geom.vertices, dtype=np.float64) @ matrix[:3, :3].T + matrix[:3, 3]
            out[name] = (v, np.asarray(geom.faces, dtype=np.int64).reshape(-1, 3), *_visual(geom))
        return out
    v = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = getattr(loaded, "faces", None)
    faces = np.zeros((0, 3), np.int64) if faces is None else np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    uv, tex = _visual(loaded) if hasattr(loaded, "visual") else (None, None)
    return {Path(path).stem: (v, faces, uv, tex)}


def _landmarks(path, vertices, mesh_desc):
    """Landmarks as head vertex indices, checked (module docstring); ``vertices`` in file units."""
    import json

    from conformation.meshio import load_landmarks

    marks = load_landmarks(path)
    n = len(vertices)
    size = float(np.ptp(vertices, axis=0).max())
    out = {}
    for name, value in marks.items():
        if np.ndim(value) == 0:
            i = int(value)
            if not 0 <= i < n:
                raise AdaptError(f"{path}: landmark {name!r}: expected a vertex of {mesh_desc} (0 to {n - 1}), "
                                 f"found {i}")
            out[name] = i
        else:
            d = np.linalg.norm(vertices - value, axis=1)
            i = int(np.argmin(d))
            if d[i] > POINT_TOLERANCE * size:
                raise AdaptError(f"{path}: landmark {name!r}: expected a point on {mesh_desc}, found "
                                 f"{np.round(value, 4).tolist()} {d[i]:.4g} units from its nearest vertex (the head "
                                 f"spans {size:.4g}: the head and its landmarks in other units?)")
            out[name] = i
    stated = json.loads(Path(path).read_text()).get("positions") if Path(path).is_file() else None
    if isinstance(stated, dict):
        names = [k for k in out if k in stated and np.shape(stated[k]) == (3,)]
        if len(names) >= 3:
            p = np.array([stated[k] for k in names], dtype=np.float64)
            q = vertices[[out[k] for k in names]]
            ratio = float(np.sqrt(((q - q.mean(0)) ** 2).sum() / max(((p - p.mean(0)) ** 2).sum(), 1e-300)))
            if abs(ratio - 1.0) > SCALE_TOLERANCE:
                raise AdaptError(f"{path}: positions: expected the landmarks where {mesh_desc} has them, found "
                                 f"the head {ratio:.4g} times their size (a head exported at another scale than "
                                 "its landmarks were picked on?)")
    return out


def load_head(path, landmarks_path, *, mesh=None, texture=None, flip_texture_v=False, units=None):
    """Read the user's head (module docstring).

    Parameters
    ----------
    path : str or Path, .glb, .gltf, .obj or .ply
    landmarks_path : str or Path, landmark JSON
    mesh : str, optional, the head's mesh in a file of several (default: the one with most vertices)
    texture : str or Path, optional, colour image for the head's UVs (in place of the material's)
    flip_texture_v : bool, the texture is laid out with v flipped against the format's convention
    units : {'mm', 'cm', 'm'}, optional, the file's unit (default: m for glTF, mm otherwise)

    Returns
    -------
    Head

    Raises
    ------
    AdaptError
        A file that is not a mesh, no such mesh, a mesh with no faces, landmarks off the head.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such head mesh", str(path))
    suffix = path.suffix.lower()
    if suffix not in (".glb", ".gltf", ".obj", ".ply"):
        raise AdaptError(f"{path}: expected a head mesh (.glb, .gltf, .obj, .ply), found {suffix or 'no extension'!r}")
    if units is None:
        units = "m" if suffix in (".glb", ".gltf") else "mm"
    if units not in UNITS_MM:
        raise AdaptError(f"{path}: units: expected one of {', '.join(UNITS_MM)}, found {units!r}")
    meshes = _meshes(path)
    if not meshes:
        raise AdaptError(f"{path}: expected a mesh, found none in the file")
    if mesh is None:
        mesh = max(meshes, key=lambda k: len(meshes[k][0]))
    elif mesh not in meshes:
        raise AdaptError(f"{path}: --mesh: expected one of {', '.join(sorted(meshes))}, found {mesh!r}")
    v, f, uv, tex = meshes[mesh]
    desc = f"{path.name} (mesh {mesh!r})" if len(meshes) > 1 else path.name
    if len(f) == 0:
        raise AdaptError(f"{path}: mesh {mesh!r}: expected a surface of triangles, found {len(v)} vertices and no faces")
    if len(v) < 3 or not np.isfinite(v).all():
        raise AdaptError(f"{path}: mesh {mesh!r}: expected 3 or more finite vertices, found {len(v)}")
    landmarks = _landmarks(landmarks_path, v, desc)
    if texture is not None:
        from render.images import read_image

        img = np.asarray(read_image(texture))
        if img.dtype != np.uint8:
            img = np.clip(np.round(np.asarray(img, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)
        tex = np.ascontiguousarray(img[..., :3])
    if flip_texture_v and tex is not None:
        tex = np.ascontiguousarray(tex[::-1])
    mm = UNITS_MM[units]
    others = [SideMesh(name=name, vertices=ov * mm, faces=of, uv=ouv, texture=otex)
              for name, (ov, of, ouv, otex) in meshes.items() if name != mesh and len(of)]
    source = {"file": str(path), "mesh": mesh, "units": units, "mm_per_unit": mm, "vertices": len(v),
              "faces": len(f), "landmarks": str(landmarks_path), "texture": "given" if texture is not None else
              ("the material's" if tex is not None else None), "texture_v": "flipped" if flip_texture_v else
              "the format's convention", "beside": [o.name for o in others]}
    return Head(vertices=v * mm, faces=f, uv=uv, texture=tex, landmarks=landmarks, others=others, source=source)
