"""Pinhole cameras for the renderer: an explicit :class:`Camera`, presets fitted to a mesh, and
the articulation bounds they frame. The head pose is :mod:`runtime.pose`'s.

Conventions (docs/ARCHITECTURE.md, "Conventions"): millimetres, right-handed, y up, the face
looks toward +z, x toward the subject's left. View space is OpenGL's (camera looks along -z); image row 0 is the top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


#: Preset names accepted by :func:`preset_camera`.
PRESETS = ("front", "three_quarter", "profile")

# Direction from the target toward the eye for each preset (unit vectors, object space).
# three_quarter and profile look at the subject's left side (+x), 45 and 90 degrees off front.
_PRESET_DIRECTIONS = {
    "front": (0.0, 0.0, 1.0),
    "three_quarter": (math.sqrt(0.5), 0.0, math.sqrt(0.5)),
    "profile": (1.0, 0.0, 0.0),
}


@dataclass(frozen=True)
class Camera:
    """A perspective camera.

    Parameters
    ----------
    eye, target, up : (3,) float
        Eye position and look-at point (mm), and the up direction.
    fov_y : float
        Vertical field of view, degrees.
    near, far : float
        Clipping distances, mm (``0 < near < far``).
    """

    eye: tuple
    target: tuple
    up: tuple = (0.0, 1.0, 0.0)
    fov_y: float = 30.0
    near: float = 10.0
    far: float = 10000.0

    def __post_init__(self):
        for name in ("eye", "target", "up"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise ValueError(f"Camera.{name} must be 3 finite floats, got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(float(x) for x in value))
        if not 0.0 < self.fov_y < 180.0:
            raise ValueError(f"Camera.fov_y must be in (0, 180) degrees, got {self.fov_y}")
        if not 0.0 < self.near < self.far:
            raise ValueError(f"Camera needs 0 < near < far, got near={self.near}, far={self.far}")
        forward = np.subtract(self.target, self.eye)
        if np.linalg.norm(forward) == 0.0:
            raise ValueError("Camera.eye and Camera.target coincide")
        if np.linalg.norm(np.cross(forward, self.up)) <= 1e-9 * np.linalg.norm(forward):
            raise ValueError("Camera.up is parallel to the viewing direction")

    def view_matrix(self):
        """World-to-view rigid transform (OpenGL look-at).

        Returns
        -------
        (4, 4) float64 array
            Column-vector convention: ``x_view = V @ [x, 1]``.
        """
        eye = np.asarray(self.eye)
        forward = np.asarray(self.target) - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, self.up)
        right /= np.linalg.norm(right)
        true_up = np.cross(right, forward)
        view = np.eye(4)
        view[0, :3], view[1, :3], view[2, :3] = right, true_up, -forward
        view[:3, 3] = -view[:3, :3] @ eye
        return view

    def projection_matrix(self, aspect):
        """OpenGL perspective projection.

        Parameters
        ----------
        aspect : float
            Width / height of the image.

        Returns
        -------
        (4, 4) float64 array
        """
        f = 1.0 / math.tan(math.radians(self.fov_y) / 2.0)
        n, far = self.near, self.far
        proj = np.zeros((4, 4))
        proj[0, 0] = f / aspect
        proj[1, 1] = f
        proj[2, 2] = (far + n) / (n - far)
        proj[2, 3] = 2.0 * far * n / (n - far)
        proj[3, 2] = -1.0
        return proj

    def project(self, points, size):
        """Pixel coordinates of points (for tests and overlays).

        Parameters
        ----------
        points : (N, 3) float array, mm
        size : (int, int)
            (width, height) of the image.

        Returns
        -------
        (N, 2) float64 array
            (column, row) with row 0 at the top, pixel centres at integer + 0.5.
        """
        width, height = size
        points = np.asarray(points, dtype=np.float64)
        clip = np.c_[points, np.ones(len(points))] @ (self.projection_matrix(width / height) @ self.view_matrix()).T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.c_[(ndc[:, 0] + 1.0) * 0.5 * width, (1.0 - ndc[:, 1]) * 0.5 * height]


def articulation_bounds(mean, basis, extent=2.0):
    """Axis-aligned bounds of the mean shape and of every single mode at +-extent SD.

    Parameters
    ----------
    mean : (V, 3) float array
    basis : (P, V, 3) float array
    extent : float
        SD units.

    Returns
    -------
    ((3,) float64, (3,) float64)
        Minimum and maximum corner, mm.
    """
    mean = np.asarray(mean, dtype=np.float64)
    lo, hi = mean.min(axis=0), mean.max(axis=0)
    for mode in np.asarray(basis, dtype=np.float64):
        for sign in (-extent, extent):
            moved = mean + sign * mode
            lo, hi = np.minimum(lo, moved.min(axis=0)), np.maximum(hi, moved.max(axis=0))
    return lo, hi


def preset_camera(name, bounds, *, aspect=1.0, fov_y=30.0, fill=0.9):
    """A preset camera that frames the box ``bounds`` so it fills ``fill`` of the image.

    Parameters
    ----------
    name : {'front', 'three_quarter', 'profile'}
        ``front`` looks along -z at the face; ``three_quarter`` from 45 degrees toward the
        subject's left (+x); ``profile`` from the subject's left side, along -x.
    bounds : ((3,), (3,)) float
        Minimum and maximum corner of the box to frame, mm (see :func:`articulation_bounds`).
    aspect : float
        Image width / height.
    fov_y : float
        Vertical field of view, degrees.
    fill : float
        Fraction of the image height (or width) the box's projection may span, in (0, 1].

    Returns
    -------
    Camera
    """
    if name not in PRESETS:
        raise ValueError(f"camera preset must be one of {PRESETS}, got {name!r}")
    if not 0.0 < fill <= 1.0:
        raise ValueError(f"fill must be in (0, 1], got {fill}")
    lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
    center = 0.5 * (lo + hi)
    back = np.asarray(_PRESET_DIRECTIONS[name])  # from target toward eye
    up = np.array([0.0, 1.0, 0.0])
    right = np.cross(up, back)  # camera's right in object space
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    rel = corners - center
    along, horizontal, vertical = rel @ back, rel @ right, rel @ up
    tan_half = math.tan(math.radians(fov_y) / 2.0) * fill
    # A corner at depth (d - along) in front of the eye projects inside the image when
    # |vertical| <= (d - along) tan_half and |horizontal| <= (d - along) tan_half aspect.
    distance = float(np.max(along + np.maximum(np.abs(vertical), np.abs(horizontal) / aspect) / tan_half))
    radius = float(np.linalg.norm(hi - lo)) * 0.5
    near = max(distance - 2.0 * radius, distance * 0.01)
    far = distance + 2.0 * radius
    return Camera(eye=tuple(center + distance * back), target=tuple(center), up=tuple(up),
                  fov_y=fov_y, near=near, far=far)


