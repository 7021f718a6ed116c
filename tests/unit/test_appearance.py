"""Shape-free texture unwrapping against analytic photos of a textured plane and an occluder."""

import numpy as np
import pytest

from conformation.appearance.unwrap import (as_float_image, depth_map, fill_unseen, rasterise_uv, shape_free_textures,
                                     unwrap_frame)
from conformation.appearance.cameras import CalibratedCamera, from_runtime_camera
from conformation.speaker.settings import BuildError
from runtime.camera import Camera

OCCLUDER_Z, OCCLUDER_HALF = 20.0, 10.0
PLANE_HALF = 50.0


def grid(n, half, z, u_range, v_range):
    """A square grid mesh in the plane z, CCW seen from +z, with uv spanning the given ranges."""
    s = np.linspace(-half, half, n)
    x, y = np.meshgrid(s, s, indexing="xy")
    vertices = np.c_[x.ravel(), y.ravel(), np.full(n * n, z)]
    uv = np.c_[u_range[0] + (x.ravel() + half) / (2 * half) * (u_range[1] - u_range[0]),
               v_range[0] + (y.ravel() + half) / (2 * half) * (v_range[1] - v_range[0])]
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            faces += [(a, b, d), (a, d, c)]
    return vertices, np.asarray(faces), uv


def scene():
    """A plane (uv u in [0, 0.5]) and, 20 mm in front of it, a small square (uv in a corner)."""
    pv, pf, puv = grid(21, PLANE_HALF, 0.0, (0.0, 0.5), (0.0, 1.0))
    ov, of, ouv = grid(3, OCCLUDER_HALF, OCCLUDER_Z, (0.6, 0.9), (0.2, 0.5))
    return np.r_[pv, ov], np.r_[pf, of + len(pv)], np.r_[puv, ouv]


def pattern(x, y):
    """The plane's colour at (x, y) mm: smooth, a different phase per channel."""
    return np.stack([0.5 + 0.3 * np.sin(x / 7.0 + k) * np.cos(y / 9.0 - k) for k in range(3)], axis=-1)


def photo(camera, *, occluder=True):
    """Ray-cast photo of the scene: the occluder is grey 0.1, the background black."""
    width, height = camera.size
    rows, cols = np.mgrid[0:height, 0:width]
    pixels = np.c_[cols.ravel(), rows.ravel()].astype(float)
    rays = np.c_[camera.pixels_to_normalised(pixels), np.ones(len(pixels))] @ camera.R   # world directions
    centre = camera.center
    image = np.zeros((len(pixels), 3))
    hit_plane = centre + rays * (-centre[2] / rays[:, 2])[:, None]
    on_plane = np.all(np.abs(hit_plane[:, :2]) <= PLANE_HALF, axis=1)
    image[on_plane] = pattern(hit_plane[on_plane, 0], hit_plane[on_plane, 1])
    if occluder:
        hit = centre + rays * ((OCCLUDER_Z - centre[2]) / rays[:, 2])[:, None]
        image[np.all(np.abs(hit[:, :2]) <= OCCLUDER_HALF, axis=1)] = 0.1
    return image.reshape(height, width, 3).astype(np.float32)


def front_camera(size=(200, 200)):
    return from_runtime_camera(Camera(eye=(0.0, 0.0, 300.0), target=(0.0, 0.0, 0.0), fov_y=30.0), size, name="front")


def test_rasterise_uv_covers_the_atlas_and_interpolates_texel_centres():
    vertices, faces, uv = grid(5, 1.0, 0.0, (0.0, 1.0), (0.0, 1.0))
    texel_map = rasterise_uv(uv, faces, (16, 8))
    assert texel_map.covered.all()
    rows, cols = np.divmod(texel_map.texels, 16)
    expected = np.c_[(cols + 0.5) / 16, 1.0 - (rows + 0.5) / 8]
    np.testing.assert_allclose(texel_map.interpolate(uv), expected, atol=1e-12)


def test_depth_map_holds_the_nearest_surface():
    vertices, faces, _ = scene()
    camera = front_camera()
    zbuf = depth_map(vertices, faces, camera)
    centre, corner = zbuf[100, 100], zbuf[100, 150]
    assert centre == pytest.approx(300.0 - OCCLUDER_Z, abs=1e-6)      # the occluder is in front
    assert corner == pytest.approx(300.0, abs=1e-6)                    # plane only
    assert np.isinf(zbuf[0, 0])                                        # background


def test_fill_unseen_keeps_known_texels_and_fills_from_neighbours():
    rng = np.random.default_rng(0)
    image = rng.uniform(size=(37, 50, 3))
    known = rng.uniform(size=(37, 50)) < 0.3
    filled = fill_unseen(np.where(known[..., None], image, 0.0), known)
    np.testing.assert_array_equal(filled[known], image[known])
    assert filled.min() >= image[known].min() and filled.max() <= image[known].max()
    constant = fill_unseen(np.where(known[..., None], 0.25, 0.0), known)
    np.testing.assert_allclose(constant, 0.25)
    with pytest.raises(ValueError, match="no known texel"):
        fill_unseen(image, np.zeros((37, 50), bool))


def plane_texels(texel_map, vertices):
    """Plane texels (u < 0.5) and their 3D points."""
    points = texel_map.interpolate(vertices)
    rows, cols = np.divmod(texel_map.texels, texel_map.size[0])
    on_plane = np.abs(points[:, 2]) < 1e-9
    return rows[on_plane], cols[on_plane], points[on_plane]


