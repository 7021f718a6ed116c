"""A rig to calibrate against: its morph-target mesh in millimetres and its landmarks, checked."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from conformation.calibration.placement import CalibrationInputError
from render.avatar import morph_mesh, read_avatar

__all__ = ["load_rig", "load_rig_landmarks"]

M_TO_MM = 1000.0


def load_rig(path, *, mesh=None):
    """The rig's morph mesh (``render.avatar.MorphMesh``) with vertices and deltas in millimetres.

    Raises
    ------
    render.avatar.AvatarError
        Not a GLB, no mesh with morph targets, no mesh called ``mesh``.
    """
    found = morph_mesh(read_avatar(path), mesh)
    return replace(found, vertices=found.vertices * M_TO_MM, deltas=found.deltas * M_TO_MM)


def load_rig_landmarks(path, n_vertices):
    """Landmarks of a rig mesh: ``{"landmarks": {name: vertex index}}`` (or the object itself).

    Raises
    ------
    CalibrationInputError
        Not such JSON, or an index that is not one of the mesh's ``n_vertices`` vertices.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CalibrationInputError(f"{path}: expected landmark JSON, found unreadable text ({exc})") from None
    marks = data.get("landmarks", data) if isinstance(data, dict) else None
    if not isinstance(marks, dict) or not marks:
        raise CalibrationInputError(f"{path}: landmarks: expected an object name -> vertex index, found {type(marks).__name__}")
    out = {}
    for name, index in marks.items():
        if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < n_vertices:
            raise CalibrationInputError(f"{path}: landmarks.{name}: expected a vertex index of the rig's mesh "
                                        f"in [0, {n_vertices}), found {index!r}")
        out[str(name)] = int(index)
    return out
