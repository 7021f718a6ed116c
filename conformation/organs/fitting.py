"""The generic organs placed in a speaker: from the dentition frame into the face's head frame.

The placement is a similarity (no shear) fixed by the face's landmarks at the occlusion pose
(the neutral frame's alpha, where the teeth meet):

- scale: the mouth's width (cheilion to cheilion) over the generic's 50 mm, within [0.8, 1.25];
- the occlusal plane turned up toward the back by ``TILT_DEG`` about the left-right axis;
- the upper incisal edges' midpoint at the stomion (``stomion_upper`` / ``stomion_lower`` when
  the package has them, else the mouth corners' height on the line between the labrales);
- crown height: each arch's crowns are made shorter (``VERTICAL_RANGE``) where the mouth's
  inside (:func:`mouth_interior`, measured before a face's own mouth inside is removed) leaves
  less room above or below the stomion than they reach;
- depth: the upper central incisors' labial face where a person's is behind the upper lip
  (:func:`incisor_depth`: behind the inner lip's midpoint FDP 2.2, kept near what labrale
  superius and subnasale give, each by a mean adult soft-tissue thickness); then the arches are moved along z until the smallest clearance of the teeth behind
  the lips over the sweep of alpha (:mod:`conformation.organs.clearance`) is ``margin``, but never
  more than a few mm behind that depth (``conformation.organs.build.MAX_PUSH_MM``). The
  clearance is linear in a shift along z for the fixed upper teeth, nearly so for the lower ones
  (they turn with the jaw), so two or three rounds settle it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from runtime.errors import InputError

__all__ = ["GENERIC_MOUTH_WIDTH", "INCISOR_BEHIND_MM", "TILT_DEG", "Mouth", "OrganFitError", "Placement", "incisor_depth",
           "labial_z", "mouth_interior", "mouth_of"]

#: The mouth width the generic dentition is made for (mm, cheilion to cheilion).
GENERIC_MOUTH_WIDTH = 50.0
#: Occlusal plane against the head frame's horizontal (degrees, the back higher).
TILT_DEG = 8.0
SCALE_RANGE = (0.8, 1.25)
#: Bounds of the crowns' height factor: the crowns are made shorter (never taller) where the
#: mouth's inside is lower than they are (the phantom's small cavity).
VERTICAL_RANGE = (0.6, 1.0)
#: How far the upper central incisors' labial face lies behind each landmark along the face's
#: forward axis (mm; adult means: the inner lip's front rests on the crown a few mm in front of
#: it; the upper lip is 12-14 mm thick at its vermilion, 13-15 mm at subnasale over the crown).
INCISOR_BEHIND_MM = {"fdp:2.2": 6.5, "labrale_superius": 13.0, "subnasale": 14.0}
#: How far the FDP 2.2 estimate may fall outside the range of the other two (mm).
INCISOR_AGREE_MM = 3.0
#: Half-width of the midline band the labial face is measured in (mm), as the teeth check does.
MIDLINE_MM = 4.0


class OrganFitError(InputError):
    """The organs cannot be placed in this speaker (missing landmarks, a mouth too odd)."""


@dataclass
class Mouth:
    """The mouth at the occlusion pose: stomion (3,), corners (3,) each, width (mm)."""

    stomion: np.ndarray
    left: np.ndarray
    right: np.ndarray
    width: float


def mouth_of(vertices, landmarks, *, where="package"):
    """The mouth's landmarks on a face.

    Parameters
    ----------
    vertices : (V, 3) float array, the face at the occlusion pose, mm
    landmarks : dict, name -> vertex index (needs cheilion_l, cheilion_r and either
        stomion_upper and stomion_lower or labrale_superius and labrale_inferius)
    where : str, named in errors

    Returns
    -------
    Mouth
    """
    v = np.asarray(vertices, dtype=np.float64)
    missing = [n for n in ("cheilion_l", "cheilion_r") if n not in landmarks]
    if missing:
        raise OrganFitError(f"{where}: landmarks: expected cheilion_l and cheilion_r to place the teeth, "
                            f"found no {', '.join(missing)}")
    left, right = v[landmarks["cheilion_l"]], v[landmarks["cheilion_r"]]
    if "stomion_upper" in landmarks and "stomion_lower" in landmarks:
        stomion = 0.5 * (v[landmarks["stomion_upper"]] + v[landmarks["stomion_lower"]])
    elif "labrale_superius" in landmarks and "labrale_inferius" in landmarks:
        up, down = v[landmarks["labrale_superius"]], v[landmarks["labrale_inferius"]]
        y = 0.5 * (left[1] + right[1])
        t = np.clip((up[1] - y) / max(up[1] - down[1], 1e-9), 0.0, 1.0)
        stomion = up + t * (down - up)
        stomion[1] = y
    else:
        raise OrganFitError(f"{where}: landmarks: expected stomion_upper and stomion_lower, or labrale_superius "
                            f"and labrale_inferius, to place the teeth; found {sorted(landmarks)[:12]}")
    width = float(np.linalg.norm(left - right))
    if not 20.0 <= width <= 90.0:
        raise OrganFitError(f"{where}: landmarks: expected a mouth 20 to 90 mm wide (cheilion to cheilion), "
                            f"found {width:.1f} mm")
    return Mouth(stomion=stomion, left=left, right=right, width=width)


@dataclass
class Placement:
    """Dentition frame -> head frame: ``x_head = origin + scale * R_tilt diag(1, v, 1) x``.

    R_tilt turns about x; v is the arch's crown-height factor (``vertical``, per arch).

    Attributes
    ----------
    origin : (3,) float64, where the upper incisal edges' midpoint goes, mm
    scale : float
    tilt_deg : float
    """

    origin: np.ndarray
    scale: float
    tilt_deg: float = TILT_DEG
    vertical: dict = field(default_factory=lambda: {"upper": 1.0, "lower": 1.0})

    def matrix(self, jaw="upper"):
        """(4, 4) float64 of the upper or the lower arch (they differ only in crown height)."""
        t = np.deg2rad(self.tilt_deg)
        c, s = np.cos(t), np.sin(t)
        out = np.eye(4)
        out[:3, :3] = self.scale * np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]) @ np.diag(
            [1.0, self.vertical[jaw], 1.0])
        out[:3, 3] = self.origin
        return out

    def shifted(self, dz):
        """The placement moved ``dz`` mm along z."""
        return replace(self, origin=self.origin + [0.0, 0.0, float(dz)])

    @classmethod
    def of(cls, mouth, *, depth=9.0):
        """The first guess: the edges at the stomion, ``depth`` mm behind it."""
        scale = float(np.clip(mouth.width / GENERIC_MOUTH_WIDTH, *SCALE_RANGE))
        origin = np.array([mouth.stomion[0], mouth.stomion[1], mouth.stomion[2] - depth])
        return cls(origin=origin, scale=scale)

    def to_dict(self):
        """JSON-ready: origin (mm), scale, tilt (degrees), crown-height factors."""
        return {"origin_mm": [float(v) for v in self.origin], "scale": float(self.scale),
                "tilt_deg": float(self.tilt_deg),
                "vertical_scale": {k: float(v) for k, v in self.vertical.items()}}


def mouth_interior(vertices, faces, mouth, *, above=3.0):
    """The mouth's air behind the lips at the midline, as the occlusion pose's face has it.

    The line along z a little above the stomion (through the upper lip) enters the lip at its
    front and leaves it at the lip's inner surface; behind that is the mouth's inside. From a
    point 3 mm behind the inner surface, rays up and down meet the roof and the floor of the
    mouth (for a scanned head, its mouth bag; for the phantom, its carved cavity).

    Returns
    -------
    dict with ``inner_z`` (mm, the lip's inner surface on that line), ``up_mm``, ``down_mm``
    (air above and below that point; None when the ray leaves the head without meeting it), or
    None when the face has no inside behind its lips (a closed mouth without a cavity)
    """
    from conformation.organs.clearance import line_crossings, ray_distance

    x, y = float(mouth.stomion[0]), float(mouth.stomion[1]) + above
    z, facing = line_crossings(vertices, faces, x, y)
    # The lips are at most half a mouth's width thick: an inner surface further back is the
    # back of the head's, seen from inside.
    inner = [zi for zi, f in zip(z, facing)
             if f < 0 and mouth.stomion[2] - 0.5 * mouth.width < zi < mouth.stomion[2] + 2.0]
    if not inner:
        return None
    inner_z = float(inner[0])
    point = np.array([x, float(mouth.stomion[1]), inner_z - 3.0])
    up, down = (ray_distance(vertices, faces, point, [0.0, s, 0.0]) for s in (1.0, -1.0))
    return {"inner_z": inner_z, "up_mm": float(up) if np.isfinite(up) else None,
            "down_mm": float(down) if np.isfinite(down) else None}


def incisor_depth(vertices, landmarks, fdp):
    """Where the upper central incisors' labial face goes along z (module docstring).

    The inner lip's midpoint FDP 2.2 rests on the crown a few mm in front of it: its estimate
    decides, kept within ``INCISOR_AGREE_MM`` of the range the lip's outer landmarks give (a
    mis-picked point cannot carry the teeth away); without it, the median of those. (The lip's
    inner surface above the stomion, :func:`mouth_interior`, is no guide: a scanned head's is its
    closed mouth's, not the built speaker's at occlusion.)

    Parameters
    ----------
    vertices : (V, 3) float array, the face at occlusion, mm
    landmarks, fdp : dict, name -> vertex index

    Returns
    -------
    dict with ``labial_z_mm`` and ``estimates_mm`` (landmark -> its estimate), or None when the
    face has none of the landmarks
    """
    v = np.asarray(vertices, dtype=np.float64)
    found = {}
    for key, behind in INCISOR_BEHIND_MM.items():
        kind, _, name = key.rpartition(":")
        table = fdp if kind == "fdp" else landmarks
        if name in table:
            found[key] = float(v[table[name], 2] - behind)
    if not found:
        return None
    outer = [z for key, z in found.items() if not key.startswith("fdp:")]
    if "fdp:2.2" in found:
        z = found["fdp:2.2"]
        if outer:
            z = float(np.clip(z, min(outer) - INCISOR_AGREE_MM, max(outer) + INCISOR_AGREE_MM))
    else:
        z = float(np.median(outer))
    return {"labial_z_mm": z, "estimates_mm": found}


def labial_z(teeth, placement):
    """z of the most anterior point of the upper crowns within ``MIDLINE_MM`` of the midline (mm),
    the arch placed by ``placement`` (teeth: a Mesh in the dentition frame)."""
    v = teeth.transformed(placement.matrix("upper")).vertices
    near = v[np.abs(v[:, 0] - placement.origin[0]) < MIDLINE_MM]
    return float(near[:, 2].max())
