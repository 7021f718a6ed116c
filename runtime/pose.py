"""The head pose: its six channels, their ranges, the split from a track, the centre it turns
about, and the rigid matrices the renderer, the player, the CLI and glTF export use.

A track or stream may carry the head-pose channels of :data:`HEAD_CHANNELS` beside its
articulation parameters: ``head_pitch``, ``head_yaw``, ``head_roll`` in degrees (positive: head
down, turned toward the subject's left, tilted toward the subject's right, as MPEG-4's FAPs
48-50) and ``head_x``, ``head_y``, ``head_z`` in millimetres (the package's axes). They move the
whole head rigidly about :func:`head_pose_centre`, by :func:`pose_matrix`.

Beside them, the eye channels of :data:`EYE_CHANNELS`: ``blink`` (0 open .. 1 closed, both
upper lids), ``gaze_yaw`` and ``gaze_pitch`` (degrees, both eyeballs; positive yaw: the eyes turn
toward the subject's left, as ``head_yaw``; positive pitch: they look down, as ``head_pitch``).
They move a speaker's eye organs (rigid organs whose motion steps name these channels, see
:func:`runtime.organs.rigid_transform`); :func:`eye_channels` says which a package
follows, and a speaker without eyes ignores them with one note, as for a parameter it lacks.

Every reader (tracks, ``.fap`` streams, the live stream), the player, the renderer, the CLI and
glTF export go through this module, so a head-pose value means the same motion everywhere.

Only the standard library and numpy are used here (the runtime's layering rule).
"""

from __future__ import annotations

import math

import numpy as np

from runtime.camera import articulation_bounds
from runtime.errors import InputError
from runtime.tracks.timeline import Track, clamp_values

__all__ = [
    "EYE_CHANNELS",
    "EYE_RANGES",
    "EYE_UNITS",
    "HEAD_CHANNELS",
    "HEAD_RANGES",
    "HEAD_UNITS",
    "PoseError",
    "apply_pose",
    "bounds_centre",
    "check_eyes",
    "check_pose",
    "clamp_head_pose",
    "clamp_eyes",
    "eye_channels",
    "eye_samples",
    "eye_values",
    "head_pose_centre",
    "head_pose_channels",
    "head_pose_matrices",
    "pose_matrix",
    "pose_quaternions",
    "split_head_pose",
    "split_eye_values",
    "split_head_values",
]

#: Optional head-pose channels of a track: rotations in degrees, translations in millimetres.
HEAD_CHANNELS = ("head_pitch", "head_yaw", "head_roll", "head_x", "head_y", "head_z")
HEAD_UNITS = {"head_pitch": "deg", "head_yaw": "deg", "head_roll": "deg", "head_x": "mm", "head_y": "mm",
              "head_z": "mm"}
#: Bounds of the head-pose channels: any angle is one within a turn; a head moved more than a
#: metre has left the picture (degrees, millimetres).
HEAD_RANGES = {"head_pitch": (-180.0, 180.0), "head_yaw": (-180.0, 180.0), "head_roll": (-180.0, 180.0),
               "head_x": (-1000.0, 1000.0), "head_y": (-1000.0, 1000.0), "head_z": (-1000.0, 1000.0)}

#: Optional eye channels of a track (module docstring): the lids' closure (0 open .. 1 closed)
#: and the eyeballs' turn in degrees.
EYE_CHANNELS = ("blink", "gaze_yaw", "gaze_pitch")
EYE_UNITS = {"blink": "", "gaze_yaw": "deg", "gaze_pitch": "deg"}
#: Bounds of the eye channels: a lid is open or closed; eyes turn at most about 50 degrees in
#: their orbits (the oculomotor range), so a value beyond is clamped there.
EYE_RANGES = {"blink": (0.0, 1.0), "gaze_yaw": (-50.0, 50.0), "gaze_pitch": (-50.0, 50.0)}

_HEAD_LO = np.array([HEAD_RANGES[name][0] for name in HEAD_CHANNELS])
_HEAD_HI = np.array([HEAD_RANGES[name][1] for name in HEAD_CHANNELS])


def clamp_head_pose(pose):
    """Head-pose values clamped to :data:`HEAD_RANGES`.

    Parameters
    ----------
    pose : (6,) float array, in :data:`HEAD_CHANNELS` order (degrees, millimetres)

    Returns
    -------
    clamped : (6,) float64 array
    outside : (6,) bool array, which values were out of range
    """
    return clamp_values(pose, _HEAD_LO, _HEAD_HI)


