"""The independent reference: the CPU-articulated mesh rendered through pyrender.

The runtime articulates on the GPU; here the same package is articulated by
:func:`runtime.geometry.model.articulate` in numpy and drawn by pyrender with the same camera (the
camera's view and projection are converted, not re-derived), so a disagreement in silhouette or
depth points at the runtime's shaders, not at a shared bug.

pyrender picks its OpenGL platform from ``PYOPENGL_PLATFORM`` when PyOpenGL is first imported,
once per process. :func:`reference_renderer` sets it (``egl`` by default) before that import and
refuses a different platform afterwards instead of failing obscurely.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np

from runtime.geometry import model
from runtime.camera import Camera, articulation_bounds, preset_camera

PLATFORMS = ("egl", "osmesa")


def _import_pyrender(platform):
    if platform not in PLATFORMS:
        raise ValueError(f"platform must be one of {PLATFORMS}, got {platform!r}")
    current = os.environ.get("PYOPENGL_PLATFORM")
    if "OpenGL" in sys.modules and current != platform:
        raise RuntimeError(
            f"PyOpenGL is already loaded for platform {current!r}; pyrender cannot switch to {platform!r} "
            "in this process"
        )
    os.environ["PYOPENGL_PLATFORM"] = platform
    import pyrender

    return pyrender


class ReferenceRenderer:
    """pyrender drawing of a package at any alpha, with the runtime's camera conventions.

    Parameters
    ----------
    package : ConformationPackage
    size : (int, int)
        (width, height), pixels.
    camera : {'front', 'three_quarter', 'profile'} or runtime.camera.Camera
        Presets are fitted exactly as :class:`runtime.renderer.Renderer` fits them.
    platform : {'egl', 'osmesa'}
        pyrender's OpenGL platform.
    """

    def __init__(self, package, *, size=(512, 512), camera="front", platform="egl"):
        self._pyrender = _import_pyrender(platform)
        self.platform = platform
        self.package = package
        self.size = (int(size[0]), int(size[1]))
        if isinstance(camera, str):
            camera = preset_camera(camera, articulation_bounds(package.mean, package.basis), aspect=size[0] / size[1])
        if not isinstance(camera, Camera):
            raise ValueError(f"camera must be a preset name or a Camera, got {camera!r}")
        self.camera = camera
        self._renderer = self._pyrender.OffscreenRenderer(*self.size)

    def render(self, alpha):
        """Colour and linear depth at ``alpha``.

        Returns
        -------
        colour : (H, W, 3) uint8
        depth : (H, W) float32
            Distance along the viewing axis in mm, ``inf`` where no surface is.
        """
        import trimesh

        pyrender = self._pyrender
        vertices = model.articulate(self.package.mean, self.package.basis, np.asarray(alpha, dtype=np.float64))
        mesh = trimesh.Trimesh(vertices=vertices, faces=self.package.faces, process=False)
        scene = pyrender.Scene(bg_color=(0.0, 0.0, 0.0, 1.0), ambient_light=(0.3, 0.3, 0.3))
        scene.add(pyrender.Mesh.from_trimesh(mesh, smooth=True))
        cam = self.camera
        scene.add(
            pyrender.PerspectiveCamera(
                yfov=math.radians(cam.fov_y), aspectRatio=self.size[0] / self.size[1], znear=cam.near, zfar=cam.far
            ),
            pose=np.linalg.inv(cam.view_matrix()),
        )
        scene.add(pyrender.DirectionalLight(intensity=3.0), pose=np.linalg.inv(cam.view_matrix()))
        # Another library's context (the runtime's OSMesa one, say) may have been made current
        # through Mesa's shared dispatch since pyrender last rendered; EGL then still believes
        # pyrender's context is current and would skip re-binding it. Unbind it first.
        self._unbind()
        colour, depth = self._renderer.render(scene)
        depth = np.where(depth > 0, depth, np.inf).astype(np.float32)
        return colour, depth

    def _unbind(self):
        platform = self._renderer._platform  # pyrender's own make_uncurrent is a no-op for EGL
        if self.platform == "egl":
            from OpenGL.EGL import EGL_NO_CONTEXT, EGL_NO_SURFACE, eglMakeCurrent

            eglMakeCurrent(platform._egl_display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT)

    def release(self):
        """Free pyrender's offscreen context (idempotent)."""
        if self._renderer is not None:
            self._renderer.delete()
            self._renderer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False


def silhouette_iou(depth_a, depth_b):
    """Intersection over union of the covered pixels (finite depth) of two depth images."""
    a, b = np.isfinite(depth_a), np.isfinite(depth_b)
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


def depth_agreement(depth_a, depth_b):
    """Largest depth difference on the pixels both renders cover, as a fraction of the depth range.

    Both renderers must sample depth at the same positions: the runtime's
    :meth:`~runtime.renderer.Renderer.render_depth` resolves its multisampled depth the way
    pyrender does (a blit), so on one driver a pixel's depth comes from the same sample.

    Parameters
    ----------
    depth_a, depth_b : (H, W) float arrays
        Linear depth, ``inf`` where no surface is.

    Returns
    -------
    float
        ``max |a - b| / (max - min)`` over pixels covered in both images (0 if none).
    """
    both = np.isfinite(depth_a) & np.isfinite(depth_b)
    if not both.any():
        return 0.0
    a, b = depth_a[both].astype(np.float64), depth_b[both].astype(np.float64)
    span = max(float(max(a.max(), b.max()) - min(a.min(), b.min())), 1e-12)
    return float(np.abs(a - b).max()) / span
