"""Procedural skin textures of the phantom, painted in 3D and baked into the UV atlas.

Each texel of the body chart is mapped back to the 3D point of the neutral surface it shows
(piecewise-linear interpolation of the vertex positions over the UV triangulation), and the
features are painted as functions of that point: skin with seamless 3D noise, lips from the
lip blobs of the distance field, brows, eyes (white, iris, pupil, lash line), nostrils, hair.
Painting in 3D keeps the texture consistent with each seed's anatomy and hides the UV seam.
The mouth-interior strip (``v < BODY_V0``) is a dark ramp with depth.

Three key textures differ around the mouth only (convex-mode texture keys, blended by weight):
0 rounded-closed [u], 1 rounded-open [S], 2 spread-open [i].
"""

from __future__ import annotations

import numpy as np

from conformation.appearance.unwrap import triangle_pixels
from conformation.phantom.motion import smoothstep
from conformation.phantom.sdf import layout
from conformation.phantom.uv import BODY_V0

__all__ = ["KEY_NAMES", "paint_key_textures"]

KEY_NAMES = ("rounded-closed", "rounded-open", "spread-open")

_SKIN = np.array([0.87, 0.68, 0.57])
_LIP = np.array([0.74, 0.40, 0.40])
_HAIR = np.array([0.20, 0.13, 0.09])
_BROW = np.array([0.25, 0.17, 0.12])


def _mix(image, colour, weight):
    """image <- image + weight * (colour - image), weight (H, W) in [0, 1]."""
    image += weight[..., None] * (np.asarray(colour) - image)


def _texel_points(uv, vertices, faces, body, size):
    """3D neutral-surface point behind each texel of the body chart.

    Rasterises the body triangles in UV space (texel centres, barycentric interpolation of
    the vertex positions), vectorised over all candidate texels of all triangle bounding boxes.

    Returns
    -------
    points : (size, size, 3) float64, NaN where no triangle covers the texel
    v : (size, size) float64, the v coordinate of each texel centre
    """
    tri = faces[body[faces].all(axis=1)]
    # Pixel coordinates: column = u * size - 0.5, row = (1 - v) * size - 0.5 (row 0 = top).
    pix = np.stack([uv[:, 0] * size - 0.5, (1.0 - uv[:, 1]) * size - 0.5], axis=1)[tri]
    owner, col, row, bary = triangle_pixels(pix, size, size)
    pos = np.einsum("nk,nkc->nc", bary, vertices[tri[owner]])
    points = np.full((size, size, 3), np.nan)
    points[row, col] = pos
    vv = np.broadcast_to((1.0 - (np.arange(size) + 0.5) / size)[:, None], (size, size))
    return points, vv


def _noise(points, rng, waves):
    """Smooth seamless noise in 3D: a sum of random plane waves (wavelength in mm)."""
    out = np.zeros(points.shape[:-1])
    for wavelength in waves:
        k = rng.standard_normal(3)
        k *= 2.0 * np.pi / (wavelength * np.linalg.norm(k))
        out += np.sin(points @ k + rng.uniform(0, 2 * np.pi))
    return out / np.sqrt(len(waves) / 2.0)


def _ell(points, centre, radii):
    q = (points - np.asarray(centre)) / np.asarray(radii)
    return np.sqrt(np.einsum("...c,...c->...", q, q))


