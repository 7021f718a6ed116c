"""Checks of what the renderer front receives, so that the passes can trust their inputs."""

from __future__ import annotations

import numpy as np

from runtime.errors import InputError


class RendererError(InputError):
    """A package, option or value the renderer cannot draw (the message names which and why)."""


def check_package(package):
    """Shapes and values the renderer relies on; raises ValueError naming the field.

    Parameters
    ----------
    package : runtime.package.ConformationPackage
    """
    mean = np.asarray(package.mean)
    basis = np.asarray(package.basis)
    faces = np.asarray(package.faces)
    uv = np.asarray(package.uv)
    if mean.ndim != 2 or mean.shape[1] != 3 or mean.shape[0] == 0:
        raise RendererError(f"package.mean must be (V, 3) with V > 0, got {mean.shape}")
    n_vertices = mean.shape[0]
    if basis.ndim != 3 or basis.shape[1:] != mean.shape:
        raise RendererError(f"package.basis must be (P, {n_vertices}, 3), got {basis.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] == 0 or faces.dtype.kind not in "iu":
        raise RendererError(f"package.faces must be (F, 3) integers with F > 0, got {faces.shape} {faces.dtype}")
    if faces.min() < 0 or faces.max() >= n_vertices:
        raise RendererError(
            f"package.faces index out of range: expected 0..{n_vertices - 1}, found {faces.min()}..{faces.max()}"
        )
    if uv.shape != (n_vertices, 2):
        raise RendererError(f"package.uv must be ({n_vertices}, 2), got {uv.shape}")
    for name, array in (("mean", mean), ("basis", basis), ("uv", uv)):
        if not np.all(np.isfinite(array)):
            raise RendererError(f"package.{name} contains NaN or inf")
    textures = package.textures
    if textures is not None:
        images = np.asarray(textures.images)
        weights = np.asarray(textures.weights)
        if images.ndim != 4 or images.shape[0] == 0 or images.shape[3] not in (3, 4):
            raise RendererError(f"package.textures.images must be (K, H, W, 3|4) with K > 0, got {images.shape}")
        if images.dtype not in (np.uint8, np.float16):
            raise RendererError(f"package.textures.images must be uint8 or float16, got {images.dtype}")
        if weights.shape != (images.shape[0], basis.shape[0] + 1):
            raise RendererError(
                f"package.textures.weights must be ({images.shape[0]}, {basis.shape[0] + 1}), got {weights.shape}"
            )
        if not np.all(np.isfinite(weights)):
            raise RendererError("package.textures.weights contains NaN or inf")
        if textures.mode not in ("linear", "convex"):
            raise RendererError(f"package.textures.mode must be 'linear' or 'convex', got {textures.mode!r}")


def check_colour(value, name):
    """A colour as a tuple of 3 or 4 floats in [0, 1]; raises ValueError naming ``name``."""
    rgba = tuple(float(x) for x in value)
    if len(rgba) not in (3, 4) or not all(0.0 <= x <= 1.0 for x in rgba):
        raise RendererError(f"{name} must be 3 or 4 floats in [0, 1], got {value!r}")
    return rgba