def eye_channels(package):
    """The eye channels a package's organs follow, in :data:`EYE_CHANNELS` order.

    Parameters
    ----------
    package : ConformationPackage (or anything with ``organs`` whose rigid motions have
        ``steps`` naming a ``parameter``)

    Returns
    -------
    tuple of str, empty for a speaker without eyes
    """
    named = {getattr(step, "parameter", None) for organ in getattr(package, "organs", ()) or ()
             for step in getattr(organ.motion, "steps", ()) or ()}
    return tuple(name for name in EYE_CHANNELS if name in named)


def eye_values(track):
    """A track's eye channels, ``{name: (N,) float64}`` for those present (empty when none)."""
    return {name: np.asarray(track.column(name), dtype=np.float64) for name in EYE_CHANNELS
            if name in track.parameters}


def eye_samples(track):
    """Per sample, the eye channels as the renderer takes them (``eyes=``): a list of N dicts,
    or of N Nones when the track has no eye channel."""
    columns = eye_values(track)
    if not columns:
        return [None] * track.n_samples
    return [{name: float(column[i]) for name, column in columns.items()} for i in range(track.n_samples)]


def clamp_eyes(eyes):
    """Eye-channel values clamped to :data:`EYE_RANGES`.

    Parameters
    ----------
    eyes : dict, ``{eye channel: value}``

    Returns
    -------
    clamped : dict
    moved : list of str, ``"name=value to clamped"`` for each value that moved
    """
    clamped, moved = {}, []
    for name, value in eyes.items():
        lo, hi = EYE_RANGES[name]
        clamped[name] = min(max(float(value), lo), hi)
        if clamped[name] != value:
            moved.append(f"{name}={value:g} to {clamped[name]:g}")
    return clamped, moved


def split_head_values(values):
    """Separate the head-pose channels of one sample from its articulation parameters.

    Parameters
    ----------
    values : dict
        ``{name: value}``, articulation parameters and head-pose channels.

    Returns
    -------
    articulation : dict
        The names that are not head-pose channels.
    head : dict
        The head-pose channels present (empty when none).
    """
    head = {k: v for k, v in values.items() if k in HEAD_CHANNELS}
    if not head:
        return values, head
    return {k: v for k, v in values.items() if k not in HEAD_CHANNELS}, head


def split_eye_values(values):
    """Separate the eye channels of one sample: ``(the rest, {eye channel: value})``."""
    eyes = {k: v for k, v in values.items() if k in EYE_CHANNELS}
    if not eyes:
        return values, eyes
    return {k: v for k, v in values.items() if k not in EYE_CHANNELS}, eyes


def split_head_pose(track):
    """Separate the head-pose channels from the articulation parameters.

    Parameters
    ----------
    track : Track

    Returns
    -------
    articulation : Track
        The columns that are neither head-pose nor eye channels, in their order (the eye
        channels come out by :func:`eye_values`).
    pose : (N, 6) float64 array or None
        ``head_pitch, head_yaw, head_roll`` (degrees) and ``head_x, head_y, head_z`` (mm) per
        sample, 0 for the channels the track lacks; None when it has none of them.
    """
    keep = [k for k, name in enumerate(track.parameters) if name not in HEAD_CHANNELS + EYE_CHANNELS]
    articulation = Track(track.times, track.values[:, keep], tuple(track.parameters[k] for k in keep))
    if not any(name in HEAD_CHANNELS for name in track.parameters):
        return articulation, None
    pose = np.zeros((track.n_samples, len(HEAD_CHANNELS)))
    for j, name in enumerate(HEAD_CHANNELS):
        if name in track.parameters:
            pose[:, j] = track.column(name)
    return articulation, pose


def head_pose_centre(package):
    """The point the head pose turns about: the centre of the package's articulation bounds.

    The renderer poses the head about it (``Renderer.pose_centre``) and glTF export places its
    head node there, so head-pose channels mean the same motion wherever they play.

    Returns
    -------
    (3,) float64, mm
    """
    return bounds_centre(articulation_bounds(package.mean, package.basis))