def paint_key_textures(uv, vertices, faces, body, anatomy, seed, size):
    """The three key textures of a phantom.

    Parameters
    ----------
    uv : (V, 2) float array
    vertices : (V, 3) float array
        Neutral positions, millimetres.
    faces : (F, 3) int array
    body : (V,) bool array
        Vertices of the body chart (False: mouth interior).
    anatomy : dict
    seed : int
        Seeds the skin noise and complexion.
    size : int
        Texture height and width in texels.

    Returns
    -------
    (3, size, size, 3) uint8, row 0 the top of the image (v = 1)
    """
    L = layout(anatomy)
    sx, sy, sz = L["sx"], L["sy"], L["sz"]
    scale = np.array([sx, sy, sz])
    rng = np.random.default_rng([seed, 7])
    p, vv = _texel_points(uv, vertices, faces, body, size)
    valid = np.all(np.isfinite(p), axis=-1)
    p = np.where(valid[..., None], p, 0.0)
    # Unscaled (nominal-frame) coordinates, where the feature layout is defined.
    q = p / scale
    X, Y, Z = q[..., 0], q[..., 1], q[..., 2]
    front = smoothstep(40.0, 60.0, Z)

    skin = _SKIN * (1.0 + 0.05 * rng.uniform(-1, 1)) + np.array([0.0, -0.01, -0.02]) * rng.uniform(-1, 1)
    img = np.broadcast_to(skin, p.shape).copy()
    img *= (1.0 + 0.012 * _noise(p, rng, (3.0, 4.5, 7.0, 11.0, 19.0, 37.0)))[..., None]
    # Cheeks a little rosier.
    for s in (-1, 1):
        _mix(img, (0.86, 0.56, 0.52), 0.35 * (1 - smoothstep(0.2, 1.0, _ell(q, (s * 46, -24, 70), (20, 16, 40)))))

    # Hair: above a hairline that drops from the forehead to the nape, not on the ears.
    # The hairline is a function of the azimuth about the y axis (0 at the front).
    azimuth = np.abs(np.arctan2(X, Z))
    hairline = np.interp(azimuth, [0.0, 0.45, 0.9, 1.3, 1.65, 2.1, 2.6, np.pi],
                         [69, 64, 50, 34, 30, 12, -30, -42])
    hairline += 1.5 * _noise(p, rng, (4.0, 7.0, 11.0))
    e = 0.5 * anatomy["ear_size"]
    ear = _ell(np.abs(q), (76.0, -4.0, -8.0), (14.0, e + 3.0, 0.55 * e + 3.0))
    hair = smoothstep(-1.5, 1.5, Y - hairline) * smoothstep(0.9, 1.1, ear)
    hair_col = _HAIR[None, None, :] * (1.0 + 0.08 * _noise(p, rng, (2.0, 3.0, 5.0)))[..., None]
    img += hair[..., None] * (hair_col - img)

    # Brows: tapered arcs above the eyes.
    ex, ey, by = L["eye_x"], L["eye_y"], L["brow_y"]
    for s in (-1, 1):
        dx = (X - s * (ex - 1.0)) / 19.0
        centre = by + 2.0 - 5.0 * dx * dx + 1.5 * s * dx
        half_h = 3.4 * (1.0 - 0.55 * np.clip(s * dx, 0, 1))
        brow = (1 - smoothstep(0.85, 1.0, np.abs(dx))) * (1 - smoothstep(half_h - 0.8, half_h + 0.6, np.abs(Y - centre)))
        _mix(img, _BROW, 0.9 * brow * front)

    # Eyes: almond opening with white, iris, pupil and a dark lash line along the upper lid.
    for s in (-1, 1):
        dx = (X - s * ex) / 12.5
        lid = np.clip(1.0 - dx * dx, 0.0, None) ** 0.8
        dy = Y - ey
        upper, lower = 5.2 * lid + 0.4 * (1 - lid), -4.2 * lid
        inside = smoothstep(0.4, -0.4, dy - upper) * smoothstep(-0.4, 0.4, dy - lower) * (np.abs(dx) < 1)
        r = np.hypot(X - s * ex, dy + 0.3)
        eye = np.broadcast_to(np.array([0.93, 0.91, 0.88]), img.shape).copy()
        _mix(eye, (0.30, 0.22, 0.14), 1 - smoothstep(4.8, 5.4, r))
        _mix(eye, (0.18, 0.12, 0.08), (1 - smoothstep(2.0, 4.0, r)) * 0.5)
        _mix(eye, (0.03, 0.03, 0.03), 1 - smoothstep(1.8, 2.3, r))
        img += (inside * front)[..., None] * (eye - img)
        lash = (1 - smoothstep(0.3, 1.1, np.abs(dy - upper - 0.5))) * (np.abs(dx) < 1.08)
        _mix(img, (0.10, 0.07, 0.06), 0.9 * lash * front)
        crease = (1 - smoothstep(0.0, 2.5, np.abs(dy - upper - 5.0))) * (np.abs(dx) < 1.0)
        _mix(img, skin * 0.8, 0.4 * crease * front)

    # Nostrils, under the nose.
    sny, proj = L["subnasale_y"], anatomy["nose_projection"]
    for s in (-1, 1):
        nostril = 1 - smoothstep(0.5, 1.0, _ell(q, (s * 6.0, sny + 1.5, 88 + proj * 0.7), (3.4, 2.4, 5.0)))
        _mix(img, (0.40, 0.22, 0.19), 0.8 * nostril)

    base = img
    my, lz, lt = L["mouth_y"], L["lip_z"], anatomy["lip_thickness"]
    mw = anatomy["mouth_width"] * 0.5 / sx
    upper = _ell(q, (0, my + lt * 0.85, lz - 7), (mw, lt, 8.5))
    lower = _ell(q, (0, my - lt * 0.95, lz - 8.5), (mw - 1.5, lt * 1.05, 8.5))
    lips = (1 - smoothstep(1.02, 1.2, np.minimum(upper, lower))) * smoothstep(82.0, 90.0, Z)
    inner = (1 - smoothstep(0.4 * lt, 1.1 * lt, np.abs(Y - my))) * lips  # moist inner half
    around = (1 - smoothstep(0.5, 1.0, _ell(q, (0, my, lz - 8), (mw + 14, 24, 30)))) * (1 - lips)
    nasolabial = np.zeros_like(X)
    nw = anatomy["nose_width"] * 0.5
    for s in (-1, 1):
        a = np.array([s * (nw + 1.0), sny + 6.0])
        b = np.array([s * (mw + 9.0), my - 10.0])
        ab = b - a
        t = np.clip(((X - a[0]) * ab[0] + (Y - a[1]) * ab[1]) / (ab @ ab), 0, 1)
        dist = np.hypot(X - a[0] - t * ab[0], Y - a[1] - t * ab[1])
        nasolabial = np.maximum(nasolabial, (1 - smoothstep(0.5, 3.5, dist)) * np.sin(np.pi * t) ** 0.5)
    nasolabial *= front

    keys = []
    for key in range(3):
        img = base.copy()
        rounded, opened = key in (0, 1), key in (1, 2)
        lip = np.array([0.66, 0.28, 0.33]) if rounded else np.array([0.80, 0.52, 0.50])
        _mix(img, lip, 0.92 * lips)
        if rounded:
            # Puckering: a faint darker ring around the pursed lips.
            _mix(img, skin * 0.82, 0.35 * around * (1 - smoothstep(0.0, 0.6, around - 0.4)))
        else:
            _mix(img, skin * 0.72, 0.6 * nasolabial)
            _mix(img, skin * 1.06, 0.3 * around)
        if opened:
            _mix(img, (0.45, 0.14, 0.18), 0.7 * inner)
        # Mouth-interior strip: dark red near the lips, near black deep inside.
        depth = np.clip((BODY_V0 - 0.01 - vv) / (BODY_V0 - 0.015), 0.0, 1.0)
        shallow = np.array([0.42, 0.14, 0.15]) if not opened else np.array([0.30, 0.08, 0.10])
        deep = np.array([0.10, 0.03, 0.04]) if not opened else np.array([0.05, 0.015, 0.02])
        strip = shallow + depth[..., None] * (deep - shallow)
        in_strip = (vv < BODY_V0 - 0.004)[..., None]
        img = np.where(in_strip, strip, np.where(valid[..., None], img, skin))
        keys.append(img)
    out = np.clip(np.stack(keys) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return out
