"""Which triangles and texture tiles need every texture layer: pure numpy, no GL.

Two cost-savers of the texture blend rest on one observation: where every layer of the
texture stack holds the same texels as layer 0 (or only layer 0 is non-zero),
``sum_k w_k T_k`` equals ``(sum_k w_k) T_0`` (resp. ``w_0 T_0``), one texture sample instead of
K. :meth:`FaceClassifier.classify` orders the triangles by that (per-fragment blending draws the groups
with different programs); :func:`blend_tiles` finds the albedo tiles that a change of weights
can change (per-texel blending re-blends only those).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def layer_masks(images):
    """Texels where some layer differs from layer 0, and where some layer but 0 is non-zero.

    Parameters
    ----------
    images : (K, H, W, C) array

    Returns
    -------
    differs, nonzero : (H, W) bool arrays
        Computed one layer at a time, so the temporaries are one layer's size rather than a
        second copy of the texture stack.
    """
    _, h, w, _ = images.shape
    differs = np.zeros((h, w), dtype=bool)
    nonzero = np.zeros((h, w), dtype=bool)
    for layer in images[1:]:
        differs |= np.any(layer != images[0], axis=2)
        nonzero |= np.any(layer != 0, axis=2)
    return differs, nonzero


def summed_area(mask):
    """(H + 1, W + 1) int32 summed-area table of a (H, W) bool mask (row/column 0 are zero).

    int32 holds any count up to 2**31 texels, and halves the table against int64.
    """
    table = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), dtype=np.int32)
    np.cumsum(mask, axis=0, dtype=np.int32, out=table[1:, 1:])
    np.cumsum(table[1:, 1:], axis=1, out=table[1:, 1:])
    return table


def rectangle_count(table, x0, x1, y0, y1):
    """Set texels in the inclusive rectangles [x0, x1] x [y0, y1] (arrays) of a summed-area table."""
    return table[y1 + 1, x1 + 1] - table[y0, x1 + 1] - table[y1 + 1, x0] + table[y0, x0]


@dataclass(frozen=True)
class FaceOrder:
    """The faces in draw order for per-fragment blending, and the size of each group.

    Attributes
    ----------
    indices : bytes
        (F, 3) int32 vertex indices: [same as layer 0 | only layer 0 non-zero | the rest].
    groups : (int, int, int)
        Face counts of the three groups.
    """

    indices: bytes
    groups: tuple


class FaceClassifier:
    """Orders a mesh's faces by how many texture layers their footprint needs.

    Parameters
    ----------
    positions : (V, 3) float array
        Rest-shape vertices, mm (the shape the footprint is estimated at).
    faces : (F, 3) int array
    uv : (V, 2) float array
    images : (K, H, W, C) array
        The texture stack (only which texels differ between layers is kept).
    """

    def __init__(self, positions, faces, uv, images):
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        self.positions = np.asarray(positions, dtype=np.float64)
        _, height, width, _ = np.shape(images)
        self.texture_size = (width, height)
        texels = np.asarray(uv, dtype=np.float64)[self.faces] * (width, height)  # (F, 3, 2)
        self._t1, self._t2 = texels[:, 1] - texels[:, 0], texels[:, 2] - texels[:, 0]
        # Unpadded texel boxes (columns, rows); row = (1 - v) * H, v runs opposite to rows.
        x, y = texels[:, :, 0], height - texels[:, :, 1]
        self._box = (x.min(axis=1), x.max(axis=1), y.min(axis=1), y.max(axis=1))
        self._tables = tuple(summed_area(mask) for mask in layer_masks(images))

    def classify(self, clip_matrix, size):
        """The face order for a camera (and model) transform and a target size.

        A triangle whose texture footprint, at every mip level it can be sampled at, holds
        the same texels in every layer is drawn with one sample of layer 0 times the sum of
        the weights; one where only layer 0 is non-zero with one sample times w_0; both equal
        ``sum_k w_k T_k`` there exactly (up to float rounding). The rest sample all K layers.

        The footprint is the triangle's UV box padded by what filtering can reach: at mip
        level L a bilinear sample reads level-0 texels up to 2^(L+1) away, plus up to a pixel
        of extrapolation at partly covered pixels. L is bounded by the triangle's texels per
        pixel rho at the rest shape, seen through ``clip_matrix`` at this size (GL's LOD is
        log2 rho), with one level of margin for articulation and perspective; triangles seen
        edge-on (rho unbounded) always take K samples.

        Parameters
        ----------
        clip_matrix : (4, 4) float array
            Rest shape to clip space (projection @ view @ model).
        size : (int, int)
            Target (width, height), pixels.

        Returns
        -------
        FaceOrder
        """
        width, height = size
        tex_w, tex_h = self.texture_size
        faces = self.faces
        homogeneous = np.c_[self.positions, np.ones(len(self.positions))] @ np.asarray(clip_matrix).T
        w = homogeneous[:, 3]
        safe_w = np.where(w > 1e-9, w, 1.0)
        pixels = np.stack([(homogeneous[:, 0] / safe_w + 1.0) * 0.5 * width,
                           (homogeneous[:, 1] / safe_w + 1.0) * 0.5 * height], axis=1)[faces]  # (F, 3, 2)
        s1, s2 = pixels[:, 1] - pixels[:, 0], pixels[:, 2] - pixels[:, 0]
        t1, t2 = self._t1, self._t2
        det = s1[:, 0] * s2[:, 1] - s1[:, 1] * s2[:, 0]
        area = np.abs(det)
        # J = T S^-1 (texels per pixel), S = [s1 s2], T = [t1 t2]; its columns are the
        # derivatives along x and y. S^-1 = [[s2y, -s2x], [-s1y, s1x]] / det.
        with np.errstate(divide="ignore", invalid="ignore"):
            d_dx = (t1 * s2[:, 1:2] - t2 * s1[:, 1:2]) / det[:, None]
            d_dy = (-t1 * s2[:, 0:1] + t2 * s1[:, 0:1]) / det[:, None]
            rho = np.maximum(np.linalg.norm(d_dx, axis=1), np.linalg.norm(d_dy, axis=1))
        in_front = np.all(w[faces] > 1e-9, axis=1)
        bounded = in_front & (area > 1e-6) & np.isfinite(rho)
        rho = np.where(bounded, rho, 1.0)
        level = np.ceil(np.log2(np.maximum(rho, 1.0))) + 1.0
        pad = 2.0 ** (level + 1.0) + 2.0 * rho + 1.0
        x_min, x_max, y_min, y_max = self._box
        x0 = np.clip(np.floor(x_min - pad), 0, tex_w - 1).astype(np.intp)
        x1 = np.clip(np.floor(x_max + pad), 0, tex_w - 1).astype(np.intp)
        y0 = np.clip(np.floor(y_min - pad), 0, tex_h - 1).astype(np.intp)
        y1 = np.clip(np.floor(y_max + pad), 0, tex_h - 1).astype(np.intp)
        differs, nonzero = (rectangle_count(table, x0, x1, y0, y1) > 0 for table in self._tables)
        same = bounded & ~differs
        zero = bounded & ~same & ~nonzero
        blend = ~(same | zero)
        order = np.concatenate([np.flatnonzero(same), np.flatnonzero(zero), np.flatnonzero(blend)])
        return FaceOrder(indices=faces[order].tobytes(), groups=(int(same.sum()), int(zero.sum()), int(blend.sum())))


@dataclass(frozen=True)
class BlendTiles:
    """Square tiles of the albedo texture and what a partial re-blend must keep equal.

    Attributes
    ----------
    dirty : (n, 2) int32 array
        (column, row) of the tiles whose texels differ between layers (some layer but 0
        non-zero there, too).
    n_tiles : int
        All tiles, ``ceil(H / tile) * ceil(W / tile)``.
    need_sum : bool
        Some clean tile holds ``sum_k w_k T_0`` (its layers equal, some non-zero beyond 0).
    need_first : bool
        Some clean tile holds ``w_0 T_0`` (only layer 0 non-zero, layers differ).
    """

    dirty: np.ndarray
    n_tiles: int
    need_sum: bool
    need_first: bool

    @property
    def worthwhile(self):
        """Whether re-blending only the dirty tiles can save work over the full pass."""
        return 0 < len(self.dirty) < self.n_tiles


def blend_tiles(images, tile):
    """The tiles of the albedo texture that a change of weights can change.

    A tile whose texels are equal in every layer holds ``clamp(sum_k w_k * T_0)``; one where
    only layer 0 is non-zero holds ``clamp(w_0 * T_0)``. While those two sums stay as they were
    at the last full blend (the weight sum is 1 in 'convex' mode), re-blending only the other
    tiles gives the full blend (the blend is per texel: no filtering crosses a tile edge).

    Parameters
    ----------
    images : (K, H, W, C) array
    tile : int
        Tile side, texels.

    Returns
    -------
    BlendTiles
    """
    _, h, w, _ = images.shape
    rows, cols = -(-h // tile), -(-w // tile)

    def per_tile(mask):
        padded = np.zeros((rows * tile, cols * tile), bool)
        padded[:h, :w] = mask
        return padded.reshape(rows, tile, cols, tile).any(axis=(1, 3))

    differs, nonzero = (per_tile(mask) for mask in layer_masks(images))
    same, zero = ~differs, ~nonzero
    row, col = np.nonzero(~same & ~zero)
    return BlendTiles(dirty=np.stack([col, row], axis=1).astype(np.int32), n_tiles=rows * cols,
                      need_sum=bool(np.any(same & ~zero)), need_first=bool(np.any(zero & ~same)))
