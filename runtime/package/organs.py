"""The speech organs' manifest form: ``organs`` in the manifest, their arrays beside the face's.

Each organ is one manifest entry naming its arrays (``organ_<name>_vertices`` and so on)::

    {"name": "lower_teeth",
     "vertices": "organ_lower_teeth_vertices",      (V, 3) float32, mm, at alpha = 0
     "faces": "organ_lower_teeth_faces",            (F, 3) int32
     "colour": [0.93, 0.9, 0.82],                   or "uv" (V, 2) float32 and "texture"
                                                    (H, W, 3|4) uint8, never both kinds
     "motion": {"type": "rigid", "pivot": [x, y, z],
                "steps": [{"parameter": "jaw_open", "axis": [1, 0, 0], "degrees_per_sd": 3.0,
                           "translation_mm_per_sd": [0, 0, 0], "range": [0.0, 3.0]}, ...]}
               or {"type": "linear", "basis": "organ_tongue_basis"}   (P, V, 3) float32}

Rigid steps name package parameters, at most once each and in the package's parameter order
(the order their rotations compose in, see :func:`runtime.organs.rigid_transform`), then
(format 1.3) the channels they follow, each at most once (:data:`runtime.pose.EYE_CHANNELS`:
eyeballs turned by ``gaze_pitch`` and ``gaze_yaw`` in degrees, lids closed by ``blink``, whose
``degrees_per_sd`` is then degrees per unit of the channel); axes are
unit vectors. Validation is as strict as the face's: every field's type, every array's dtype and
shape, finite values, face indices in range.
"""

from __future__ import annotations

import math
import re

import numpy as np

from runtime.package.markers import finite_numbers
from runtime.pose import EYE_CHANNELS
from runtime.package.records import (
    LinearMotion,
    Organ,
    PackageFormatError,
    RigidMotion,
    RigidStep,
)

__all__ = ["organ_arrays", "organ_manifest", "organs_of", "validate_organ_manifest", "validate_organ_values"]

NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]{0,63}$")
_ORGAN_KEYS = {"name", "vertices", "faces", "colour", "uv", "texture", "motion"}
_STEP_KEYS = {"parameter", "axis", "degrees_per_sd", "translation_mm_per_sd", "range"}
_CORE_ARRAYS = {"mean", "basis", "faces", "uv", "textures"}
# How far from 1 a stored axis's length may be (float32 round trips stay far inside).
_UNIT_TOLERANCE = 1e-4


def _array_name(organ, member):
    return f"organ_{organ}_{member}"


def organ_arrays(organs):
    """The arrays the organs store: array name -> array (float32, int32, uint8)."""
    arrays = {}
    for organ in organs:
        arrays[_array_name(organ.name, "vertices")] = np.asarray(organ.vertices, dtype=np.float32)
        arrays[_array_name(organ.name, "faces")] = np.asarray(organ.faces, dtype=np.int32)
        if organ.texture is not None:
            arrays[_array_name(organ.name, "uv")] = np.asarray(organ.uv, dtype=np.float32)
            arrays[_array_name(organ.name, "texture")] = np.asarray(organ.texture, dtype=np.uint8)
        if isinstance(organ.motion, LinearMotion):
            arrays[_array_name(organ.name, "basis")] = np.asarray(organ.motion.basis, dtype=np.float32)
    return arrays


def _motion_manifest(organ):
    motion = organ.motion
    if isinstance(motion, LinearMotion):
        return {"type": "linear", "basis": _array_name(organ.name, "basis")}
    if not isinstance(motion, RigidMotion):
        raise PackageFormatError("<package>", f"organs.{organ.name}.motion", "a RigidMotion or LinearMotion",
                                 type(motion).__name__)
    steps = []
    for step in motion.steps:
        out = {"parameter": str(step.parameter), "axis": [float(v) for v in np.ravel(step.axis)],
               "degrees_per_sd": float(step.degrees_per_sd),
               "translation_mm_per_sd": [float(v) for v in np.ravel(step.translation_mm_per_sd)]}
        if step.range is not None:
            out["range"] = [float(step.range[0]), float(step.range[1])]
        steps.append(out)
    return {"type": "rigid", "pivot": [float(v) for v in np.ravel(motion.pivot)], "steps": steps}


def organ_manifest(organs):
    """The manifest's ``organs`` list (everything but the arrays)."""
    entries = []
    for organ in organs:
        entry = {"name": str(organ.name), "vertices": _array_name(organ.name, "vertices"),
                 "faces": _array_name(organ.name, "faces")}
        if organ.texture is not None:
            entry["uv"] = _array_name(organ.name, "uv")
            entry["texture"] = _array_name(organ.name, "texture")
        if organ.colour is not None:
            entry["colour"] = [float(c) for c in organ.colour]
        entry["motion"] = _motion_manifest(organ)
        entries.append(entry)
    return entries


