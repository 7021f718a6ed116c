"""Writing packages: the manifest a package declares and the atomic ZIP write."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from runtime.atomic import atomic_path
from runtime.package.calibration import calibration_arrays, calibration_manifest
from runtime.package.markers import marker_arrays, marker_manifest
from runtime.package.organs import organ_arrays, organ_manifest
from runtime.package.records import FORMAT_NAME, FORMAT_VERSION, MANIFEST
from runtime.package.validation import validate_manifest, validate_values

__all__ = ["manifest_of", "save_package"]


def _npy_bytes(array):
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def _arrays_of(package):
    arrays = {
        "mean": np.asarray(package.mean, dtype=np.float32),
        "basis": np.asarray(package.basis, dtype=np.float32),
        "faces": np.asarray(package.faces, dtype=np.int32),
        "uv": np.asarray(package.uv, dtype=np.float32),
    }
    if package.textures is not None:
        images = np.asarray(package.textures.images)
        if images.dtype not in (np.uint8, np.float16):
            images = images.astype(np.float16)
        arrays["textures"] = images
    if package.markers is not None:
        arrays.update(marker_arrays(package.markers))
    arrays.update(organ_arrays(package.organs))
    arrays.update(calibration_arrays(package.calibration))
    return arrays


def manifest_of(package, arrays=None):
    """The manifest dictionary that :func:`save_package` writes for ``package``."""
    arrays = _arrays_of(package) if arrays is None else arrays
    from runtime import __version__

    textures = None
    if package.textures is not None:
        textures = {
            "mode": package.textures.mode,
            "weights": np.asarray(package.textures.weights, dtype=np.float64).tolist(),
        }
    manifest = {
        "format": FORMAT_NAME,
        "format_version": list(FORMAT_VERSION),
        "generator": {"name": "talkinghead", "version": __version__},
        "speaker": package.speaker,
        "units": package.units,
        "parameters": [
            {
                "name": p.name,
                "description": p.description,
                "mean": float(p.mean),
                "sd": float(p.sd),
                "min": float(p.min),
                "max": float(p.max),
            }
            for p in package.parameters
        ],
        "arrays": {
            name: {"member": f"{name}.npy", "dtype": str(a.dtype), "shape": list(a.shape)}
            for name, a in arrays.items()
        },
        "textures": textures,
        "landmarks": {str(k): int(v) for k, v in package.landmarks.items()},
        "fdp": {str(k): int(v) for k, v in package.fdp.items()},
        "fapu": {str(k): float(v) for k, v in package.fapu.items()},
        "fleshpoints": {str(k): [int(v[0])] + [float(b) for b in v[1:]] for k, v in package.fleshpoints.items()},
        "provenance": package.provenance,
    }
    if package.markers is not None:
        manifest["markers"] = marker_manifest(package.markers)
    if package.organs:
        manifest["organs"] = organ_manifest(package.organs)
    if package.calibration is not None:
        manifest["calibration"] = calibration_manifest(package.calibration)
    return manifest


def save_package(package, path):
    """Write ``package`` to ``path`` atomically.

    The package is validated exactly as :func:`load_package` validates a file, before anything
    is written, so a package that saves also loads.

    Raises
    ------
    PackageFormatError
        If the package violates format 1 (the error names the field).
    """
    path = Path(path)
    arrays = _arrays_of(package)
    manifest = manifest_of(package, arrays)
    manifest_text = json.dumps(manifest, indent=1, allow_nan=False)
    validate_manifest(path, json.loads(manifest_text))
    validate_values(path, manifest, arrays)

    with atomic_path(path, suffix=".tmp") as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
            zf.writestr(MANIFEST, manifest_text)
            for name, array in arrays.items():
                zf.writestr(f"{name}.npy", _npy_bytes(array))
