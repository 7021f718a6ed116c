"""Teeth, gums and tongue shaded as they are in a mouth: off-white, darker toward the back.

Inside a mouth little light reaches past the front teeth: the incisors are lit nearly as the
lips are, the molars and the back of the tongue sit in the mouth's shade, and enamel is never
paper white. Each organ gets a texture of one row, a gradient from its front colour to its back
colour, sampled by how far behind the organ's own front a vertex lies (``u = (z_front - z) /
depth``, over the organ's own depth along the face's forward axis, z): the texture is data of
the package, so the GPU, the glTF export and a numpy reference see the same colours (the
renderer draws textured organs as it draws coloured ones, :mod:`runtime.gl.organs`). The mouth
cavity keeps its plain dark colour.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

__all__ = ["GRADIENT_TEXELS", "SHADES", "shaded"]

#: organ -> (front colour, back colour), linear RGB in [0, 1].
SHADES = {
    "upper_teeth": ((0.97, 0.93, 0.84), (0.48, 0.41, 0.35)),
    "lower_teeth": ((0.95, 0.91, 0.82), (0.46, 0.39, 0.34)),
    "upper_gums": ((0.78, 0.40, 0.42), (0.38, 0.16, 0.18)),
    "lower_gums": ((0.78, 0.40, 0.42), (0.38, 0.16, 0.18)),
    "tongue": ((0.72, 0.36, 0.38), (0.32, 0.12, 0.14)),
}
#: Texels along the gradient.
GRADIENT_TEXELS = 32
#: The gradient's shape: u ** GAMMA, so the front crowns stay light and the shade falls further back.
GAMMA = 1.5


def gradient(front, back, texels=GRADIENT_TEXELS):
    """(1, texels, 3) uint8: front colour at u = 0 to back colour at u = 1."""
    t = np.linspace(0.0, 1.0, texels)[:, None] ** GAMMA
    colours = (1.0 - t) * np.asarray(front, dtype=np.float64) + t * np.asarray(back, dtype=np.float64)
    return np.round(np.clip(colours, 0.0, 1.0) * 255.0).astype(np.uint8)[None]


def shaded(organ):
    """The organ with its shade (module docstring); organs :data:`SHADES` does not name, as given.

    Parameters
    ----------
    organ : runtime.package.Organ, its rest vertices with +z the face's forward axis

    Returns
    -------
    runtime.package.Organ
    """
    if organ.name not in SHADES:
        return organ
    z = np.asarray(organ.vertices, dtype=np.float64)[:, 2]
    u = (z.max() - z) / max(float(np.ptp(z)), 1e-9)
    uv = np.stack([u, np.full_like(u, 0.5)], axis=1).astype(np.float32)
    front, back = SHADES[organ.name]
    return replace(organ, uv=uv, texture=gradient(front, back), colour=None)
