"""The calibration's manifest form (format 1.3): ``calibration`` in the manifest, four arrays beside it.

::

    "calibration": {"scheme": "arkit", "names": ["browInnerUp", ...], "method": "geometry",
                    "rig": {"file": "facecap-rig.glb", "mesh": "head", "vertices": 2694},
                    "residual_mm": 0.41, "fit": {...},
                    "shapes": "calibration_shapes",     (K, V, 3) float32, mm on the speaker's mesh
                    "normal": "calibration_normal",     (K, K) float64
                    "rhs": "calibration_rhs",           (K, P + 1) float64
                    "inverse": "calibration_inverse"}   (P, K + 1) float64

Names are unique non-empty strings; ``normal`` is symmetric with a positive diagonal; every
array is finite. 1.0-1.2 files have no calibration.
"""

from __future__ import annotations

import numpy as np

from runtime.package.markers import finite_numbers
from runtime.package.records import Calibration, PackageFormatError

__all__ = ["calibration_arrays", "calibration_manifest", "calibration_of", "validate_calibration_manifest",
           "validate_calibration_values"]

SCHEMES = ("arkit", "oculus", "vrm", "custom")
METHODS = ("geometry", "performance")
_ARRAYS = ("shapes", "normal", "rhs", "inverse")
_KEYS = {"scheme", "names", "method", "rig", "residual_mm", "fit"} | set(_ARRAYS)


def calibration_arrays(calibration):
    """Array name -> array of a :class:`Calibration` (none for None)."""
    if calibration is None:
        return {}
    return {"calibration_shapes": np.asarray(calibration.shapes, dtype=np.float32),
            "calibration_normal": np.asarray(calibration.normal, dtype=np.float64),
            "calibration_rhs": np.asarray(calibration.rhs, dtype=np.float64),
            "calibration_inverse": np.asarray(calibration.inverse, dtype=np.float64)}


def calibration_manifest(calibration):
    """The manifest's ``calibration`` object."""
    out = {"scheme": str(calibration.scheme), "names": [str(n) for n in calibration.names],
           "method": str(calibration.method), "rig": dict(calibration.rig),
           "residual_mm": float(calibration.residual_mm), "fit": dict(calibration.fit)}
    out.update({key: f"calibration_{key}" for key in _ARRAYS})
    return out


def calibration_of(manifest, arrays):
    """The :class:`Calibration` of a validated manifest and its arrays, or None."""
    entry = manifest.get("calibration")
    if entry is None:
        return None
    return Calibration(scheme=entry["scheme"], names=list(entry["names"]), rig=dict(entry["rig"]),
                       method=entry["method"], residual_mm=float(entry["residual_mm"]), fit=dict(entry.get("fit", {})),
                       **{key: arrays[entry[key]] for key in _ARRAYS})


def validate_calibration_manifest(path, manifest, n_parameters, n_vertices):
    """Structure of ``manifest['calibration']`` against the parameters, the mesh and the arrays."""
    entry = manifest.get("calibration")
    if entry is None:
        return
    where = "manifest.calibration"
    if not isinstance(entry, dict):
        raise PackageFormatError(path, where, "an object or null", type(entry).__name__)
    missing = (_KEYS - {"fit"}) - set(entry)
    if missing:
        raise PackageFormatError(path, where, f"fields {sorted(_KEYS - {'fit'})}", f"no {sorted(missing)}")
    unknown = set(entry) - _KEYS
    if unknown:
        raise PackageFormatError(path, where, f"fields {sorted(_KEYS)}", f"also {sorted(unknown)}")
    if entry["scheme"] not in SCHEMES:
        raise PackageFormatError(path, f"{where}.scheme", " or ".join(SCHEMES), repr(entry["scheme"])[:40])
    if entry["method"] not in METHODS:
        raise PackageFormatError(path, f"{where}.method", " or ".join(METHODS), repr(entry["method"])[:40])
    names = entry["names"]
    if not (isinstance(names, list) and names and all(isinstance(n, str) and n for n in names)
            and len(set(names)) == len(names)):
        raise PackageFormatError(path, f"{where}.names", "a non-empty list of unique names", repr(names)[:80])
    if not isinstance(entry["rig"], dict):
        raise PackageFormatError(path, f"{where}.rig", "an object", type(entry["rig"]).__name__)
    if not isinstance(entry.get("fit", {}), dict):
        raise PackageFormatError(path, f"{where}.fit", "an object", type(entry["fit"]).__name__)
    if not finite_numbers([entry["residual_mm"]]) or entry["residual_mm"] < 0:
        raise PackageFormatError(path, f"{where}.residual_mm", "a finite number >= 0", repr(entry["residual_mm"])[:40])
    k = len(names)
    shapes = {"shapes": ("float32", [k, n_vertices, 3]), "normal": ("float64", [k, k]),
              "rhs": ("float64", [k, n_parameters + 1]), "inverse": ("float64", [n_parameters, k + 1])}
    arrays = manifest["arrays"]
    for key, (dtype, shape) in shapes.items():
        name = entry[key]
        spec = arrays.get(name) if isinstance(name, str) else None
        if spec is None or name in ("mean", "basis", "faces", "uv", "textures"):
            raise PackageFormatError(path, f"{where}.{key}", "the name of a declared calibration array", repr(name)[:80])
        if spec["dtype"] != dtype or spec["shape"] != shape:
            raise PackageFormatError(path, f"manifest.arrays.{name}", f"shape {shape} {dtype}",
                                     f"shape {spec['shape']} {spec['dtype']}")


def validate_calibration_values(path, manifest, arrays):
    """Finite arrays; a symmetric normal matrix with a positive diagonal."""
    entry = manifest.get("calibration")
    if entry is None:
        return
    for key in _ARRAYS:
        if not np.isfinite(arrays[entry[key]]).all():
            raise PackageFormatError(path, f"{entry[key]}.npy", "finite values", "NaN or inf")
    normal = arrays[entry["normal"]]
    if not (np.allclose(normal, normal.T, rtol=1e-9, atol=1e-9 * max(1.0, float(np.abs(normal).max())))
            and (np.diag(normal) > 0).all()):
        raise PackageFormatError(path, f"{entry['normal']}.npy", "a symmetric matrix with a positive diagonal",
                                 "another matrix")
