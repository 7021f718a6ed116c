"""The tongue and the generic mouth cavity, in the dentition frame of :mod:`conformation.organs.dentition`.

The tongue lies inside the lower arch, its back just below the occlusal plane, its tip behind the
lower incisors. The mouth cavity is an ellipsoid round the arches (``CAVITY``, mm) whose faces
point inward: with back faces culled only its far wall is ever drawn, so every line of sight
through the open lips ends on it (never inside the head). The ellipsoid is deeper than any
mouth; :mod:`conformation.organs.cavity` presses its front back behind the speaker's lips and
lets that front follow the face. Its lower half rides the jaw (:func:`cavity_jaw_weights`).
"""

from __future__ import annotations

import numpy as np

from conformation.organs.meshes import ellipsoid, loft, smoothstep

__all__ = ["CAVITY", "cavity", "cavity_jaw_weights", "tongue"]

#: Mouth cavity in the dentition frame: centre and radii (mm), before its front is fitted.
CAVITY = {"centre": (0.0, -2.0, -14.0), "radii": (34.0, 26.0, 40.0)}


def tongue(*, sections=12, segments=12):
    """The tongue at rest, a closed loft from the tip (front) to the root.

    Returns
    -------
    Mesh, outward
    """
    # Along z from the tip (behind the lower incisors) to the root; half-width and half-height.
    z = np.linspace(-9.0, -56.0, sections)
    t = (z[0] - z) / (z[0] - z[-1])                                  # 0 at the tip, 1 at the root
    half_w = 7.0 + 12.0 * smoothstep(0.0, 0.45, t) - 3.0 * smoothstep(0.8, 1.0, t)
    half_h = 3.2 + 5.0 * smoothstep(0.0, 0.6, t)
    top = -1.8 - 1.2 * smoothstep(0.0, 0.3, t) + 0.8 * smoothstep(0.5, 1.0, t)
    theta = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ct, st = np.cos(theta), np.sin(theta)
    # A flat back (upper side) and a round underside; a shallow groove along the midline.
    upper = st > 0
    e = np.where(upper, 0.55, 0.9)
    sx = np.sign(ct) * np.abs(ct) ** e
    sy = np.sign(st) * np.abs(st) ** np.where(upper, 1.6, 1.0)
    groove = 0.6 * np.exp(-(ct / 0.25) ** 2) * upper
    x = half_w[:, None] * sx[None]
    y = (top - half_h)[:, None] + half_h[:, None] * sy[None] - groove[None]
    rings = np.stack([x, y, np.broadcast_to(z[:, None], x.shape)], axis=-1)
    tip = np.array([0.0, top[0] - half_h[0], z[0] + 2.5])
    root = np.array([0.0, top[-1] - half_h[-1] - 2.0, z[-1] - 2.0])
    return loft(rings, start=tip, end=root)


def cavity(*, segments=20, rings=12):
    """The generic mouth cavity: an ellipsoid whose faces point inward (module docstring).

    Returns
    -------
    Mesh, inward, dentition frame (mm): segments * rings + 2 vertices
    """
    return ellipsoid(CAVITY["centre"], CAVITY["radii"], segments=segments, rings=rings).flipped()


def cavity_jaw_weights(vertices, *, band=8.0):
    """How much of the jaw's motion each cavity vertex follows: 1 below the occlusal plane, 0
    above, a smooth band of ``band`` mm between (dentition frame, y = 0 the occlusal plane).

    Parameters
    ----------
    vertices : (V, 3) float array, dentition frame

    Returns
    -------
    (V,) float64 in [0, 1]
    """
    return smoothstep(0.5 * band, -0.5 * band, np.asarray(vertices, dtype=np.float64)[:, 1])