def test_unwrap_recovers_the_plane_and_hides_what_the_occluder_covers():
    vertices, faces, uv = scene()
    camera = front_camera()
    texel_map = rasterise_uv(uv, faces, (64, 64))
    image, seen, weight = unwrap_frame(vertices, texel_map, [photo(camera)], [camera])
    rows, cols, points = plane_texels(texel_map, vertices)
    # Analytic visibility: the segment to the camera centre crosses z = 20 inside the square?
    shrink = 1.0 - OCCLUDER_Z / camera.center[2]
    reach = np.abs(points[:, :2] * shrink).max(axis=1)
    hidden, visible = reach < OCCLUDER_HALF - 1.5, reach > OCCLUDER_HALF + 1.5
    assert not seen[rows[hidden], cols[hidden]].any()
    assert seen[rows[visible], cols[visible]].all()
    err = np.abs(image[rows[visible], cols[visible]] - pattern(points[visible, 0], points[visible, 1]))
    assert err.max() < 0.01
    # The occluder's own texels are seen head-on and are its grey.
    occluder = np.abs(texel_map.interpolate(vertices)[:, 2] - OCCLUDER_Z) < 1e-9
    r, c = np.divmod(texel_map.texels[occluder], 64)
    inner = (np.abs(texel_map.interpolate(vertices)[occluder, :2]) < OCCLUDER_HALF - 1.0).all(axis=1)
    np.testing.assert_allclose(image[r[inner], c[inner]], 0.1, atol=1e-6)
    # Unseen texels are filled, never left black, and weigh 0.
    assert image[rows[hidden], cols[hidden]].min() > 0.15
    assert np.all(weight[rows[hidden], cols[hidden]] == 0)


def test_two_cameras_with_lens_distortion_fill_each_others_hidden_texels():
    vertices, faces, uv = scene()
    front = front_camera()
    side_view = from_runtime_camera(Camera(eye=(170.0, 0.0, 250.0), target=(0.0, 0.0, 0.0), fov_y=32.0), (200, 200))
    side = CalibratedCamera(K=side_view.K, R=side_view.R, t=side_view.t, size=side_view.size,
                            distortion=[-0.12, 0.03, 0.001, -0.001, 0.0], name="side")
    photos = [photo(front), (photo(side) * 65535).astype(np.uint16)]    # any bit depth
    result = shape_free_textures(vertices[None], faces, uv, [photos], [front, side], size=(64, 64))
    texel_map = rasterise_uv(uv, faces, (64, 64))
    rows, cols, points = plane_texels(texel_map, vertices)
    # Texels the front camera cannot see behind the occluder, the side camera sees.
    shrink = 1.0 - OCCLUDER_Z / front.center[2]
    behind = np.abs(points[:, :2] * shrink).max(axis=1) < OCCLUDER_HALF - 1.5
    # Where the segment from a plane point to the side camera crosses z = 20.
    crossing = points[:, :2] + OCCLUDER_Z * (side.center - points)[:, :2] / side.center[2]
    side_shadow = np.abs(crossing).max(axis=1) < OCCLUDER_HALF + 2.0
    check = behind & ~side_shadow
    assert check.sum() > 20
    assert result.seen[0, rows[check], cols[check]].all()
    interior = np.abs(points[:, :2]).max(axis=1) < PLANE_HALF - 3.0
    good = interior & result.seen[0, rows, cols] & (np.abs(points[:, :2] * shrink).max(axis=1) > OCCLUDER_HALF + 2)
    err = np.abs(result.images[0, rows[good], cols[good]] - pattern(points[good, 0], points[good, 1]))
    assert err.max() < 0.02


def test_photo_errors_name_the_camera_and_size():
    vertices, faces, uv = scene()
    texel_map = rasterise_uv(uv, faces, (32, 32))
    with pytest.raises(BuildError, match=r"^photo: size: expected 200x200 pixels \(camera 'front' .*found 100x100"):
        unwrap_frame(vertices, texel_map, [np.zeros((100, 100, 3), np.uint8)], [front_camera()])
    with pytest.raises(BuildError, match="NaN"):
        as_float_image(np.full((4, 4, 3), np.nan, np.float32))


def test_photos_written_to_disk_unwrap_like_the_arrays(tmp_path):
    import json

    from conformation.appearance.cameras import read_cameras
    from conformation.phantom.photos import PhotoSession, write_photo_session

    vertices, faces, uv = scene()
    camera = front_camera()
    image = photo(camera)
    session = PhotoSession(alpha=np.zeros((1, 6)), labels=["u"], vertices=vertices[None], cameras=[camera],
                           photos=image[None, None], lit=np.zeros((1, 1) + image.shape, np.uint8),
                           textures=np.zeros((1, 64, 64, 3), np.float32), face=np.zeros((64, 64), bool))
    index = json.loads(write_photo_session(tmp_path, session, frame_indices=[7]).read_text())
    entry = index["frames"][0]
    assert entry["frame"] == 7 and entry["label"] == "u"
    cameras = read_cameras(tmp_path / index["cameras"])
    texel_map = rasterise_uv(uv, faces, (64, 64))
    from_files, seen_f, _ = unwrap_frame(vertices, texel_map, [tmp_path / p for p in entry["photos"]], cameras)
    from_arrays, seen_a, _ = unwrap_frame(vertices, texel_map, [image], [camera])
    np.testing.assert_array_equal(seen_f, seen_a)
    np.testing.assert_allclose(from_files, from_arrays, atol=2.0 / 65535)     # 16-bit PNG
    # Any bit depth OpenImageIO reads: an 8-bit copy gives the same texture to 8-bit precision.
    from render.images import write_image

    write_image(tmp_path / "eight.png", np.rint(image * 255).astype(np.uint8))
    eight, _, _ = unwrap_frame(vertices, texel_map, [tmp_path / "eight.png"], cameras)
    np.testing.assert_allclose(eight, from_arrays, atol=0.6 / 255)
