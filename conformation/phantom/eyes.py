"""The phantom's eyes: eyeballs that gaze turns about their centres, upper lids that blink closes.

Every eye part is a rigid organ (:class:`runtime.package.RigidMotion`) whose steps follow the eye
channels (:data:`runtime.pose.EYE_CHANNELS`), so the organ machinery moves them as it moves the
jaw's organs, in numpy (:func:`runtime.organs.rigid_transform`), on the GPU and in glTF:

- ``eye_l`` / ``eye_r``: a sphere of :data:`EYE_RADIUS` mm whose front stands
  :data:`PROTRUSION` mm out of the skin at the painted eye's centre, so the skin hides all but
  its front cap. Its texture is a strip over the angle from its front axis (pupil, iris, white),
  so the iris is where the eyeball looks. Steps: ``gaze_pitch`` about +x (positive: down, as
  ``head_pitch``), then ``gaze_yaw`` about +y (positive: toward the subject's left, as
  ``head_yaw``), one degree per degree, about the eyeball's centre.
- ``upper_lid_l`` / ``upper_lid_r``: a spherical shell just outside the eyeball (skin coloured,
  a dark lash line at its edge) turned about the eyeball's left-right axis by ``blink``: its edge
  over the iris's top at 0, below the lower lid's edge at 1 (:data:`LID_CLOSE_DEG`).
- ``lower_lid_l`` / ``lower_lid_r``: the same below the eye, rising a little as the eye closes
  (real lower lids do), so a closed eye is lid over lid.
"""

from __future__ import annotations

import numpy as np

from runtime.package.records import Organ, RigidMotion, RigidStep
from runtime.pose import EYE_RANGES

__all__ = ["EYE_RADIUS", "LID_CLOSE_DEG", "PROTRUSION", "eye_centres", "eye_organs"]

#: Eyeball radius (an adult's is 12 mm) and how far its front stands out of the skin (mm).
EYE_RADIUS = 12.0
PROTRUSION = 3.0
#: Angles from the eyeball's front axis (degrees): the pupil's and the iris's edges.
PUPIL_DEG, IRIS_DEG = 11.0, 26.0
#: The lids' edges, as elevations about the eyeball's left-right axis (degrees, + up) with the
#: eye open, and how far blink = 1 turns the upper lid down and the lower lid up.
UPPER_EDGE_DEG, LOWER_EDGE_DEG = 24.0, -21.0
LID_CLOSE_DEG, LOWER_RISE_DEG = 40.0, 7.0
#: Gaps between the eyeball and the lids (mm): the upper lid closes over the lower one.
UPPER_GAP, LOWER_GAP = 0.6, 0.35

_SCLERA = (0.93, 0.91, 0.88)
_IRIS = (0.30, 0.20, 0.12)
_PUPIL = (0.03, 0.03, 0.03)
_LID = (0.85, 0.64, 0.54)
_LASH = (0.10, 0.07, 0.06)


def eye_centres(package, anatomy):
    """The eyeballs' centres in the package's head frame, left (+x) then right (mm).

    Each sits on the painted eye's centre (the anatomy's ``eye_x``, ``eye_y`` in the scaled
    frame), :data:`EYE_RADIUS` minus :data:`PROTRUSION` behind the skin's front there.

    Returns
    -------
    (2, 3) float64
    """
    from conformation.phantom.sdf import layout

    L = layout(anatomy)
    mean = np.asarray(package.mean, dtype=np.float64)
    centres = []
    for side in (1, -1):
        x, y = side * L["eye_x"] * L["sx"], L["eye_y"] * L["sy"]
        near = np.hypot(mean[:, 0] - x, mean[:, 1] - y) < 2.5
        front = mean[near & (mean[:, 2] > 0.0), 2]
        if len(front) == 0:
            raise ValueError(f"phantom: no skin in front of the eye at x={x:.1f}, y={y:.1f} mm")
        centres.append((x, y, float(front.max()) + PROTRUSION - EYE_RADIUS))
    return np.array(centres)


