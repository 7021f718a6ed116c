"""The generic high-definition mesh a speaker is built on: mesh, UVs, texture and landmarks.

A generic ``.npz`` holds ``vertices`` (V, 3) and ``faces`` (F, 3) integer indices into them,
optionally ``uv`` (V, 2), and a texture model: ``textures`` (K, H, W, 3|4) uint8 or float16
images, ``texture_weights`` (K, P + 1) (``w = weights @ [1, alpha]``; may be left out for a
single static image) and ``texture_mode`` (``'convex'``, the default, or ``'linear'``). Every
array is checked before use; a landmark must sit on a vertex some face uses (an unused vertex
is not part of the surface the build fits).
"""

from __future__ import annotations

import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from conformation.speaker.settings import BuildError

__all__ = ["Generic", "load_generic"]


@dataclass
class Generic:
    """The generic mesh, in millimetres after the landmark similarity."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    landmarks: dict
    textures: object = None
    source: dict = field(default_factory=dict)
    fdp_annotation: dict = field(default_factory=dict)    # FDP name -> vertex, the generic's own


def _array(z, path, key, *, dims, last=None, kinds="iuf"):
    """``z[key]`` checked: ``dims`` dimensions, the last one ``last`` long, of a dtype kind in ``kinds``."""
    a = z[key]
    shape = "(" + ", ".join(["n"] * (dims - 1) + [str(last) if last else "n"]) + ")"
    if a.ndim != dims or (last is not None and a.shape[-1] != last) or a.dtype.kind not in kinds:
        raise BuildError(f"{path}: {key}: expected a {shape} array of "
                         f"{'integers' if kinds == 'iu' else 'numbers'}, found {a.dtype} of shape {a.shape}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise BuildError(f"{path}: {key}: expected finite values, found NaN or infinite ones")
    return a


def _check_faces(path, v, f):
    """At least one face, every index naming one of the V vertices."""
    if len(v) < 3 or len(f) < 1:
        raise BuildError(f"{path}: expected at least 3 vertices and 1 face, found {len(v)} and {len(f)}")
    if f.min() < 0 or f.max() >= len(v):
        raise BuildError(f"{path}: faces: expected vertex indices in [0, {len(v)}), found "
                         f"{int(f.min()) if f.min() < 0 else int(f.max())}")


def _read_npz(path):
    """Vertices, faces, uv (or None) and textures (or None) of a generic ``.npz``, checked."""
    from runtime.package import Textures

    if not Path(path).is_file():
        raise FileNotFoundError(2, "no such generic mesh", str(path))
    unreadable = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error)
    try:
        # Not a zip, a damaged member, an object array (refused without pickle): all unreadable.
        # The file is opened here so that it is closed whatever np.load fails on.
        with open(path, "rb") as fh:
            z = np.load(fh, allow_pickle=False)
            if isinstance(z, np.lib.npyio.NpzFile):
                with z:
                    arrays = {k: z[k] for k in z.files}
    except unreadable as exc:
        raise BuildError(f"{path}: expected a .npz archive of arrays, cannot read it ({exc})") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise BuildError(f"{path}: expected a .npz archive of arrays, found a single .npy array")
    for key in ("vertices", "faces"):
        if key not in arrays:
            raise BuildError(f"{path}: {key}: expected an array, found none")
    v = _array(arrays, path, "vertices", dims=2, last=3, kinds="iuf").astype(np.float64)
    f = _array(arrays, path, "faces", dims=2, last=3, kinds="iu").astype(np.int64)
    _check_faces(path, v, f)
    uv = None
    if "uv" in arrays:
        uv = _array(arrays, path, "uv", dims=2, last=2, kinds="iuf").astype(np.float64)
        if len(uv) != len(v):
            raise BuildError(f"{path}: uv: expected one per vertex ({len(v)}), found {len(uv)}")
    textures = None
    if "textures" in arrays:
        images = arrays["textures"]
        if images.ndim != 4 or images.shape[-1] not in (3, 4) or images.dtype not in (np.uint8, np.float16):
            raise BuildError(f"{path}: textures: expected a (K, H, W, 3|4) uint8 or float16 array, found "
                             f"{images.dtype} of shape {images.shape}")
        mode = str(arrays["texture_mode"]) if "texture_mode" in arrays else "convex"
        if mode not in ("convex", "linear"):
            raise BuildError(f"{path}: texture_mode: expected 'convex' or 'linear', found {mode!r}")
        weights = None
        if "texture_weights" in arrays:
            weights = _array(arrays, path, "texture_weights", dims=2, kinds="iuf").astype(np.float64)
            if len(weights) != len(images) or weights.shape[1] < 1:
                raise BuildError(f"{path}: texture_weights: expected ({len(images)}, P + 1), one row per "
                                 f"texture, found shape {weights.shape}")
        elif len(images) != 1:
            raise BuildError(f"{path}: texture_weights: expected a ({len(images)}, P + 1) array for the "
                             f"{len(images)} textures, found none")
        textures = Textures(mode=mode, images=images, weights=weights)
    return v, f, uv, textures


def load_generic(mesh_path, landmarks_path, *, texture=None, flip_texture_v=False):
    """Read the generic mesh (``.npz`` or any mesh trimesh reads) and its landmark JSON.

    texture : str or Path, optional
        Colour image for the mesh's UVs (when the mesh file does not embed one), row 0 the top.
    flip_texture_v : bool
        The texture (given or embedded) is laid out for the mesh's UVs with v flipped against
        the mesh format's own convention (glTF: v down from the image's top; OBJ, PLY and the
        package: v up from the bottom): flip its rows. Meshes and their maps come in either
        convention; a wrong one paints the lips on the chin, which the build report shows.

    Returns
    -------
    Generic, in the file's units (scaled later by :func:`build_session`)

    Raises
    ------
    BuildError
        A malformed ``.npz`` (see the module docstring), a mesh trimesh cannot read, or a
        landmark outside the mesh or on a vertex no face uses, naming the file and field.
    """
    from conformation.meshio import load_landmarks
    from runtime.package import Textures

    mesh_path = Path(mesh_path)
    textures = None
    if mesh_path.suffix.lower() == ".npz":
        v, f, uv, textures = _read_npz(mesh_path)
    else:
        import trimesh

        if not mesh_path.is_file():
            raise FileNotFoundError(2, "no such generic mesh", str(mesh_path))
        try:
            mesh = trimesh.load(str(mesh_path), force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types for a file it cannot read: name it
            raise BuildError(f"{mesh_path}: --generic: expected a mesh file (.glb, .obj, .ply, .npz ...), "
                             f"cannot read it as one ({exc})") from exc
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
        _check_faces(mesh_path, v, f)
        uv = None
        visual = getattr(mesh, "visual", None)
        if visual is not None and getattr(visual, "uv", None) is not None and len(visual.uv) == len(v):
            uv = np.asarray(visual.uv, dtype=np.float64)
            image = getattr(getattr(visual, "material", None), "baseColorTexture", None)
            if image is None:
                image = getattr(getattr(visual, "material", None), "image", None)
            if image is not None:
                arr = np.asarray(image.convert("RGB"), dtype=np.uint8)[None]
                textures = Textures(mode="convex", images=arr, weights=None)
    if texture is not None:
        from render.images import read_image

        img = np.asarray(read_image(texture))
        if img.dtype != np.uint8:
            img = np.clip(np.round(np.asarray(img, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)
        textures = Textures(mode="convex", images=img[None, ..., :3].copy(), weights=None)
    if flip_texture_v and textures is not None:
        textures = Textures(mode=textures.mode, images=np.ascontiguousarray(textures.images[:, ::-1]),
                            weights=textures.weights)
    if uv is None:
        # Cylindrical projection, seam at the back (no texture then).
        c = v.mean(axis=0)
        uv = np.stack([0.5 + np.arctan2(v[:, 0] - c[0], v[:, 2] - c[2]) / (2 * np.pi),
                       (v[:, 1] - v[:, 1].min()) / max(np.ptp(v[:, 1]), 1e-9)], axis=1)
    lm = load_landmarks(landmarks_path)
    bad = {k: i for k, i in lm.items() if np.ndim(i) != 0 or not 0 <= int(i) < len(v)}
    if bad:
        raise BuildError(f"{landmarks_path}: landmarks: expected vertex indices in [0, {len(v)}), found {bad}")
    used = np.zeros(len(v), bool)
    used[f.ravel()] = True
    loose = {k: int(i) for k, i in lm.items() if not used[int(i)]}
    if loose:
        raise BuildError(f"{landmarks_path}: landmarks: expected vertices a face of {mesh_path.name} uses, "
                         f"found {loose} on vertices no face uses")
    from conformation.speaker.fdp import annotation_path, read_fdp_annotation

    fdp_path = annotation_path(landmarks_path)
    fdp = read_fdp_annotation(fdp_path, len(v)) if fdp_path is not None else {}
    return Generic(vertices=v, faces=f, uv=uv, landmarks={k: int(i) for k, i in lm.items()}, textures=textures,
                   fdp_annotation=fdp,
                   source={"mesh": str(mesh_path), "landmarks": str(landmarks_path), "vertices": len(v),
                           "faces": len(f), "texture": None if texture is None else str(texture),
                           "texture_v": "flipped" if flip_texture_v else "the mesh format's convention",
                           "fdp_annotation": None if fdp_path is None else str(fdp_path)})
