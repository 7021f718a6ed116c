"""Pinhole cameras for the renderer: an explicit :class:`Camera`, presets fitted to a mesh, the
views they frame (the head, head and shoulders, the whole mesh) and the articulation bounds of
each. The head pose is :mod:`runtime.pose`'s.

A preset camera is fitted in three steps: the view's region (:func:`view_bounds`: a box of the
mesh's vertices over every mode at +-2 SD), the points to keep in the image (the box's corners,
moved by each head pose of a track when there are poses: :func:`posed_corners`) and the fit
itself (:func:`frame_points`: the nearest distance along the preset's direction, turned by the
orbit, at which every point projects inside ``fill`` of the image; the zoom then narrows the field
of view).

Conventions (docs/ARCHITECTURE.md, "Conventions"): millimetres, right-handed, y up, the face
looks toward +z, x toward the subject's left. View space is OpenGL's (camera looks along -z); image row 0 is the top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


#: Preset names accepted by :func:`preset_camera`.
PRESETS = ("front", "three_quarter", "profile")

#: What a preset frames (names as three.js avatar tools use them): ``head`` the head from the
#: chin to the top of the skull, ear to ear; ``upper`` the head and shoulders; ``full`` the whole
#: mesh (the articulation bounds of every vertex).
VIEWS = ("head", "upper", "full")

#: Largest orbit pitch, degrees: beyond it the camera's up would turn over.
MAX_ORBIT_PITCH = 80.0

#: Zoom factors a preset takes (1: the fitted framing).
ZOOM_RANGE = (0.1, 10.0)

# The head region from the chin: vertices above the chin less this share of the head's height
# (the chin's underside moves down with the jaw; articulation bounds add the rest). The upper
# region reaches this share of the head's height below the chin (the shoulders' top).
_HEAD_BELOW_CHIN = 0.05
_UPPER_BELOW_CHIN = 0.6

# Where the chin and the top of the skull are: landmark names first, then MPEG-4 FDP points.
_CHIN_POINTS = (("landmarks", "gnathion"), ("fdp", "2.1"), ("landmarks", "pogonion"), ("fdp", "2.10"))
_TOP_POINTS = (("fdp", "11.4"), ("landmarks", "vertex"))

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


def preset_camera(name, bounds, *, aspect=1.0, fov_y=30.0, fill=0.9, orbit=(0.0, 0.0), zoom=1.0, poses=None):
    """A preset camera that frames the box ``bounds`` so it fills ``fill`` of the image.

    Parameters
    ----------
    name : {'front', 'three_quarter', 'profile'}
        ``front`` looks along -z at the face; ``three_quarter`` from 45 degrees toward the
        subject's left (+x); ``profile`` from the subject's left side, along -x.
    bounds : ((3,), (3,)) float
        Minimum and maximum corner of the box to frame, mm (see :func:`view_bounds`,
        :func:`articulation_bounds`).
    aspect : float
        Image width / height.
    fov_y : float
        Vertical field of view, degrees (before the zoom).
    fill : float
        Fraction of the image height (or width) the box's projection may span, in (0, 1].
    orbit : (float, float)
        (yaw, pitch) degrees added to the preset's direction (see :func:`orbit_direction`).
    zoom : float
        Magnification of the fitted framing (see :func:`frame_points`).
    poses : (N, 4, 4) float array, optional
        Head poses the box must stay in view through (see :func:`posed_corners`).

    Returns
    -------
    Camera
    """
    back = orbit_direction(name, orbit)
    return frame_points(posed_corners(bounds, poses), back, aspect=aspect, fov_y=fov_y, fill=fill, zoom=zoom)

def _feature_vertex(mean, landmarks, fdp, choices):
    """The first of ``choices`` (table, name) present: that vertex's (3,) position, else None."""
    tables = {"landmarks": landmarks or {}, "fdp": fdp or {}}
    for table, name in choices:
        index = tables[table].get(name)
        if index is not None and 0 <= int(index) < len(mean):
            return mean[int(index)]
    return None


def view_bounds(view, mean, basis, *, landmarks=None, fdp=None, extent=2.0):
    """The box a view frames: the articulation bounds of the view's vertices.

    The head is found from the chin (landmark ``gnathion``, else FDP 2.1, else ``pogonion`` /
    FDP 2.10) and the top of the skull (FDP 11.4, else the mesh's highest vertex): ``head`` keeps
    the vertices from just below the chin up, ``upper`` those down to 0.6 head heights below the
    chin. A mesh without a chin point, or whose region would be empty, is framed whole.

    Parameters
    ----------
    view : {'head', 'upper', 'full'}
    mean : (V, 3) float array, mm
    basis : (P, V, 3) float array, mm per SD
    landmarks, fdp : dict of str -> int, optional
        The package's landmarks and MPEG-4 feature points (vertex indices).
    extent : float
        SD units of the articulation bounds (see :func:`articulation_bounds`).

    Returns
    -------
    ((3,) float64, (3,) float64)
        Minimum and maximum corner, mm.
    """
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
    mean = np.asarray(mean, dtype=np.float64)
    basis = np.asarray(basis)
    chin = None if view == "full" else _feature_vertex(mean, landmarks, fdp, _CHIN_POINTS)
    if chin is None:
        return articulation_bounds(mean, basis, extent)
    top = _feature_vertex(mean, landmarks, fdp, _TOP_POINTS)
    top_y = float(mean[:, 1].max()) if top is None else float(top[1])
    height = top_y - float(chin[1])
    if not height > 0.0:
        return articulation_bounds(mean, basis, extent)
    below = _HEAD_BELOW_CHIN if view == "head" else _UPPER_BELOW_CHIN
    keep = mean[:, 1] >= chin[1] - below * height
    if view == "head":
        keep &= mean[:, 1] <= top_y + _HEAD_BELOW_CHIN * height
    if keep.sum() < 4:
        return articulation_bounds(mean, basis, extent)
    return articulation_bounds(mean[keep], basis[:, keep], extent)


