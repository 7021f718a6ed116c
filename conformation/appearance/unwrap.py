"""Shape-free textures: the generic UV atlas filled from a frame's calibrated photos (method 3.2).

For one frame with photos, every texel of the atlas shows one point of the frame's deformed
hi-def mesh (the same barycentric point of the same triangle in every frame: that is what makes
the texture *shape-free*). The point is projected into each calibrated camera (3x4 projection,
or intrinsics with lens distortion and a pose, :mod:`conformation.appearance.cameras`); a camera sees it
when the point faces the camera and is not behind the surface the camera's depth map holds
(a z-buffer of the deformed mesh, rasterised here in numpy). The colours the cameras see are
blended with weights ``cos(theta) ** power`` (theta: angle between the surface normal and the
direction to the camera), so the camera that looks straight at a region dominates it. Texels
no camera sees are filled from their neighbours by push-pull (a pyramid of weighted averages),
first within their own UV chart, then across the atlas, which also pads the charts so that
bilinear and mipmapped sampling near seams stays clean.

Images come as arrays or paths read through OpenImageIO (:func:`render.images.read_image`:
any size and bit depth it reads); values are taken as linear 0..1 (uint8 / 255,
uint16 / 65535, float as is).

Conventions: texture row 0 is the top of the image (v = 1), texel centres at
``u = (col + 0.5) / W``, ``v = 1 - (row + 0.5) / H``; photos use the pixel convention of
:class:`conformation.appearance.cameras.CalibratedCamera` (pixel centres at integers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from conformation.speaker.settings import BuildError
from runtime.geometry.model import vertex_normals

__all__ = ["TexelMap", "ShapeFreeTextures", "rasterise_uv", "depth_map", "unwrap_frame",
           "shape_free_textures", "fill_unseen", "as_float_image"]


@dataclass(frozen=True)
class TexelMap:
    """Which surface point each covered texel of the atlas shows.

    Attributes
    ----------
    size : (int, int)
        (width, height) of the atlas, texels.
    texels : (M,) int64
        Flat indices ``row * width + col`` of the covered texels.
    triangles : (M,) int64
        The triangle covering each of them.
    barycentric : (M, 3) float64
        Barycentric coordinates of the texel centre in that triangle.
    faces : (F, 3) int64
    """

    size: tuple
    texels: np.ndarray
    triangles: np.ndarray
    barycentric: np.ndarray
    faces: np.ndarray

    @property
    def covered(self):
        """(H, W) bool: texels some triangle covers."""
        width, height = self.size
        mask = np.zeros(height * width, bool)
        mask[self.texels] = True
        return mask.reshape(height, width)

    def interpolate(self, values):
        """Per-vertex values at the covered texels: (V, D) -> (M, D) float64."""
        corners = np.asarray(values, dtype=np.float64)[self.faces[self.triangles]]   # (M, 3, D)
        # out[m, d] = sum_j bary[m, j] * values[face[tri[m], j], d]
        return np.einsum("mj,mjd->md", self.barycentric, corners)


@dataclass(frozen=True)
class ShapeFreeTextures:
    """Shape-free textures of the frames that have photos.

    Attributes
    ----------
    images : (N, H, W, 3) float32 in [0, 1]
        Row 0 is the top of the image (v = 1); unseen texels filled from their neighbours.
    seen : (N, H, W) bool
        Texels at least one camera saw in that frame.
    weight : (N, H, W) float32
        Sum of the camera weights (``cos(theta) ** power`` over the cameras that saw the texel).
    """

    images: np.ndarray
    seen: np.ndarray
    weight: np.ndarray


def triangle_pixels(corners, width, height):
    """Pixel centres inside each 2D triangle (vectorised over the triangles' bounding boxes).

    Parameters
    ----------
    corners : (F, 3, 2) float array
        Triangle corners in pixel coordinates (column, row), pixel centres at integers.

    Returns
    -------
    owner : (M,) int64, the triangle of each pixel
    col, row : (M,) int64
    bary : (M, 3) float64
    """
    finite = np.all(np.isfinite(corners), axis=(1, 2))
    lo = np.ceil(np.where(finite[:, None], corners.min(axis=1), 0.0))
    hi = np.floor(np.where(finite[:, None], corners.max(axis=1), -1.0))
    lo = np.clip(lo, 0, [width - 1, height - 1]).astype(np.int64)
    hi = np.clip(hi, -1, [width - 1, height - 1]).astype(np.int64)
    w = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
    h = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    w[~finite] = 0
    counts = w * h
    owner = np.repeat(np.arange(len(corners)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    col = lo[owner, 0] + local % w[owner]
    row = lo[owner, 1] + local // w[owner]
    a, b, c = corners[owner, 0], corners[owner, 1], corners[owner, 2]
    e1, e2 = b - a, c - a
    px, py = col - a[:, 0], row - a[:, 1]
    den = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    l1 = (px * e2[:, 1] - e2[:, 0] * py) / den
    l2 = (e1[:, 0] * py - px * e1[:, 1]) / den
    l0 = 1.0 - l1 - l2
    inside = ok & (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9)
    bary = np.stack([l0, l1, l2], axis=1)[inside]
    return owner[inside], col[inside], row[inside], bary


def rasterise_uv(uv, faces, size):
    """Map each texel centre of the atlas to the triangle and barycentric point it shows.

    Parameters
    ----------
    uv : (V, 2) float array
        v = 0 at the bottom of the texture (OpenGL convention).
    faces : (F, 3) int array
    size : (int, int)
        (width, height) of the atlas, texels.

    Returns
    -------
    TexelMap
    """
    width, height = (int(s) for s in size)
    if width <= 0 or height <= 0:
        raise ValueError(f"size must be two positive integers (width, height), got {size!r}")
    uv = np.asarray(uv, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if uv.ndim != 2 or uv.shape[1] != 2 or not np.all(np.isfinite(uv)):
        raise ValueError(f"uv must be a finite (V, 2) array, got shape {uv.shape}")
    # Texel (col, row) has its centre at u = (col + 0.5) / W, v = 1 - (row + 0.5) / H.
    pix = np.stack([uv[:, 0] * width - 0.5, (1.0 - uv[:, 1]) * height - 0.5], axis=1)[faces]
    owner, col, row, bary = triangle_pixels(pix, width, height)
    flat = row * width + col
    # A texel on an edge shared by two triangles is claimed by both: keep the last one.
    _, last = np.unique(flat[::-1], return_index=True)
    keep = len(flat) - 1 - last
    return TexelMap(size=(width, height), texels=flat[keep], triangles=owner[keep],
                    barycentric=bary[keep], faces=faces)


def depth_map(vertices, faces, camera):
    """Z-buffer of a mesh seen by a calibrated camera.

    Depth is interpolated perspective-correctly (1/z is linear in the image); with lens
    distortion the triangles are rasterised between their distorted corners (exact in the limit
    of small triangles).

    Parameters
    ----------
    vertices : (V, 3) float array, mm
    faces : (F, 3) int array
    camera : conformation.appearance.cameras.CalibratedCamera

    Returns
    -------
    (H, W) float64 array
        Camera-space z of the nearest surface at each pixel centre, mm; ``inf`` where none.
    """
    width, height = camera.size
    pixels, depth = camera.project(vertices)
    faces = np.asarray(faces, dtype=np.int64)
    corners = pixels[faces]
    # Triangles with a corner behind the camera cannot be rasterised between projected corners.
    corners[np.any(depth[faces] <= 0, axis=1)] = np.nan
    owner, col, row, bary = triangle_pixels(corners, width, height)
    inv = np.einsum("mj,mj->m", bary, 1.0 / depth[faces[owner]])
    zbuf = np.full(height * width, np.inf)
    np.minimum.at(zbuf, row * width + col, 1.0 / inv)
    return zbuf.reshape(height, width)


def _photo_name(photo):
    """How errors name a photo: its file, or ``photo`` for an array."""
    return "photo" if isinstance(photo, np.ndarray) else str(photo)


def as_float_image(image):
    """An image as (H, W, 3) float32 linear 0..1 (path, or array uint8/uint16/float, C 1/3/4).

    A fourth channel (alpha) is dropped; one channel is repeated.

    Raises
    ------
    BuildError
        Naming the photo (its file when given a path) and what it holds.
    """
    name = _photo_name(image)
    if not isinstance(image, np.ndarray):
        from render.images import read_image

        image = read_image(image)
    image = np.asarray(image)
    if image.ndim == 2:
        image = image[:, :, None]
    if image.ndim != 3 or image.shape[2] not in (1, 3, 4):
        raise BuildError(f"{name}: channels: expected an (H, W[, 1|3|4]) image, found shape {image.shape}")
    if image.dtype == np.uint8:
        out = image.astype(np.float32) / 255.0
    elif image.dtype == np.uint16:
        out = image.astype(np.float32) / 65535.0
    elif image.dtype.kind == "f":
        out = image.astype(np.float32)
        if not np.all(np.isfinite(out)):
            raise BuildError(f"{name}: pixels: expected finite values, found NaN or infinite ones")
    else:
        raise BuildError(f"{name}: pixel type: expected uint8, uint16 or float, found {image.dtype}")
    if out.shape[2] == 1:
        out = np.repeat(out, 3, axis=2)
    return out[:, :, :3]


def _sample(image, pixels):
    """Bilinear samples (M, 3) of an (H, W, 3) image at (M, 2) (column, row) positions."""
    coords = [pixels[:, 1], pixels[:, 0]]
    return np.stack([ndimage.map_coordinates(image[:, :, c], coords, order=1, mode="nearest")
                     for c in range(image.shape[2])], axis=1)


def fill_unseen(image, known):
    """Fill unknown texels from their neighbours by push-pull.

    Push: a pyramid of 2x2 averages of the known colours (weighted by how much of each block is
    known); pull: from the coarsest level down, every texel keeps its own (known) colour and takes
    the coarser level's estimate for the unknown part. Known texels are returned unchanged.

    Parameters
    ----------
    image : (H, W, C) float array
    known : (H, W) bool or float array in [0, 1]

    Returns
    -------
    (H, W, C) float64 array
    """
    image = np.asarray(image, dtype=np.float64)
    weight = np.clip(np.asarray(known, dtype=np.float64), 0.0, 1.0)
    if weight.shape != image.shape[:2]:
        raise ValueError(f"known must be {image.shape[:2]}, got {weight.shape}")
    if not np.any(weight > 0):
        raise ValueError("fill_unseen: no known texel to fill from")
    # Each level: mean colour of the known texels below each texel, and its coverage in [0, 1]
    # (the sum of the finer coverages, clamped: one fully known child is enough).
    levels = [(image, weight)]
    while max(levels[-1][1].shape) > 1:
        colour, cover = levels[-1]
        h, w = cover.shape
        pad = ((0, h % 2), (0, w % 2))
        premultiplied = np.pad(colour * cover[..., None], pad + ((0, 0),))
        cover = np.pad(cover, pad)
        hh, ww = cover.shape[0] // 2, cover.shape[1] // 2
        total = premultiplied.reshape(hh, 2, ww, 2, -1).sum(axis=(1, 3))
        cover = cover.reshape(hh, 2, ww, 2).sum(axis=(1, 3))
        colour = total / np.maximum(cover, 1e-12)[..., None]
        levels.append((colour, np.minimum(cover, 1.0)))
    filled = levels[-1][0]
    for colour, cover in reversed(levels[:-1]):
        h, w = cover.shape
        up = np.repeat(np.repeat(filled, 2, axis=0), 2, axis=1)[:h, :w]
        filled = cover[..., None] * colour + (1.0 - cover)[..., None] * up
    return filled


def _fill_by_chart(texture, seen, covered, *, min_texels=64):
    """Fill unseen texels from seen texels of their own UV chart, then everything else.

    A chart (a connected region of covered texels) is filled from its own seen texels first, so
    a small chart (the mouth interior) is not filled with the colour of the big chart beside it
    in the atlas; the gaps between charts and charts nobody saw are then filled from everything.
    """
    labels, n = ndimage.label(covered, structure=np.ones((3, 3)))
    out = texture.astype(np.float64)
    known = seen.copy()
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    for chart in np.flatnonzero(sizes >= min_texels):
        if chart == 0:
            continue
        inside = labels == chart
        chart_seen = seen & inside
        if not chart_seen.any() or chart_seen.sum() == inside.sum():
            continue
        rows, cols = np.nonzero(inside)
        box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
        filled = fill_unseen(out[box], chart_seen[box])
        todo = inside[box] & ~chart_seen[box]
        out[box][todo] = filled[todo]
        known[box] |= inside[box]
    return fill_unseen(out, known)


def unwrap_frame(vertices, texel_map, photos, cameras, *, power=2.0, depth_tolerance=1.0,
                 min_cosine=0.0, fill=True):
    """Shape-free texture of one frame from its photos.

    Parameters
    ----------
    vertices : (V, 3) float array
        The frame's deformed hi-def mesh, mm.
    texel_map : TexelMap
        From :func:`rasterise_uv` on the generic mesh's UVs and faces.
    photos : sequence of images or paths, one per camera
        Any bit depth OpenImageIO reads; each must have its camera's calibrated size.
    cameras : sequence of CalibratedCamera
    power : float
        Exponent of the viewing-angle weight ``cos(theta) ** power``.
    depth_tolerance : float
        mm: a texel is visible when its depth is at most the depth map's (the farthest of the
        four pixel centres around its projection) plus this.
    min_cosine : float
        A camera sees a triangle when the cosine between its (winding) normal and the direction
        to the camera exceeds this (0: every front-facing triangle, as the renderer draws).
    fill : bool
        Fill unseen texels from their neighbours (else they are 0).

    Returns
    -------
    image : (H, W, 3) float32 in [0, 1]
    seen : (H, W) bool
    weight : (H, W) float32

    Raises
    ------
    BuildError
        A photo that cannot be read as an image, or whose size is not its camera's.
    """
    if len(photos) != len(cameras):
        raise ValueError(f"{len(photos)} photos for {len(cameras)} cameras")
    if len(cameras) == 0:
        raise ValueError("unwrap_frame needs at least one photo and camera")
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = texel_map.faces
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not np.all(np.isfinite(vertices)):
        raise ValueError(f"vertices must be a finite (V, 3) array, got shape {vertices.shape}")
    if faces.max() >= len(vertices):
        raise ValueError(f"texel map faces index vertex {faces.max()}, the mesh has {len(vertices)}")
    width, height = texel_map.size
    points = texel_map.interpolate(vertices)
    normals = texel_map.interpolate(vertex_normals(vertices, faces))
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    # Facing is decided by the triangle's winding, as the renderer culls back faces; the smooth
    # interpolated normal only weighs the cameras (it can point away near creases).
    tri = vertices[faces[texel_map.triangles]]
    face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    face_normals /= np.maximum(np.linalg.norm(face_normals, axis=1, keepdims=True), 1e-300)
    total = np.zeros((len(points), 3))
    weight = np.zeros(len(points))
    for photo, camera in zip(photos, cameras):
        image = as_float_image(photo)
        if image.shape[1::-1] != tuple(camera.size):
            raise BuildError(f"{_photo_name(photo)}: size: expected {camera.size[0]}x{camera.size[1]} pixels "
                             f"(camera {camera.name!r} is calibrated for that), found "
                             f"{image.shape[1]}x{image.shape[0]}")
        to_camera = camera.center - points
        to_camera /= np.linalg.norm(to_camera, axis=1, keepdims=True)
        facing = np.einsum("mc,mc->m", face_normals, to_camera) > min_cosine
        cosine = np.einsum("mc,mc->m", normals, to_camera)
        pixels, depth = camera.project(points)
        cw, ch = camera.size
        inside = np.all(np.isfinite(pixels), axis=1)
        inside &= (pixels[:, 0] >= 0) & (pixels[:, 0] <= cw - 1) & (pixels[:, 1] >= 0) & (pixels[:, 1] <= ch - 1)
        # Visible: no deeper than the farthest of the four pixel centres around the projection
        # (plus a tolerance). On a steep surface those four bracket the point's own depth; behind
        # an occluder all four hold the occluder.
        zbuf = np.pad(depth_map(vertices, faces, camera), ((0, 1), (0, 1)), constant_values=np.inf)
        base = np.floor(np.where(inside[:, None], pixels, 0.0)).astype(np.int64)
        around = np.max([zbuf[base[:, 1] + dy, base[:, 0] + dx] for dy in (0, 1) for dx in (0, 1)], axis=0)
        visible = inside & facing & (depth <= around + depth_tolerance)
        # A small floor keeps texels that only a grazing view sees (weight ~0 beside any other).
        w = np.where(visible, np.maximum(cosine, 0.0) ** power + 1e-6, 0.0)
        idx = np.flatnonzero(visible)
        total[idx] += w[idx, None] * _sample(image, pixels[idx])
        weight[idx] += w[idx]
    seen_flat = weight > 0
    texture = np.zeros((height * width, 3))
    texture[texel_map.texels[seen_flat]] = total[seen_flat] / weight[seen_flat, None]
    seen = np.zeros(height * width, bool)
    seen[texel_map.texels[seen_flat]] = True
    weights = np.zeros(height * width, np.float32)
    weights[texel_map.texels] = weight
    texture = texture.reshape(height, width, 3)
    seen = seen.reshape(height, width)
    if fill and seen.any():
        texture = _fill_by_chart(texture, seen, texel_map.covered)
    return np.clip(texture, 0.0, 1.0).astype(np.float32), seen, weights.reshape(height, width)


def shape_free_textures(vertices, faces, uv, photos, cameras, *, size=(1024, 1024), **options):
    """Shape-free textures of every frame that has photos (method section 3.2).

    Parameters
    ----------
    vertices : (N, V, 3) float array
        Each frame's deformed hi-def mesh, mm.
    faces : (F, 3) int array
    uv : (V, 2) float array
        The generic mesh's UV atlas (v = 0 at the bottom).
    photos : sequence of N sequences of images or paths
        ``photos[n][c]`` is frame n's photo from camera c.
    cameras : sequence of CalibratedCamera, or sequence of N such sequences
        One rig shared by every frame, or each frame's own cameras.
    size : (int, int)
        (width, height) of the textures, texels.
    **options
        Passed to :func:`unwrap_frame` (``power``, ``depth_tolerance``, ``min_cosine``).

    Returns
    -------
    ShapeFreeTextures
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 3 or vertices.shape[2] != 3:
        raise ValueError(f"vertices must be (N, V, 3), got {vertices.shape}")
    if len(photos) != len(vertices):
        raise ValueError(f"photos for {len(photos)} frames, vertices for {len(vertices)}")
    shared = len(cameras) > 0 and not isinstance(cameras[0], (list, tuple))
    texel_map = rasterise_uv(uv, faces, size)
    images, seen, weight = [], [], []
    for n, frame in enumerate(vertices):
        rig = cameras if shared else cameras[n]
        image, s, w = unwrap_frame(frame, texel_map, photos[n], rig, **options)
        images.append(image)
        seen.append(s)
        weight.append(w)
    return ShapeFreeTextures(images=np.stack(images), seen=np.stack(seen), weight=np.stack(weight))
