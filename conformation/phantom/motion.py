"""Ground-truth articulation of the phantom: six real motions with smooth skinning weights.

Each articulation is a displacement field over the neutral vertices, weighted by smooth
(smoothstep) falloffs so the surface never tears; the fields add. ``jaw_open`` is a true
rotation about the left-right condyle axis (linear blend skinning: a vertex of weight 1 moves
rigidly), so it is nonlinear in alpha; the other five are translations and a narrowing, linear
in alpha. Amplitudes are per SD so that +-3 SD stays plausible (jaw_open +3: about 14 mm of
vertical chin drop).

Frame: millimetres, y up, the face looks toward +z, x toward the subject's left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from conformation.phantom.sdf import layout

__all__ = ["MotionRig", "AMPLITUDES", "KEY_SD", "VISEMES", "make_rig", "smoothstep"]

#: Key poses of the visemes (alpha in the phantom's SD units).
VISEMES = {
    "a": [2.2, -0.4, 1.4, 0.3, 0.0, -0.3],
    "i": [0.5, -2.0, 0.6, 0.4, 0.2, 0.4],
    "u": [0.4, 2.4, -0.2, -0.2, 0.3, -0.6],
    "o": [1.3, 1.4, 0.8, 0.0, -0.2, -0.2],
    "m": [0.0, 0.2, -1.3, -0.5, 0.0, 0.0],
    "f": [0.4, -0.6, 0.5, 1.6, -0.8, 0.3],
}
#: SD of the random key poses per DOF (phantom SD units): one for every DOF, so a session's
#: trajectory, whitened and rescaled to it (:func:`conformation.phantom.session.phantom_trajectory`),
#: has the unit SD per DOF that the guided PCA's scores have.
KEY_SD = np.ones(6)

# Physical amplitude per SD of each articulation (degrees or millimetres per SD).
AMPLITUDES = {
    "jaw_open_deg": 3.0,      # rotation about the condyle axis, + chin down
    "lip_round_z": 2.3,       # protrusion at the lips, mm
    "lip_round_x": 0.075,     # relative narrowing of the mouth width per SD
    "lip_open_upper": 0.7,    # upper lip up, mm
    "lip_open_lower": 1.0,    # lower lip down, mm
    "lip_raise_y": 1.3,       # upper lip up, mm
    "lip_raise_z": 0.3,       # with a slight eversion, mm
    "jaw_advance_z": 1.6,     # jaw forward, mm
    "larynx_y": 3.0,          # throat up, mm
}


def smoothstep(edge0, edge1, x):
    """C1 step from 0 (x <= edge0) to 1 (x >= edge1), exactly 0 and 1 beyond the edges.

    ``edge1 < edge0`` gives the falling step. Exact zeros matter: they are what keeps the
    forehead and the back of the head perfectly still.
    """
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


@dataclass
class MotionRig:
    """Per-vertex skinning weights and the fixed geometry of the six motions.

    Attributes
    ----------
    neutral : (V, 3) float64, millimetres
    w_jaw : (V,) weight of the mandible (rotation and advance)
    w_round : (V,) weight of lip rounding
    w_upper, w_lower : (V,) weights of the upper and lower lip for lip opening
    w_raise : (V,) weight of the upper-lip raise
    w_larynx : (V,) weight of the throat
    condyle : (2,) float64, (y, z) of the left-right condyle axis, millimetres
    """

    neutral: np.ndarray
    w_jaw: np.ndarray
    w_round: np.ndarray
    w_upper: np.ndarray
    w_lower: np.ndarray
    w_raise: np.ndarray
    w_larynx: np.ndarray
    condyle: np.ndarray

    def shape(self, alpha):
        """Ground-truth vertex positions at ``alpha``.

        Parameters
        ----------
        alpha : (6,) or (N, 6) float array
            jaw_open, lip_round, lip_open, lip_raise, jaw_advance, larynx, in SD units.

        Returns
        -------
        (V, 3) or (N, V, 3) float64, millimetres
        """
        alpha = np.asarray(alpha, dtype=np.float64)
        if alpha.shape[-1:] != (6,) or alpha.ndim > 2:
            raise ValueError(f"alpha must be (6,) or (N, 6), got shape {alpha.shape}")
        if not np.all(np.isfinite(alpha)):
            raise ValueError("alpha contains NaN or inf")
        single = alpha.ndim == 1
        a = np.atleast_2d(alpha)
        v = self.neutral
        amp = AMPLITUDES
        out = np.broadcast_to(v, (len(a),) + v.shape).copy()

        # jaw_open: rotation about the x axis through the condyle; + turns the chin down
        # (for a point in front of the axis, dy' = dy cos t - dz sin t falls as t grows).
        theta = np.deg2rad(amp["jaw_open_deg"]) * a[:, 0]
        c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
        dy = v[:, 1] - self.condyle[0]
        dz = v[:, 2] - self.condyle[1]
        out[:, :, 1] += self.w_jaw * (dy * (c - 1.0) - dz * s)
        out[:, :, 2] += self.w_jaw * (dy * s + dz * (c - 1.0))
        # jaw_advance: the same region translated forward.
        out[:, :, 2] += a[:, 4:5] * amp["jaw_advance_z"] * self.w_jaw
        # lip_round: protrusion and narrowing toward the midline (- spreads).
        out[:, :, 2] += a[:, 1:2] * amp["lip_round_z"] * self.w_round
        out[:, :, 0] -= a[:, 1:2] * amp["lip_round_x"] * self.w_round * v[:, 0]
        # lip_open: upper lip up a little, lower lip down more.
        out[:, :, 1] += a[:, 2:3] * (amp["lip_open_upper"] * self.w_upper
                                     - amp["lip_open_lower"] * self.w_lower)
        # lip_raise: upper lip up, slightly everted.
        out[:, :, 1] += a[:, 3:4] * amp["lip_raise_y"] * self.w_raise
        out[:, :, 2] += a[:, 3:4] * amp["lip_raise_z"] * self.w_raise
        # larynx: throat up.
        out[:, :, 1] += a[:, 5:6] * amp["larynx_y"] * self.w_larynx
        return out[0] if single else out


def _ellipsoidal_radius(v, centre, radii):
    q = (v - np.asarray(centre)) / np.asarray(radii)
    return np.sqrt(np.einsum("ij,ij->i", q, q))


def make_rig(neutral, anatomy):
    """Skinning weights for the phantom's neutral mesh.

    Parameters
    ----------
    neutral : (V, 3) float64, millimetres
    anatomy : dict (see :func:`conformation.phantom.sdf.draw_anatomy`)

    Returns
    -------
    MotionRig
    """
    L = layout(anatomy)
    sy, sz = L["sy"], L["sz"]
    x, y, z = neutral[:, 0], neutral[:, 1], neutral[:, 2]
    ax = np.abs(x)
    ym = L["mouth_y"] * sy                    # stomion height (centre of the slit)
    zf = (L["lip_z"] + 3.0) * sz              # about the front of the lips
    half_w = 0.5 * anatomy["mouth_width"]
    yc, zc = L["condyle_y"] * sy, L["condyle_z"] * sz

    # Mandible: below a boundary that follows the slit between the lips, then rises toward the
    # condyle. Between the lips the step is 1 mm wide (the slit is ~2.8 mm), so the upper lip
    # stays and the lower lip goes; beyond the mouth corners and on the cheek it widens to
    # 15 mm, so the skin stretches instead of tearing.
    zk = zf - 22.0
    slope = ((yc - 25.0) - ym) / (zk - zc)
    r = zk - z
    y_bound = ym + slope * 0.5 * (r + np.sqrt(r * r + 16.0))
    width = 1.0 + 14.0 * np.maximum(smoothstep(half_w - 10.0, half_w + 8.0, ax),
                                    smoothstep(zf - 28.0, zf - 45.0, z))
    below = smoothstep(-width, width, y_bound - y)
    # Not the throat: fade out below the line from menton to gonion.
    y_men, z_men = (L["mouth_y"] - 50.0) * sy, (84.0 + anatomy["jaw_length"]) * sz
    y_gon, z_gon = yc - 60.0 * sy, 5.0 * sz
    y_line = y_men + (z - z_men) * (y_gon - y_men) / (z_gon - z_men)
    not_throat = smoothstep(-22.0, 2.0, y - y_line)
    # Not behind the condyle (ears, back of the head).
    in_front = smoothstep(zc - 4.0, zc + 16.0, z)
    w_jaw = below * not_throat * in_front

    lip_centre = (0.0, ym, zf - 5.0)
    w_round = 1.0 - smoothstep(0.45, 1.0, _ellipsoidal_radius(
        neutral, lip_centre, (half_w + 20.0, 26.0, 28.0)))
    lip_width = 1.0 + 8.0 * smoothstep(half_w - 10.0, half_w + 8.0, ax)
    lower = smoothstep(-lip_width, lip_width, ym - y)
    w_open = 1.0 - smoothstep(0.4, 1.0, _ellipsoidal_radius(
        neutral, lip_centre, (half_w + 12.0, 20.0, 22.0)))
    w_raise = (1.0 - lower) * (1.0 - smoothstep(0.35, 1.0, _ellipsoidal_radius(
        neutral, (0.0, ym + 8.0, zf - 5.0), (half_w + 8.0, 16.0, 24.0))))
    larynx_centre = (0.0, -142.0 * sy, 40.0 * sz)
    w_larynx = 1.0 - smoothstep(0.3, 1.0, _ellipsoidal_radius(neutral, larynx_centre, (34, 40, 30)))
    return MotionRig(
        neutral=np.asarray(neutral, dtype=np.float64),
        w_jaw=w_jaw, w_round=w_round, w_upper=w_open * (1.0 - lower), w_lower=w_open * lower,
        w_raise=w_raise, w_larynx=w_larynx, condyle=np.array([yc, zc]),
    )
