"""The marker model's manifest form: ``markers`` in the manifest, two float64 arrays beside it."""

from __future__ import annotations

import math

import numpy as np

from runtime.package.records import MarkerModel, PackageFormatError

__all__ = ["finite_numbers", "marker_arrays", "marker_manifest", "marker_model", "validate_marker_manifest",
           "validate_marker_values"]

_STEP_KEYS = {"name", "coords", "direction", "sd", "skew", "quadratic", "rotation_rad_per_sd"}


def marker_arrays(markers):
    """The arrays a :class:`MarkerModel` stores: name -> (N, 3) and (P, N, 3) float64."""
    return {"marker_mean": np.asarray(markers.mean, dtype=np.float64),
            "marker_columns": np.asarray(markers.columns, dtype=np.float64)}


def marker_manifest(markers):
    """The manifest's ``markers`` object (everything but the two arrays)."""
    steps = []
    for step in markers.steps:
        out = {"name": str(step["name"]), "coords": [int(c) for c in step["coords"]],
               "direction": [float(v) for v in step["direction"]], "sd": float(step["sd"])}
        if "quadratic" in step:
            out["skew"] = float(step["skew"])
            out["quadratic"] = [float(v) for v in np.ravel(step["quadratic"])]
        if "rotation_rad_per_sd" in step:
            out["rotation_rad_per_sd"] = [float(v) for v in step["rotation_rad_per_sd"]]
        steps.append(out)
    return {"labels": [str(s) for s in markers.labels], "steps": steps,
            "skull": {str(k): [float(v) for v in xyz] for k, xyz in markers.skull.items()},
            "mean": "marker_mean", "columns": "marker_columns"}


def marker_model(manifest, arrays):
    """The :class:`MarkerModel` of a validated manifest and its arrays, or None."""
    entry = manifest.get("markers")
    if entry is None:
        return None
    return MarkerModel(labels=list(entry["labels"]), mean=arrays[entry["mean"]], columns=arrays[entry["columns"]],
                       steps=[dict(s) for s in entry["steps"]], skull={k: list(v) for k, v in entry["skull"].items()})


def finite_numbers(values, n=None):
    """Whether ``values`` is a list of (``n``) finite JSON numbers (no booleans)."""
    return (isinstance(values, list) and (n is None or len(values) == n)
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values))


def validate_marker_manifest(path, manifest, parameter_names):
    """Structure of ``manifest['markers']`` against the parameters and the declared arrays."""
    entry = manifest.get("markers")
    if entry is None:
        return
    where = "manifest.markers"
    if not isinstance(entry, dict):
        raise PackageFormatError(path, where, "an object or null", type(entry).__name__)
    missing = {"labels", "steps", "skull", "mean", "columns"} - set(entry)
    if missing:
        raise PackageFormatError(path, where, "fields labels, steps, skull, mean, columns", f"no {sorted(missing)}")
    labels = entry["labels"]
    if not (isinstance(labels, list) and labels and all(isinstance(s, str) for s in labels)
            and len(set(labels)) == len(labels)):
        raise PackageFormatError(path, f"{where}.labels", "a non-empty list of unique strings", repr(labels)[:80])
    n = len(labels)
    arrays = manifest["arrays"]
    for key, shape in (("mean", [n, 3]), ("columns", [len(parameter_names), n, 3])):
        name = entry[key]
        spec = arrays.get(name) if isinstance(name, str) else None
        if spec is None:
            raise PackageFormatError(path, f"{where}.{key}", "the name of a declared array", repr(name)[:80])
        if spec["dtype"] != "float64" or spec["shape"] != shape:
            raise PackageFormatError(path, f"manifest.arrays.{name}", f"shape {shape} float64",
                                     f"shape {spec['shape']} {spec['dtype']}")
    skull = entry["skull"]
    if not (isinstance(skull, dict) and all(finite_numbers(v, 3) for v in skull.values())):
        raise PackageFormatError(path, f"{where}.skull", "an object label -> [x, y, z] finite numbers", repr(skull)[:80])
    steps = entry["steps"]
    names = [s.get("name") if isinstance(s, dict) else None for s in steps] if isinstance(steps, list) else None
    if names != list(parameter_names):
        raise PackageFormatError(path, f"{where}.steps", f"one step per parameter, in order {list(parameter_names)}",
                                 repr(names)[:80])
    for k, step in enumerate(steps):
        at = f"{where}.steps[{k}]"
        unknown = set(step) - _STEP_KEYS
        if unknown:
            raise PackageFormatError(path, at, f"fields {sorted(_STEP_KEYS)}", f"also {sorted(unknown)}")
        coords = step.get("coords")
        if not (isinstance(coords, list) and coords and all(isinstance(c, int) and not isinstance(c, bool)
                                                            and 0 <= c < 3 * n for c in coords)):
            raise PackageFormatError(path, f"{at}.coords", f"coordinate indices in [0, {3 * n})", repr(coords)[:80])
        if not finite_numbers(step.get("direction"), len(coords)):
            raise PackageFormatError(path, f"{at}.direction", f"{len(coords)} finite numbers",
                                     repr(step.get("direction"))[:80])
        sd = step.get("sd")
        if not finite_numbers([sd]) or not sd > 0:
            raise PackageFormatError(path, f"{at}.sd", "a finite number > 0", repr(sd))
        if ("quadratic" in step) != ("skew" in step):
            raise PackageFormatError(path, at, "skew and quadratic together", f"only {'skew' if 'skew' in step else 'quadratic'}")
        if "quadratic" in step and not (finite_numbers([step["skew"]]) and finite_numbers(step["quadratic"], 3 * n)):
            raise PackageFormatError(path, f"{at}.quadratic", f"a finite skew and {3 * n} finite numbers", "other values")
        if "rotation_rad_per_sd" in step and not finite_numbers(step["rotation_rad_per_sd"], 3):
            raise PackageFormatError(path, f"{at}.rotation_rad_per_sd", "3 finite numbers",
                                     repr(step["rotation_rad_per_sd"])[:80])


def validate_marker_values(path, manifest, arrays):
    """The marker arrays are finite."""
    entry = manifest.get("markers")
    if entry is None:
        return
    for key in ("mean", "columns"):
        values = arrays[entry[key]]
        if not np.isfinite(values).all():
            raise PackageFormatError(path, f"{entry[key]}.npy", "finite values", "NaN or inf")
