"""The rig's neutral head placed on the speaker: the project's registration
(:func:`conformation.registration.register`: the similarity of the shared landmarks), refined on
the speaker's still fleshpoints, then each rig vertex's closest place on the speaker's mean face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from conformation.matching.matcher import similarity_from_pairs
from conformation.registration import RegistrationError, locate, place, register
from runtime.errors import InputError

__all__ = ["CalibrationInputError", "Placement", "place_rig"]

# Fewer shared landmarks than this cannot fix a similarity robustly (3 fix it exactly).
MIN_SHARED_LANDMARKS = 4


class CalibrationInputError(InputError):
    """A rig, its landmarks or a performance that cannot calibrate a package."""


@dataclass
class Placement:
    """Where the rig sits on the speaker.

    Attributes
    ----------
    scale : float, rotation : (3, 3), translation : (3,): ``x_speaker = scale R x_rig + t``
        (rig in millimetres)
    triangles : (Vr,) int64, barycentric : (Vr, 3): each rig vertex's closest place on the
        speaker's mean face (mapped into the speaker's frame)
    distances : (Vr,) float64, millimetres from it
    landmark_rms_mm : float, the shared landmarks' residual after the landmark similarity
    shared : list of str, the landmark names used
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    triangles: np.ndarray
    barycentric: np.ndarray
    distances: np.ndarray
    landmark_rms_mm: float
    shared: list

    def to_speaker(self, points):
        """Rig points (..., 3) mm -> the speaker's frame."""
        return self.scale * np.asarray(points) @ self.rotation.T + self.translation

    def to_rig(self, points, *, displacement=False):
        """Speaker points (or displacements) (..., 3) -> the rig's frame, mm."""
        p = np.asarray(points) if displacement else np.asarray(points) - self.translation
        return p @ self.rotation / self.scale


def still_points(package, still_mm):
    """The speaker's points that expression does not move (M, 3) mm: skull markers, still fleshpoints."""
    markers = package.markers
    if markers is None:
        return np.zeros((0, 3))
    travel = np.linalg.norm(np.asarray(markers.columns), axis=2).max(axis=0) if len(markers.columns) else None
    points = [np.asarray(markers.mean)[travel < still_mm]] if travel is not None else []
    points.append(np.asarray(list(markers.skull.values()), dtype=np.float64).reshape(-1, 3))
    return np.concatenate(points)


def place_rig(rig_vertices, rig_faces, rig_landmarks, package, *, refine=200, still_mm=2.0, where="landmarks"):
    """Place the rig's neutral head (``rig_vertices`` (Vr, 3), mm) on ``package``'s mean face.

    Parameters
    ----------
    rig_landmarks : dict, name -> rig vertex index
    package : runtime.package.ConformationPackage, with landmarks (name -> vertex index)
    refine : int, the most closest-point rounds refining the landmark similarity
    still_mm : float, a fleshpoint no parameter moves further per SD counts as still
    where : str, the landmark file (for messages)

    Raises
    ------
    CalibrationInputError
        Fewer than four landmark names shared with the package.
    """
    shared = [n for n in rig_landmarks if n in package.landmarks]
    if len(shared) < MIN_SHARED_LANDMARKS:
        raise CalibrationInputError(
            f"{where}: landmarks: expected at least {MIN_SHARED_LANDMARKS} names the speaker "
            f"'{package.speaker}' has too ({', '.join(sorted(package.landmarks)[:6])} ...), found {len(shared)}"
            + (f" ({', '.join(shared)})" if shared else ""))
    rig = np.asarray(rig_vertices, dtype=np.float64)
    mean = np.asarray(package.mean, dtype=np.float64)
    faces = np.asarray(package.faces)
    try:
        registration = register((rig, np.asarray(rig_faces)), (mean, faces), (rig_landmarks, package.landmarks),
                                where=where)
    except RegistrationError as error:
        raise CalibrationInputError(str(error)) from None
    m = registration.similarity
    residual = np.array(list(registration.landmark_errors.values()))
    # Landmarks on two different heads disagree by millimetres (a tragion, the top of the head).
    # The speaker's still points (its skull markers, and fleshpoints no parameter moves by
    # more than still_mm) are measured skin that does not change with expression: closest-point
    # rounds fit the rig's surface to them.
    still = still_points(package, still_mm)
    rig_faces = np.asarray(rig_faces)
    if len(still) >= MIN_SHARED_LANDMARKS:
        # Point-to-point rounds slide slowly along the surface: run them until the points stop
        # moving (1 micrometre), at most ``refine`` times.
        for _ in range(refine):
            inverse = np.linalg.inv(m)
            local = still @ inverse[:3, :3].T + inverse[:3, 3]
            tri, bary, dist = locate(rig, rig_faces, local)
            keep = dist <= max(3.0 * np.median(dist), 1.0)
            before = m
            m = similarity_from_pairs(place(rig, rig_faces, tri[keep], bary[keep]), still[keep])
            if np.abs(local @ (m - before)[:3, :3].T + (m - before)[:3, 3]).max() < 1e-3:
                break
    scale = float(np.cbrt(np.linalg.det(m[:3, :3])))
    rotation = m[:3, :3] / scale
    translation = m[:3, 3].copy()
    tri, bary, dist = locate(mean, faces, rig @ m[:3, :3].T + translation)
    return Placement(scale, rotation, translation, tri, bary, dist, float(np.sqrt((residual ** 2).mean())), shared)
