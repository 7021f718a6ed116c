"""Validation of a manifest and of the arrays it declares, shared by reading and writing."""

from __future__ import annotations

import math

import numpy as np

from runtime.package.calibration import validate_calibration_manifest, validate_calibration_values
from runtime.package.markers import validate_marker_manifest, validate_marker_values
from runtime.package.organs import validate_organ_manifest, validate_organ_values
from runtime.package.records import (
    FORMAT_NAME,
    FORMAT_VERSION,
    MANIFEST,
    PackageFormatError,
)

__all__ = ["validate_manifest", "validate_values"]


def _type_name(value):
    return type(value).__name__ if value is not None else "null"


def _require(path, manifest, key, types, where=""):
    field_name = f"{where}{key}"
    if key not in manifest:
        raise PackageFormatError(path, f"manifest.{field_name}", "a required field", "no such field")
    value = manifest[key]
    types = types if isinstance(types, tuple) else (types,)
    # JSON true/false are Python bools, which are ints: refuse them where a number is expected.
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
        names = " or ".join(t.__name__ for t in types)
        raise PackageFormatError(path, f"manifest.{field_name}", names, f"{_type_name(value)} {value!r:.60}")
    return value


def validate_manifest(path, manifest):
    """Structure, types and cross-field consistency of a manifest (format 1)."""
    if not isinstance(manifest, dict):
        raise PackageFormatError(path, MANIFEST, "a JSON object", _type_name(manifest))
    if manifest.get("format") != FORMAT_NAME:
        raise PackageFormatError(path, "manifest.format", repr(FORMAT_NAME), repr(manifest.get("format")))
    version = _require(path, manifest, "format_version", list)
    if len(version) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) for v in version):
        raise PackageFormatError(path, "manifest.format_version", "[major, minor] integers", repr(version))
    if version[0] != FORMAT_VERSION[0]:
        raise PackageFormatError(
            path, "manifest.format_version", f"major version {FORMAT_VERSION[0]} (this reader)", f"{version[0]}.{version[1]}"
        )
    _require(path, manifest, "speaker", str)
    units = _require(path, manifest, "units", str)
    if units != "mm":
        raise PackageFormatError(path, "manifest.units", "'mm'", repr(units))
    parameters = _require(path, manifest, "parameters", list)
    seen = set()
    for i, p in enumerate(parameters):
        where = f"parameters[{i}]."
        if not isinstance(p, dict):
            raise PackageFormatError(path, f"manifest.parameters[{i}]", "an object", _type_name(p))
        name = _require(path, p, "name", str, where)
        if name in seen:
            raise PackageFormatError(path, f"manifest.{where}name", "unique parameter names", f"{name!r} twice")
        seen.add(name)
        _require(path, p, "description", str, where)
        stats = {key: _require(path, p, key, (int, float), where) for key in ("mean", "sd", "min", "max")}
        if not all(math.isfinite(v) for v in stats.values()) or stats["sd"] <= 0 or stats["min"] > stats["max"]:
            raise PackageFormatError(path, f"manifest.{where[:-1]}", "finite stats with sd > 0 and min <= max", repr(stats))
        unknown = set(p) - {"name", "description", "mean", "sd", "min", "max"}
        if unknown:
            raise PackageFormatError(path, f"manifest.{where[:-1]}", "fields name, description, mean, sd, min, max", f"also {sorted(unknown)}")

    arrays = _require(path, manifest, "arrays", dict)
    for name in ("mean", "basis", "faces", "uv"):
        if name not in arrays:
            raise PackageFormatError(path, f"manifest.arrays.{name}", "a declared array", "no such entry")
    for name, spec in arrays.items():
        where = f"arrays.{name}."
        if not isinstance(spec, dict):
            raise PackageFormatError(path, f"manifest.arrays.{name}", "an object", _type_name(spec))
        _require(path, spec, "member", str, where)
        dtype = _require(path, spec, "dtype", str, where)
        shape = _require(path, spec, "shape", list, where)
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in shape):
            raise PackageFormatError(path, f"manifest.{where}shape", "non-negative integers", repr(shape))
        try:
            np.dtype(dtype)
        except TypeError:
            raise PackageFormatError(path, f"manifest.{where}dtype", "a numpy dtype name", repr(dtype)) from None

    n_params = len(parameters)
    mean_shape = arrays["mean"]["shape"]
    n_vertices = mean_shape[0] if len(mean_shape) == 2 else None
    expected = {
        "mean": ("float32", [n_vertices, 3]),
        "basis": ("float32", [n_params, n_vertices, 3]),
        "faces": ("int32", [None, 3]),
        "uv": ("float32", [n_vertices, 2]),
    }
    textures = manifest.get("textures")
    if textures is not None:
        if not isinstance(textures, dict):
            raise PackageFormatError(path, "manifest.textures", "an object or null", _type_name(textures))
        mode = _require(path, textures, "mode", str, "textures.")
        if mode not in ("linear", "convex"):
            raise PackageFormatError(path, "manifest.textures.mode", "'linear' or 'convex'", repr(mode))
        weights = _require(path, textures, "weights", list, "textures.")
        rows = {len(r) if isinstance(r, list) else None for r in weights}
        shape = (len(weights), rows.pop()) if len(rows) == 1 and None not in rows and weights else None
        if "textures" not in arrays:
            raise PackageFormatError(path, "manifest.arrays.textures", "a declared array (textures are set)", "no such entry")
        k = arrays["textures"]["shape"][0] if arrays["textures"]["shape"] else None
        if shape is None or len(shape) != 2 or shape != (k, n_params + 1):
            raise PackageFormatError(path, "manifest.textures.weights", f"a ({k}, {n_params + 1}) matrix (K, P + 1)", f"shape {shape}")
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for row in weights for v in row):
            raise PackageFormatError(path, "manifest.textures.weights", "finite numbers", "a non-finite or non-numeric entry")
        tex_spec = arrays["textures"]
        if tex_spec["dtype"] not in ("uint8", "float16") or len(tex_spec["shape"]) != 4 or tex_spec["shape"][3] not in (3, 4):
            raise PackageFormatError(
                path, "manifest.arrays.textures", "(K, H, W, 3|4) uint8 or float16", f"{tex_spec['shape']} {tex_spec['dtype']}"
            )
    elif "textures" in arrays:
        raise PackageFormatError(path, "manifest.textures", "an object with mode and weights (a textures array is declared)", "null")

    for name, (dtype, shape) in expected.items():
        spec = arrays[name]
        ok = spec["dtype"] == dtype and len(spec["shape"]) == len(shape)
        ok = ok and all(e is None or e == s for e, s in zip(shape, spec["shape"]))
        if not ok:
            shown = [("V" if e is None and name != "faces" else "F") if e is None else e for e in shape]
            raise PackageFormatError(
                path, f"manifest.arrays.{name}", f"shape {shown} {dtype}", f"shape {spec['shape']} {spec['dtype']}"
            )

    for key in ("landmarks", "fdp"):
        entries = manifest.get(key, {})
        if not isinstance(entries, dict) or not all(isinstance(v, int) and not isinstance(v, bool) for v in entries.values()):
            raise PackageFormatError(path, f"manifest.{key}", "an object name -> vertex index", repr(entries)[:80])
        for label, index in entries.items():
            if n_vertices is not None and not 0 <= index < n_vertices:
                raise PackageFormatError(path, f"manifest.{key}.{label}", f"a vertex index in [0, {n_vertices})", str(index))
    fapu = manifest.get("fapu", {})
    if not isinstance(fapu, dict) or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in fapu.values()):
        raise PackageFormatError(path, "manifest.fapu", "an object name -> finite number", repr(fapu)[:80])
    fleshpoints = manifest.get("fleshpoints", {})
    if not isinstance(fleshpoints, dict):
        raise PackageFormatError(path, "manifest.fleshpoints", "an object label -> [triangle, b0, b1, b2]", _type_name(fleshpoints))
    for label, location in fleshpoints.items():
        if not (isinstance(location, list) and len(location) == 4 and isinstance(location[0], int)):
            raise PackageFormatError(path, f"manifest.fleshpoints.{label}", "[triangle index, b0, b1, b2]", repr(location)[:80])
    validate_marker_manifest(path, manifest, [p["name"] for p in parameters])
    validate_organ_manifest(path, manifest, [p["name"] for p in parameters])
    validate_calibration_manifest(path, manifest, n_params, n_vertices)
    if not isinstance(manifest.get("provenance", {}), dict):
        raise PackageFormatError(path, "manifest.provenance", "an object", _type_name(manifest.get("provenance")))