def bounds_centre(bounds):
    """The centre of ``(lo, hi)`` bounds: (3,) float64, mm (the renderer's ``pose_centre``)."""
    lo, hi = bounds
    return 0.5 * (np.asarray(lo, dtype=np.float64) + np.asarray(hi, dtype=np.float64))


def head_pose_matrices(pose, centre):
    """The renderer's head poses of head-pose channel values.

    Parameters
    ----------
    pose : (N, 6) float array
        :data:`HEAD_CHANNELS` per sample (:func:`split_head_pose`).
    centre : (3,) float array, mm
        :func:`head_pose_centre`.

    Returns
    -------
    (N, 4, 4) float64
        :func:`pose_matrix` of each row.
    """
    return np.stack([pose_matrix(*row, centre=centre) for row in np.asarray(pose, dtype=np.float64)])


def head_pose_channels(rotations, translations, centre):
    """Head-pose channel values of rigid motions ``p -> R p + t`` of the package.

    The inverse of the head pose: with ``R = Rz(roll) Ry(yaw) Rx(pitch)`` turning about
    ``centre`` and then moving by ``(head_x, head_y, head_z)``, ``R p + t = R (p - c) + c + d``
    gives ``d = t + R c - c``.

    Parameters
    ----------
    rotations : (N, 3, 3) float array
        Proper rotations.
    translations : (N, 3) float array, mm
    centre : (3,) float array, mm
        :func:`head_pose_centre` of the package the channels will play on.

    Returns
    -------
    (N, 6) float64
        ``head_pitch, head_yaw, head_roll`` (degrees, yaw in [-90, 90]) and ``head_x, head_y,
        head_z`` (mm), the columns of :data:`HEAD_CHANNELS`.
    """
    r = np.asarray(rotations, dtype=np.float64)
    t = np.asarray(translations, dtype=np.float64)
    c = np.asarray(centre, dtype=np.float64)
    # R = Rz Ry Rx: R[2, 0] = -sin(yaw), R[2, 1:] = cos(yaw) (sin, cos)(pitch),
    # R[:2, 0] = cos(yaw) (cos, sin)(roll).
    yaw = np.arcsin(np.clip(-r[:, 2, 0], -1.0, 1.0))
    pitch = np.arctan2(r[:, 2, 1], r[:, 2, 2])
    roll = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    offset = t + r @ c - c
    return np.concatenate([np.degrees(np.stack([pitch, yaw, roll], axis=1)), offset], axis=1)


class PoseError(InputError):
    """A head pose that is not a finite (4, 4) rigid transform."""


def pose_matrix(pitch_deg=0.0, yaw_deg=0.0, roll_deg=0.0, x_mm=0.0, y_mm=0.0, z_mm=0.0, *, centre=(0.0, 0.0, 0.0)):
    """The head pose as a rigid (4, 4) model matrix: rotation about a centre, then translation.

    Axes are the package's (millimetres, y up, the face looks toward +z, x toward the
    subject's left); angles are right-handed about them:

    - pitch about x: positive = chin down (a nod), the face turns toward -y;
    - yaw about y: positive = the head turns to its left, the face toward +x;
    - roll about z: positive = the head tilts toward its right shoulder (its left ear, +x,
      goes up).

    ``R = Rz(roll) @ Ry(yaw) @ Rx(pitch)`` (pitch applied first) about ``centre``, then the
    translation ``(x, y, z)``: ``p' = R (p - centre) + centre + t``.

    Parameters
    ----------
    pitch_deg, yaw_deg, roll_deg : float
        Degrees.
    x_mm, y_mm, z_mm : float
        Translation, mm.
    centre : (3,) float
        Centre of rotation, mm; the renderer poses about its articulation bounds' centre
        (``Renderer.pose_centre``).

    Returns
    -------
    (4, 4) float64 array
        Column-vector convention: ``[p', 1] = pose @ [p, 1]``.
    """
    values = np.array([pitch_deg, yaw_deg, roll_deg, x_mm, y_mm, z_mm], dtype=np.float64)
    centre = np.asarray(centre, dtype=np.float64)
    if not np.all(np.isfinite(values)) or centre.shape != (3,) or not np.all(np.isfinite(centre)):
        raise PoseError(f"pose_matrix needs finite angles, offsets and a (3,) centre, got {values} and {centre}")
    (cp, sp), (cy, sy), (cr, sr) = ((math.cos(a), math.sin(a)) for a in np.radians(values[:3]))
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])  # +z toward -y: chin down
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])  # +z toward +x: to its left
    rz = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])  # +x toward +y: left ear up
    rot = rz @ ry @ rx
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = centre + values[3:] - rot @ centre
    return pose