def organs_of(manifest, arrays):
    """The organs of a validated manifest and its arrays (an empty list without ``organs``)."""
    organs = []
    for entry in manifest.get("organs", []):
        motion = entry["motion"]
        if motion["type"] == "linear":
            move = LinearMotion(basis=arrays[motion["basis"]])
        else:
            move = RigidMotion(pivot=np.array(motion["pivot"], dtype=np.float64), steps=[
                RigidStep(parameter=s["parameter"], axis=np.array(s["axis"], dtype=np.float64),
                          degrees_per_sd=float(s["degrees_per_sd"]),
                          translation_mm_per_sd=np.array(s["translation_mm_per_sd"], dtype=np.float64),
                          range=tuple(s["range"]) if "range" in s else None)
                for s in motion["steps"]])
        organs.append(Organ(
            name=entry["name"], vertices=arrays[entry["vertices"]], faces=arrays[entry["faces"]], motion=move,
            colour=tuple(entry["colour"]) if "colour" in entry else None,
            uv=arrays[entry["uv"]] if "uv" in entry else None,
            texture=arrays[entry["texture"]] if "texture" in entry else None))
    return organs


def _declared(path, manifest, where, name, dtype, shape, used):
    """The declared array ``name`` of one organ field, checked against (dtype, shape)."""
    arrays = manifest["arrays"]
    spec = arrays.get(name) if isinstance(name, str) else None
    if spec is None:
        raise PackageFormatError(path, where, "the name of a declared array", repr(name)[:80])
    if name in _CORE_ARRAYS or name in used:
        raise PackageFormatError(path, where, "an array of this organ field alone", f"{name!r}, used elsewhere")
    used.add(name)
    found = spec["shape"]
    ok = spec["dtype"] in dtype and len(found) == len(shape)
    ok = ok and all(e is None or (e == s if isinstance(e, int) else s in e) for e, s in zip(shape, found))
    if not ok:
        shown = [e if isinstance(e, int) else ("N" if e is None else "|".join(map(str, e))) for e in shape]
        raise PackageFormatError(path, f"manifest.arrays.{name}", f"shape {shown} {' or '.join(dtype)}",
                                 f"shape {found} {spec['dtype']}")
    return found


def _validate_rigid(path, where, motion, parameter_names):
    missing = {"pivot", "steps"} - set(motion)
    if missing:
        raise PackageFormatError(path, where, "a rigid motion with pivot and steps", f"no {sorted(missing)}")
    unknown = set(motion) - {"type", "pivot", "steps"}
    if unknown:
        raise PackageFormatError(path, where, "fields type, pivot, steps", f"also {sorted(unknown)}")
    if not finite_numbers(motion["pivot"], 3):
        raise PackageFormatError(path, f"{where}.pivot", "3 finite numbers (mm)", repr(motion["pivot"])[:80])
    steps = motion["steps"]
    if not isinstance(steps, list):
        raise PackageFormatError(path, f"{where}.steps", "a list", type(steps).__name__)
    order = {name: k for k, name in enumerate(parameter_names)}
    last, channels = -1, set()
    for k, step in enumerate(steps):
        at = f"{where}.steps[{k}]"
        if not isinstance(step, dict):
            raise PackageFormatError(path, at, "an object", type(step).__name__)
        unknown = set(step) - _STEP_KEYS
        if unknown:
            raise PackageFormatError(path, at, f"fields {sorted(_STEP_KEYS)}", f"also {sorted(unknown)}")
        name = step.get("parameter")
        if isinstance(name, str) and name in EYE_CHANNELS and name not in order:
            if name in channels:
                raise PackageFormatError(path, f"{at}.parameter", "each channel once", f"{name!r} again")
            channels.add(name)
        elif name not in order:
            raise PackageFormatError(path, f"{at}.parameter", f"one of the parameters {list(parameter_names)} "
                                     f"or channels {list(EYE_CHANNELS)}", repr(name)[:80])
        elif channels:
            raise PackageFormatError(path, f"{at}.parameter", "parameters before channels",
                                     f"{name!r} after {sorted(channels)}")
        elif order[name] <= last:
            raise PackageFormatError(path, f"{at}.parameter", "each parameter once, in the package's parameter order",
                                     f"{name!r} after {parameter_names[last]!r}")
        if name in order:
            last = order[name]
        axis = step.get("axis")
        if not finite_numbers(axis, 3) or abs(math.sqrt(sum(a * a for a in axis)) - 1.0) > _UNIT_TOLERANCE:
            raise PackageFormatError(path, f"{at}.axis", "a unit vector of 3 finite numbers", repr(axis)[:80])
        if not finite_numbers([step.get("degrees_per_sd")]):
            raise PackageFormatError(path, f"{at}.degrees_per_sd", "a finite number", repr(step.get("degrees_per_sd")))
        if not finite_numbers(step.get("translation_mm_per_sd"), 3):
            raise PackageFormatError(path, f"{at}.translation_mm_per_sd", "3 finite numbers (mm per SD)",
                                     repr(step.get("translation_mm_per_sd"))[:80])
        if "range" in step:
            bounds = step["range"]
            if not finite_numbers(bounds, 2) or bounds[0] > bounds[1]:
                raise PackageFormatError(path, f"{at}.range", "[min, max] finite numbers with min <= max",
                                         repr(bounds)[:80])