def validate_values(path, manifest, arrays):
    """Checks that need the array contents: finiteness, index ranges, texture weights."""
    for name in ("mean", "basis", "uv"):
        values = arrays[name]
        if not np.isfinite(values).all():
            bad = np.argwhere(~np.isfinite(values))[0].tolist()
            raise PackageFormatError(path, f"{name}.npy", "finite values", f"{values[tuple(bad)]} at index {bad}")
    faces = arrays["faces"]
    n_vertices = arrays["mean"].shape[0]
    if faces.size and (faces.min() < 0 or faces.max() >= n_vertices):
        bad = int(np.argwhere((faces < 0) | (faces >= n_vertices))[0][0])
        raise PackageFormatError(
            path, "faces.npy", f"vertex indices in [0, {n_vertices})", f"face {bad} = {faces[bad].tolist()}"
        )
    if "textures" in arrays and arrays["textures"].dtype == np.float16:
        # Layer by layer, so the check's temporary is one layer, not a second texture stack.
        for k, layer in enumerate(arrays["textures"]):
            if not np.isfinite(layer).all():
                raise PackageFormatError(path, "textures.npy", "finite values", f"NaN or inf in texture {k}")
    for key in ("fleshpoints",):
        for label, location in manifest.get(key, {}).items():
            if not 0 <= location[0] < len(faces):
                raise PackageFormatError(path, f"manifest.{key}.{label}", f"a triangle index in [0, {len(faces)})", str(location[0]))
    validate_marker_values(path, manifest, arrays)
    validate_organ_values(path, manifest, arrays)
    validate_calibration_values(path, manifest, arrays)