def pose_quaternions(angles):
    """Unit quaternions (x, y, z, w) of ``R = Rz(roll) Ry(yaw) Rx(pitch)``.

    Parameters
    ----------
    angles : (N, 3) float array
        pitch, yaw, roll in degrees (about x, y, z; right-handed).

    Returns
    -------
    (N, 4) float64, glTF's component order; the first with ``w >= 0``, each next one of the sign
    nearest the one before it (so glTF's slerp between samples takes the short way).
    """
    half = np.radians(np.asarray(angles, dtype=np.float64)) / 2
    c, s = np.cos(half), np.sin(half)
    # q = qz * qy * qx (Hamilton product, the rotation applied right to left)
    w = c[:, 2] * c[:, 1] * c[:, 0] + s[:, 2] * s[:, 1] * s[:, 0]
    x = c[:, 2] * c[:, 1] * s[:, 0] - s[:, 2] * s[:, 1] * c[:, 0]
    y = c[:, 2] * s[:, 1] * c[:, 0] + s[:, 2] * c[:, 1] * s[:, 0]
    z = s[:, 2] * c[:, 1] * c[:, 0] - c[:, 2] * s[:, 1] * s[:, 0]
    q = np.stack([x, y, z, w], axis=1)
    if len(q) and q[0, 3] < 0:
        q[0] = -q[0]
    for i in range(1, len(q)):
        if q[i] @ q[i - 1] < 0:
            q[i] = -q[i]
    return q


def apply_pose(points, pose):
    """Points posed by a (4, 4) transform (normals: ``normals @ pose[:3, :3].T``).

    Parameters
    ----------
    points : (N, 3) float array, mm
    pose : (4, 4) float array

    Returns
    -------
    (N, 3) float64 array
        ``R p + t``.
    """
    pose = np.asarray(pose, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ pose[:3, :3].T + pose[:3, 3]


def check_pose(pose, *, name="head_pose", tolerance=1e-5):
    """A checked rigid transform: (4, 4), finite, orthonormal rotation with det +1, last row 0 0 0 1.

    Parameters
    ----------
    pose : (4, 4) array_like or None
    name : str
        For the error message.
    tolerance : float
        Largest deviation of ``R^T R`` from identity (float32 round trips pass).

    Returns
    -------
    (4, 4) float64 array or None
        None stays None (identity).

    Raises
    ------
    PoseError
    """
    if pose is None:
        return None
    matrix = np.asarray(pose, dtype=np.float64)
    if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
        raise PoseError(f"{name} must be a finite (4, 4) rigid transform, got shape {matrix.shape}")
    rot = matrix[:3, :3]
    error = float(np.abs(rot.T @ rot - np.eye(3)).max())
    if error > tolerance or np.linalg.det(rot) <= 0.0 or np.any(matrix[3] != (0.0, 0.0, 0.0, 1.0)):
        raise PoseError(f"{name} must be rigid (rotation with det +1, last row 0 0 0 1): found rotation "
                        f"error {error:.2g}, det {np.linalg.det(rot):.3g}, last row {matrix[3].tolist()}")
    return matrix


def check_eyes(eyes, *, name="eyes"):
    """Checked eye-channel values: ``{name: float}`` of :data:`EYE_CHANNELS`, finite, or None.

    Parameters
    ----------
    eyes : mapping of str to float, or None
    name : str
        For the error message.

    Returns
    -------
    dict or None
        An empty or absent mapping is None (the eyes at rest).

    Raises
    ------
    PoseError
        A name that is not an eye channel, or a value that is not a finite number.
    """
    if not eyes:
        return None
    out = {}
    for key, value in dict(eyes).items():
        if key not in EYE_CHANNELS:
            raise PoseError(f"{name}: unknown eye channel {key!r}: expected one of {', '.join(EYE_CHANNELS)}")
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                or not math.isfinite(value):
            raise PoseError(f"{name}: {key}: expected a finite number, found {value!r}")
        out[key] = float(value)
    return out