def validate_organ_manifest(path, manifest, parameter_names):
    """Structure of ``manifest['organs']`` against the parameters and the declared arrays."""
    if "organs" not in manifest:
        return
    entries = manifest["organs"]
    if not isinstance(entries, list):
        raise PackageFormatError(path, "manifest.organs", "a list", type(entries).__name__)
    names, used = set(), set()
    for i, entry in enumerate(entries):
        where = f"manifest.organs[{i}]"
        if not isinstance(entry, dict):
            raise PackageFormatError(path, where, "an object", type(entry).__name__)
        missing = {"name", "vertices", "faces", "motion"} - set(entry)
        if missing:
            raise PackageFormatError(path, where, "fields name, vertices, faces, motion", f"no {sorted(missing)}")
        unknown = set(entry) - _ORGAN_KEYS
        if unknown:
            raise PackageFormatError(path, where, f"fields {sorted(_ORGAN_KEYS)}", f"also {sorted(unknown)}")
        name = entry["name"]
        if not isinstance(name, str) or not NAME_PATTERN.match(name):
            raise PackageFormatError(path, f"{where}.name", "a name of lower-case letters, digits and _", repr(name)[:80])
        if name in names:
            raise PackageFormatError(path, f"{where}.name", "unique organ names", f"{name!r} twice")
        names.add(name)
        n_v = _declared(path, manifest, f"{where}.vertices", entry["vertices"], ("float32",), (None, 3), used)[0]
        if n_v < 3:
            raise PackageFormatError(path, f"{where}.vertices", "at least 3 vertices", str(n_v))
        n_f = _declared(path, manifest, f"{where}.faces", entry["faces"], ("int32",), (None, 3), used)[0]
        if n_f < 1:
            raise PackageFormatError(path, f"{where}.faces", "at least one face", "none")
        textured = ("uv" in entry, "texture" in entry)
        if textured[0] != textured[1]:
            raise PackageFormatError(path, where, "uv and texture together", f"only {'uv' if textured[0] else 'texture'}")
        if textured[0] == ("colour" in entry):
            raise PackageFormatError(path, where, "a colour or a texture (with uv), one of them",
                                     "both" if textured[0] else "neither")
        if textured[0]:
            _declared(path, manifest, f"{where}.uv", entry["uv"], ("float32",), (n_v, 2), used)
            _declared(path, manifest, f"{where}.texture", entry["texture"], ("uint8",), (None, None, (3, 4)), used)
        else:
            colour = entry["colour"]
            if not finite_numbers(colour, 3) or not all(0.0 <= c <= 1.0 for c in colour):
                raise PackageFormatError(path, f"{where}.colour", "3 numbers in [0, 1]", repr(colour)[:80])
        motion = entry["motion"]
        at = f"{where}.motion"
        if not isinstance(motion, dict) or motion.get("type") not in ("rigid", "linear"):
            kind = motion.get("type") if isinstance(motion, dict) else type(motion).__name__
            raise PackageFormatError(path, f"{at}.type", "'rigid' or 'linear'", repr(kind)[:80])
        if motion["type"] == "rigid":
            _validate_rigid(path, at, motion, list(parameter_names))
        else:
            unknown = set(motion) - {"type", "basis"}
            if unknown or "basis" not in motion:
                raise PackageFormatError(path, at, "a linear motion with fields type, basis",
                                         f"fields {sorted(motion)}")
            _declared(path, manifest, f"{at}.basis", motion["basis"], ("float32",),
                      (len(parameter_names), n_v, 3), used)


def validate_organ_values(path, manifest, arrays):
    """The organs' arrays are finite and their faces index their own vertices."""
    for entry in manifest.get("organs", []):
        n_v = arrays[entry["vertices"]].shape[0]
        named = [entry["vertices"], entry.get("uv"), entry["motion"].get("basis")]
        for name in filter(None, named):
            if not np.isfinite(arrays[name]).all():
                raise PackageFormatError(path, f"{name}.npy", "finite values", "NaN or inf")
        faces = arrays[entry["faces"]]
        if faces.size and (faces.min() < 0 or faces.max() >= n_v):
            bad = int(np.argwhere((faces < 0) | (faces >= n_v))[0][0])
            raise PackageFormatError(path, f"{entry['faces']}.npy", f"vertex indices in [0, {n_v})",
                                     f"face {bad} = {faces[bad].tolist()}")
