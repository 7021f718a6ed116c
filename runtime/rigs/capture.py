"""Tracks and Live Link Face takes, both ways, through a package's calibration.

- A take is a track (:func:`capture_to_track`): each frame's 52 weights give alpha
  (:func:`runtime.rigs.solve.alpha_from_weights`), its head angles the head-pose channels.
- A track is a take (:func:`track_to_capture`): each frame's alpha gives the rig's weights
  (bounded least squares), its head-pose channels the head angles.

Head angles: the calibration places the rig's head on the speaker by a rotation ``R`` (rig to
speaker, ``calibration.fit['rotation']``); a track's head pose ``Q`` (``R = Rz(roll) Ry(yaw)
Rx(pitch)`` of :func:`runtime.camera.pose_matrix`, in the speaker's frame) is the rig's head at
``H = Q R``, and Live Link Face's HeadYaw, HeadPitch, HeadRoll (radians, about the rig's +y, +x,
+z) are H's angles in the same convention. Head translation has no Live Link Face curve.
"""

from __future__ import annotations

import numpy as np

from runtime.pose import pose_matrix
from runtime.rigs.livelink import LiveLinkCapture
from runtime.rigs.names import ARKIT, livelink_name
from runtime.rigs.output import BlendShapes, CalibrationMissing, arkit_columns
from runtime.rigs.solve import alpha_from_weights
from runtime.tracks.timeline import Track

__all__ = ["capture_to_track", "head_angles", "read_capture_track", "rig_rotation", "track_to_capture", "write_weights"]

_HEAD = ("head_pitch", "head_yaw", "head_roll")


def rig_rotation(calibration):
    """(3, 3) rotation from the rig's frame to the speaker's (identity when not recorded)."""
    rotation = (calibration.fit or {}).get("rotation") if calibration is not None else None
    return np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)


def _angles(m):
    """(pitch, yaw, roll) radians of R = Rz(roll) Ry(yaw) Rx(pitch)."""
    return (np.arctan2(m[2, 1], m[2, 2]), np.arcsin(np.clip(-m[2, 0], -1.0, 1.0)), np.arctan2(m[1, 0], m[0, 0]))


def head_angles(pose_degrees, rotation):
    """Live Link Face's (yaw, pitch, roll) radians (N, 3) of head-pose channels (N, 3) (pitch, yaw, roll degrees)."""
    out = []
    for pitch, yaw, roll in np.asarray(pose_degrees, dtype=np.float64):
        p, y, r = _angles(pose_matrix(pitch, yaw, roll, 0.0, 0.0, 0.0)[:3, :3] @ rotation)
        out.append((y, p, r))
    return np.array(out).reshape(-1, 3)


def track_to_capture(track, package, *, fps=None, where="package"):
    """A :class:`LiveLinkCapture` of a track on ``package`` (its calibration's ARKit weights).

    Parameters
    ----------
    track : Track on the package's parameters (:func:`runtime.tracks.map_to_package`), head
        channels optional
    fps : float, the take's timecode rate (default: the track's own sample rate, rounded)
    """
    shapes = BlendShapes(package, "arkit", where=where)
    names = tuple(package.parameter_names)
    alpha = np.stack([track.column(n) if n in track.parameters else np.zeros(track.n_samples) for n in names], axis=1)
    weights = shapes(alpha)
    head = np.zeros((track.n_samples, 3))
    if any(h in track.parameters for h in _HEAD):
        pose = np.stack([track.column(h) if h in track.parameters else np.zeros(track.n_samples) for h in _HEAD], axis=1)
        head = head_angles(pose, rig_rotation(package.calibration))
    if fps is None:
        step = np.median(np.diff(track.times)) if track.n_samples > 1 else 1 / 30
        fps = float(max(1, round(1.0 / step)))
    return LiveLinkCapture(times=np.asarray(track.times, dtype=np.float64), weights=weights, head=head,
                           eyes=np.zeros((track.n_samples, 6)), fps=fps)


def capture_to_track(capture, package, *, where="package"):
    """The track of a Live Link Face take on ``package``: alpha per frame, head-pose channels.

    Raises
    ------
    CalibrationMissing
        The package has no calibration against an ARKit rig.
    """
    calibration = package.calibration
    if calibration is None or calibration.scheme != "arkit":
        found = "none" if calibration is None else f"a {calibration.scheme} calibration"
        raise CalibrationMissing(f"{where}: calibration: expected a package calibrated against an ARKit rig "
                                 f"(talkinghead calibrate) to read a Live Link Face take, found {found}")
    columns = arkit_columns(calibration)
    weights = np.zeros((capture.n_frames, len(calibration.names)))
    for a, k in enumerate(columns):
        if k >= 0:
            weights[:, k] = capture.weights[:, a]
    alpha = alpha_from_weights(calibration, weights)
    rotation = rig_rotation(calibration)
    head = []
    for yaw, pitch, roll in capture.head:
        rig = pose_matrix(np.degrees(pitch), np.degrees(yaw), np.degrees(roll), 0.0, 0.0, 0.0)[:3, :3]
        head.append(np.degrees(_angles(rig @ rotation.T)))
    values = np.concatenate([alpha, np.array(head).reshape(-1, 3)], axis=1)
    return Track(np.asarray(capture.times, dtype=np.float64), values, tuple(package.parameter_names) + _HEAD)


def read_capture_track(path, package, *, fps=None):
    """A Live Link Face CSV read as a track on ``package`` (:func:`capture_to_track`).

    Raises
    ------
    runtime.rigs.livelink.LiveLinkFormatError, CalibrationMissing
    """
    from runtime.rigs.livelink import read_livelink_csv

    if package is None:
        raise CalibrationMissing(f"{path}: a Live Link Face take becomes a track through a package calibrated "
                                 "against an ARKit rig (talkinghead calibrate): give one")
    return capture_to_track(read_livelink_csv(path, fps=fps), package, where=str(path))


def write_weights(track, package, path, scheme, *, where="package"):
    """Write a track's frames as an avatar's weights, atomically.

    ``arkit``: Live Link Face's CSV (:func:`runtime.rigs.capture.track_to_capture`, head angles
    from the head-pose channels). ``oculus``, ``vrm``: ``time,<names...>`` CSV, one row per
    sample, weights in [0, 1].

    Parameters
    ----------
    track : Track on the package (:func:`runtime.tracks.map_to_package`)
    package : ConformationPackage with a calibration
    path : str or Path
    scheme : 'arkit', 'oculus' or 'vrm'

    Returns
    -------
    tuple of str, the weights' names
    """
    import csv
    import io

    from runtime.atomic import atomic_path
    from runtime.rigs.livelink import write_livelink_csv

    if scheme == "arkit":
        write_livelink_csv(track_to_capture(track, package, where=where), path)
        return tuple(livelink_name(n) for n in ARKIT)
    shapes = BlendShapes(package, scheme, where=where)
    alpha = np.stack([track.column(n) if n in track.parameters else np.zeros(track.n_samples)
                      for n in package.parameter_names], axis=1)
    weights = shapes(alpha)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(("time",) + shapes.names)
    for t, row in zip(np.asarray(track.times).tolist(), weights):
        writer.writerow([repr(t)] + [f"{v:.6f}" for v in row])
    with atomic_path(path, suffix=".tmp") as tmp:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            f.write(buf.getvalue())
    return shapes.names