def _grid(points, rows, cols):
    """Faces of a (rows, cols) grid of points, wound counter-clockwise seen from outside.

    ``points`` (rows * cols, 3) lie on a sphere about the origin; each quad's two triangles are
    flipped when their normal points inward.
    """
    index = np.arange(rows * cols).reshape(rows, cols)
    a, b = index[:-1, :-1].ravel(), index[:-1, 1:].ravel()
    c, d = index[1:, 1:].ravel(), index[1:, :-1].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    tri = points[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inward = np.einsum("fc,fc->f", normal, tri.mean(axis=1)) < 0
    faces[inward] = faces[inward][:, ::-1]
    area = np.linalg.norm(normal, axis=1)
    return faces[area > 1e-12].astype(np.int32)


def _strip(width, pieces):
    """A (1, width, 3) uint8 strip: ``pieces`` [(end fraction, colour), ...] left to right."""
    u = (np.arange(width) + 0.5) / width
    out = np.zeros((1, width, 3))
    start = 0.0
    for end, colour in pieces:
        out[0, (u >= start) & (u < end)] = colour
        start = end
    return np.round(out * 255).astype(np.uint8)


def eyeball_mesh(radius=EYE_RADIUS, rings=24, segments=32):
    """A sphere about the origin in rings about +z, and u = angle from +z / 180 degrees.

    Returns
    -------
    vertices (V, 3) float64 mm, faces (F, 3) int32, uv (V, 2) float64
    """
    theta = np.linspace(0.0, np.pi, rings + 1)
    psi = np.linspace(0.0, 2 * np.pi, segments + 1)
    t, p = np.meshgrid(theta, psi, indexing="ij")
    points = radius * np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    uv = np.stack([t.ravel() / np.pi, np.full(t.size, 0.5)], 1)
    return points, _grid(points, rings + 1, segments + 1), uv


def lid_mesh(radius, edge_deg, span_deg, half_width_deg=62.0, rows=12, cols=24):
    """A spherical shell about the origin between elevations ``edge`` and ``edge + span``.

    A point at elevation b (about +x, + up) and azimuth g is ``r (sin g, cos g sin b,
    cos g cos b)``; u runs from the edge (0) to the far side (1).

    Returns
    -------
    vertices (V, 3) float64 mm, faces (F, 3) int32, uv (V, 2) float64
    """
    b = np.radians(np.linspace(edge_deg, edge_deg + span_deg, rows + 1))
    g = np.radians(np.linspace(-half_width_deg, half_width_deg, cols + 1))
    bb, gg = np.meshgrid(b, g, indexing="ij")
    points = radius * np.stack([np.sin(gg), np.cos(gg) * np.sin(bb), np.cos(gg) * np.cos(bb)], -1).reshape(-1, 3)
    uv = np.stack([np.repeat(np.linspace(0.0, 1.0, rows + 1), cols + 1), np.full(points.shape[0], 0.5)], 1)
    return points, _grid(points, rows + 1, cols + 1), uv


def _organ(name, vertices, faces, uv, texture, centre, steps):
    return Organ(name=name, vertices=(vertices + centre).astype(np.float32), faces=faces,
                 motion=RigidMotion(pivot=np.asarray(centre, dtype=np.float64), steps=steps),
                 uv=uv.astype(np.float32), texture=texture)


def eye_organs(package, anatomy):
    """Eyeballs and lids for a phantom package (module docstring), left then right.

    Parameters
    ----------
    package : runtime.package.ConformationPackage, the phantom's (its mean face places them)
    anatomy : dict, the phantom's (``Phantom.anatomy``)

    Returns
    -------
    list of runtime.package.Organ
    """
    x_axis, y_axis = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    eyeball = eyeball_mesh()
    eye_texture = _strip(128, [(PUPIL_DEG / 180, _PUPIL), (IRIS_DEG / 180, _IRIS), (1.01, _SCLERA)])
    upper = lid_mesh(EYE_RADIUS + UPPER_GAP, UPPER_EDGE_DEG, 125.0)
    # The lash line: the first 5 degrees of the upper lid's 125.
    upper_texture = _strip(125, [(5 / 125, _LASH), (1.01, _LID)])
    lower = lid_mesh(EYE_RADIUS + LOWER_GAP, LOWER_EDGE_DEG, -50.0)
    lower_texture = _strip(50, [(1.01, _LID)])
    gaze = [RigidStep(parameter="gaze_pitch", axis=x_axis, degrees_per_sd=1.0, range=EYE_RANGES["gaze_pitch"]),
            RigidStep(parameter="gaze_yaw", axis=y_axis, degrees_per_sd=1.0, range=EYE_RANGES["gaze_yaw"])]
    organs = []
    for side, centre in zip("lr", eye_centres(package, anatomy)):
        organs.append(_organ(f"eye_{side}", *eyeball, eye_texture, centre, list(gaze)))
        # A positive turn about +x takes the front toward -y: the upper lid closes down.
        organs.append(_organ(f"upper_lid_{side}", *upper, upper_texture, centre,
                             [RigidStep(parameter="blink", axis=x_axis, degrees_per_sd=LID_CLOSE_DEG,
                                        range=EYE_RANGES["blink"])]))
        organs.append(_organ(f"lower_lid_{side}", *lower, lower_texture, centre,
                             [RigidStep(parameter="blink", axis=x_axis, degrees_per_sd=-LOWER_RISE_DEG,
                                        range=EYE_RANGES["blink"])]))
    return organs