def box_corners(bounds):
    """(8, 3) float64 corners of the box ``(lo, hi)``."""
    lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def posed_corners(bounds, poses):
    """The box's corners moved by every head pose: the points a camera must keep in view.

    Parameters
    ----------
    bounds : ((3,), (3,)) float, mm
    poses : (N, 4, 4) float array, or None
        Rigid model matrices (:func:`runtime.pose.pose_matrix`); None: the box unposed.

    Returns
    -------
    (8 N, 3) float64 array (8 without poses), mm
    """
    corners = box_corners(bounds)
    if poses is None:
        return corners
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    moved = np.einsum("nij,kj->nki", poses[:, :3, :3], corners) + poses[:, None, :3, 3]
    return moved.reshape(-1, 3)


def orbit_direction(name, orbit=(0.0, 0.0)):
    """The unit direction from the target toward the eye: the preset's, turned by the orbit.

    Parameters
    ----------
    name : {'front', 'three_quarter', 'profile'}
    orbit : (float, float)
        (yaw, pitch), degrees: yaw about y (+: the camera moves toward the subject's left, as
        from ``front`` to ``three_quarter``), then pitch (+: the camera rises and looks down),
        ``|pitch| <= 80``.

    Returns
    -------
    (3,) float64 array
    """
    if name not in PRESETS:
        raise ValueError(f"camera preset must be one of {PRESETS}, got {name!r}")
    yaw, pitch = (float(a) for a in orbit)
    if not (math.isfinite(yaw) and math.isfinite(pitch) and abs(pitch) <= MAX_ORBIT_PITCH):
        raise ValueError(f"orbit must be finite (yaw, pitch) degrees with |pitch| <= {MAX_ORBIT_PITCH:g}, "
                         f"got {orbit!r}")
    back = np.asarray(_PRESET_DIRECTIONS[name], dtype=np.float64)
    if yaw == 0.0 and pitch == 0.0:
        return back
    azimuth = math.atan2(back[0], back[2]) + math.radians(yaw)
    elevation = math.radians(pitch)
    level = math.cos(elevation)
    return np.array([math.sin(azimuth) * level, math.sin(elevation), math.cos(azimuth) * level])


def frame_points(points, back, *, aspect=1.0, fov_y=30.0, fill=0.9, zoom=1.0):
    """A camera looking along ``-back`` at the points' box centre, near enough that every point
    projects inside ``fill`` of the image, then zoomed by narrowing the field of view.

    Parameters
    ----------
    points : (N, 3) float array, mm
    back : (3,) float
        Unit direction from the target toward the eye (:func:`orbit_direction`).
    aspect, fov_y, fill
        As for :func:`preset_camera`.
    zoom : float
        > 1 magnifies (the field of view's tangent divided by it), < 1 widens; in
        :data:`ZOOM_RANGE`.

    Returns
    -------
    Camera
    """
    if not 0.0 < fill <= 1.0:
        raise ValueError(f"fill must be in (0, 1], got {fill}")
    zoom = float(zoom)
    if not ZOOM_RANGE[0] <= zoom <= ZOOM_RANGE[1]:
        raise ValueError(f"zoom must be in [{ZOOM_RANGE[0]:g}, {ZOOM_RANGE[1]:g}], got {zoom!r}")
    points = np.asarray(points, dtype=np.float64)
    lo, hi = points.min(axis=0), points.max(axis=0)
    center = 0.5 * (lo + hi)
    back = np.asarray(back, dtype=np.float64)
    world_up = np.array([0.0, 1.0, 0.0])
    right = np.cross(world_up, back)  # camera's right in object space
    # Level presets keep y as the image's up exactly; a pitched one uses the camera's own up.
    up = world_up if back[1] == 0.0 else np.cross(back, right / np.linalg.norm(right))
    rel = points - center
    along, horizontal, vertical = rel @ back, rel @ right, rel @ up
    tan_half = math.tan(math.radians(fov_y) / 2.0) * fill
    # A point at depth (d - along) in front of the eye projects inside the image when
    # |vertical| <= (d - along) tan_half and |horizontal| <= (d - along) tan_half aspect.
    distance = float(np.max(along + np.maximum(np.abs(vertical), np.abs(horizontal) / aspect) / tan_half))
    radius = float(np.linalg.norm(hi - lo)) * 0.5
    near = max(distance - 2.0 * radius, distance * 0.01)
    far = distance + 2.0 * radius
    if zoom != 1.0:
        fov_y = math.degrees(2.0 * math.atan(math.tan(math.radians(fov_y) / 2.0) / zoom))
    return Camera(eye=tuple(center + distance * back), target=tuple(center), up=tuple(world_up),
                  fov_y=fov_y, near=near, far=far)
