"""The GPU renderer against the numpy model (known answers) and basic image sanity."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from runtime.geometry import model
from runtime.renderer import Renderer

pytestmark = pytest.mark.gl

BACKGROUND = (51 / 255, 102 / 255, 153 / 255)  # exact in uint8: (51, 102, 153)
BACKGROUND_U8 = np.array([51, 102, 153], dtype=np.uint8)


def head_size(package):
    return float(np.linalg.norm(package.mean.max(axis=0) - package.mean.min(axis=0)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gpu_articulation_equals_model(make_renderer, package, seed):
    alpha = np.random.default_rng(seed).uniform(-3, 3, size=6)
    renderer = make_renderer(package, size=(16, 16))
    positions, normals = renderer.articulate(alpha)
    expected = model.articulate(package.mean, package.basis, alpha)
    assert np.abs(positions - expected).max() <= 1e-5 * head_size(package)
    expected_normals = model.vertex_normals(expected, package.faces)
    assert np.abs(normals - expected_normals).max() <= 1e-4


def test_gpu_articulation_sees_alpha(make_renderer, package):
    # Guards the test above against a shader that ignores alpha on both paths.
    renderer = make_renderer(package, size=(16, 16))
    rest, _ = renderer.articulate(np.zeros(6))
    opened, _ = renderer.articulate({"jaw_open": 2.0})
    moved = np.abs(opened - rest).max(axis=1)
    assert moved.max() > 10.0
    assert np.all(moved[package.mean[:, 1] > -20.0] == 0.0)


@pytest.mark.parametrize("blending", ["per_texel", "per_fragment"])
@pytest.mark.parametrize("fixture", ["package", "linear_package"])
def test_blended_texture_equals_model(make_renderer, request, fixture, blending):
    pkg = request.getfixturevalue(fixture)
    renderer = make_renderer(pkg, size=(16, 16), texture_blending=blending)
    assert renderer.texture_blending == blending
    channels = pkg.textures.images.shape[-1]
    for seed in range(3):
        alpha = np.random.default_rng(seed).uniform(-2, 2, size=6)
        weights = model.texture_weights(pkg.textures.weights, alpha, pkg.textures.mode)
        expected = model.blend_textures(pkg.textures.images, weights)
        got = renderer.blended_texture(alpha)[..., :channels]
        assert got.shape == expected.shape
        assert np.abs(got - expected).max() <= 1 / 255 + 1e-4


def test_front_preset_frames_the_head(make_renderer, package):
    renderer = make_renderer(package, size=(128, 128), background=BACKGROUND)
    image = renderer.render(np.zeros(6))
    head = np.any(image != BACKGROUND_U8, axis=-1)
    # A sphere framed to ~90 % of the height covers ~pi/4 * 0.9^2 ~ 0.6 of the frame at most.
    assert 0.3 < head.mean() < 0.75
    rows, cols = np.nonzero(head)
    # Centred: the silhouette's bounding box is symmetric within two pixels.
    assert abs((rows.min() + rows.max()) / 2 - 63.5) <= 6  # the jaw range shifts the framing
    assert abs((cols.min() + cols.max()) / 2 - 63.5) <= 2
    # Corners are exactly the background colour.
    for corner in (image[0, 0], image[0, -1], image[-1, 0], image[-1, -1]):
        np.testing.assert_array_equal(corner, BACKGROUND_U8)


def test_presets_differ_and_profile_shows_the_jaw_forward(make_renderer, plain_package):
    images = {}
    for name in ("front", "three_quarter", "profile"):
        renderer = make_renderer(plain_package, size=(96, 96), camera=name)
        images[name] = renderer.render({"jaw_open": 3.0})
    assert np.any(images["front"] != images["three_quarter"])
    # Profile from the subject's left (+x): forward (+z) is image left. The jaw moves down and
    # forward, so the lowest head row reaches further left than right of the image centre.
    head = images["profile"].any(axis=-1)
    rows, cols = np.nonzero(head)
    bottom = cols[rows >= rows.max() - 4]
    assert bottom.mean() < 47.5


def test_transparent_background(make_renderer, package):
    renderer = make_renderer(package, size=(64, 64), transparent=True)
    image = renderer.render(np.zeros(6))
    assert image.shape == (64, 64, 4)
    assert np.all(image[0, :] == 0) and np.all(image[:, 0] == 0)
    assert image[32, 32, 3] == 255
    assert 0.3 < (image[..., 3] > 0).mean() < 0.75


def test_rgba_background(make_renderer, package):
    renderer = make_renderer(package, size=(32, 32), background=BACKGROUND + (102 / 255,))
    image = renderer.render(np.zeros(6))
    np.testing.assert_array_equal(image[0, 0], [51, 102, 153, 102])


def test_jaw_open_changes_lower_face_only(make_renderer, plain_package):
    renderer = make_renderer(plain_package, size=(128, 128))
    rest = renderer.render(np.zeros(6))
    opened = renderer.render({"jaw_open": 2.0})
    changed = np.any(rest != opened, axis=-1)
    rows = np.nonzero(changed.any(axis=1))[0]
    assert rows.size > 0
    # jaw_open moves only y < -20 mm (the lower ~40 % of the sphere): the top half is untouched,
    # the change lies in the lower half.
    assert not changed[:64].any()
    assert changed[64:].sum() > 100


def test_render_is_deterministic(make_renderer, package):
    renderer = make_renderer(package, size=(96, 64))
    alpha = np.random.default_rng(5).normal(size=6)
    first = renderer.render(alpha)
    out = np.zeros_like(first)
    second = renderer.render(alpha, out=out)
    assert second is out
    np.testing.assert_array_equal(first, second)
    assert first.shape == (64, 96, 3)


@pytest.mark.parametrize("blending", ["per_texel", "per_fragment"])
def test_texture_weights_change_the_colour(make_renderer, package, blending):
    renderer = make_renderer(package, size=(64, 64), texture_blending=blending)
    a = renderer.render({"lip_round": 2.0})
    b = renderer.render({"lip_open": 2.0})
    centre = (slice(24, 40), slice(24, 40))
    # lip_round weights the green key texture, lip_open the blue one.
    assert a[centre][..., 1].mean() > b[centre][..., 1].mean() + 5
    assert b[centre][..., 2].mean() > a[centre][..., 2].mean() + 5


def test_draw_into_host_framebuffer_equals_render(gl_context, make_renderer, package):
    renderer = make_renderer(package, size=(80, 60), samples=4)
    alpha = np.random.default_rng(7).normal(size=6)
    expected = renderer.render(alpha)
    host = gl_context.simple_framebuffer((80, 60), components=3, samples=4)
    resolved = gl_context.simple_framebuffer((80, 60), components=3)
    try:
        renderer.draw(alpha, framebuffer=host)
        # A host binds its own framebuffer around the blit: moderngl's blit re-binds what is
        # bound, and re-binding OSMesa's single-buffered framebuffer 0 there is GL_INVALID_ENUM.
        resolved.use()
        gl_context.copy_framebuffer(resolved, host)
        image = np.frombuffer(resolved.read(components=3), dtype=np.uint8).reshape(60, 80, 3)[::-1]
    finally:
        for fbo in (host, resolved):
            for attachment in (*fbo.color_attachments, fbo.depth_attachment):
                attachment.release()
            fbo.release()
    np.testing.assert_array_equal(image, expected)


def test_msaa_smooths_edges(make_renderer, plain_package):
    aliased = make_renderer(plain_package, size=(64, 64), samples=0).render(np.zeros(6))
    smooth = make_renderer(plain_package, size=(64, 64), samples=4).render(np.zeros(6))
    # Edge pixels of the 4x image take intermediate values that the 1x image lacks.
    grey_levels = lambda img: len(np.unique(img[..., 0][(img[..., 0] > 0) & (img[..., 0] < 40)]))  # noqa: E731
    assert grey_levels(smooth) > grey_levels(aliased)


def test_own_context_renderer(own_context_renderer):
    image = own_context_renderer.render(np.zeros(6))
    assert image.shape == (64, 64, 3)
    assert 0.3 < image.any(axis=-1).mean() < 0.75


def test_bad_input_is_refused(make_renderer, package):
    renderer = make_renderer(package, size=(16, 16))
    with pytest.raises(ValueError, match="shape"):
        renderer.render(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        renderer.render(np.full(6, np.nan))
    with pytest.raises(ValueError, match="unknown parameter 'smile'"):
        renderer.render({"smile": 1.0})
    with pytest.raises(ValueError, match="out must be"):
        renderer.render(np.zeros(6), out=np.zeros((16, 16, 4), np.uint8))
    with pytest.raises(ValueError, match="exclusive"):
        Renderer(package, transparent=True, background=(1, 1, 1))


def test_released_renderer_refuses_work(make_renderer, package):
    renderer = make_renderer(package, size=(16, 16))
    renderer.release()
    renderer.release()  # idempotent
    with pytest.raises(RuntimeError, match="released"):
        renderer.render(np.zeros(6))


def test_blending_paths_agree(make_renderer, package):
    alpha = np.random.default_rng(9).normal(size=6)
    per_texel = make_renderer(package, size=(96, 96), texture_blending="per_texel").render(alpha)
    per_fragment = make_renderer(package, size=(96, 96), texture_blending="per_fragment").render(alpha)
    # Same geometry and weights; the albedo texture's 8-bit rounding differs everywhere (<= 1
    # level after lighting, up to a few), filtering only near the silhouette (per_fragment
    # uses the source mipmaps where the sphere is seen at a grazing angle; this image has more
    # pixels than the texture has texels, so the albedo texture has none).
    difference = np.abs(per_texel.astype(int) - per_fragment.astype(int)).max(axis=-1)
    assert np.mean(difference > 4) < 0.02
    assert difference.mean() < 0.5
    assert difference.max() <= 32


def test_auto_blending_choice(make_renderer, package):
    # 64 x 32 texels: a 16 x 16 image blends per fragment, a 64 x 64 image per texel.
    assert make_renderer(package, size=(16, 16)).texture_blending == "per_fragment"
    assert make_renderer(package, size=(64, 64)).texture_blending == "per_texel"
    assert make_renderer(dataclasses.replace(package, textures=None), size=(16, 16)).texture_blending == "none"


def test_culling_does_not_change_a_closed_head(make_renderer, package):
    alpha = np.random.default_rng(11).normal(size=6)
    culled = make_renderer(package, size=(96, 96)).render(alpha)
    both = make_renderer(package, size=(96, 96), cull_back_faces=False).render(alpha)
    # The sphere is closed: back faces are always behind front faces.
    assert np.mean(np.any(culled != both, axis=-1)) < 0.002


def test_backends_agree(make_own_renderer, package):
    egl = make_own_renderer(package, "egl", size=(64, 64))
    osmesa = make_own_renderer(package, "osmesa", size=(64, 64))
    alpha = np.random.default_rng(12).normal(size=6)
    a, b = egl.render(alpha), osmesa.render(alpha)
    with egl.ctx:
        egl_name = egl.ctx.info["GL_RENDERER"]
    with osmesa.ctx:
        osmesa_name = osmesa.ctx.info["GL_RENDERER"]
    if egl_name == osmesa_name:
        # The same rasteriser behind both window-system layers: the same bits.
        np.testing.assert_array_equal(a, b)
    else:
        assert np.mean(np.any(a != b, axis=-1)) < 0.05


def _patched(package, mode):
    """The sphere with layers equal to layer 0 (convex) or zero (linear) outside one patch.

    The patch, u in [0.4, 0.6] and v in [0.3, 0.5], faces the front camera (u = 0.5 is +z).
    """
    from runtime.package import Textures

    images = package.textures.images.copy()
    _, height, width, _ = images.shape
    rows = slice(int(0.5 * height), int(0.7 * height))  # row = (1 - v) * H
    cols = slice(int(0.4 * width), int(0.6 * width))
    patch = np.zeros((height, width), bool)
    patch[rows, cols] = True
    if mode == "convex":
        images[1:, ~patch] = images[0, ~patch]
    else:
        images[1:, ~patch] = 0
    return dataclasses.replace(package, textures=Textures(mode, images, package.textures.weights)), patch


@pytest.mark.parametrize("fixture, mode", [("package", "convex"), ("linear_package", "linear")])
def test_single_layer_triangles_draw_the_same_image_as_full_blending(make_renderer, request, fixture, mode):
    package, _ = _patched(request.getfixturevalue(fixture), mode)
    alpha = np.array([0.5, 1.0, 1.5, -0.5, 0.3, 0.2])
    fast = make_renderer(package, size=(96, 96), texture_blending="per_fragment")
    image = fast.render(alpha)
    (state,) = fast._view_cache.values()
    n_same, n_zero, n_blend = state.groups
    # Not vacuous: many triangles take one sample (this 64 x 32 texture is small against the
    # filter padding of a few texels), the patch's take K.
    assert (n_zero if mode == "linear" else n_same) > len(package.faces) // 4 and n_blend > 0
    reference = make_renderer(package, size=(96, 96), texture_blending="per_fragment")
    reference._single_program = None  # every triangle samples all K layers
    expected = reference.render(alpha)
    difference = np.abs(image.astype(int) - expected.astype(int))
    assert difference.max() <= 1  # float rounding of sum_k w_k T0 vs (sum_k w_k) T0 only
    # ... and the patch is drawn with its own colours (the weights matter there).
    assert np.abs(fast.render(-alpha).astype(int) - image.astype(int)).max() > 10


def test_triangles_over_differing_texels_sample_every_layer(make_renderer, package):
    patched, patch = _patched(package, "convex")
    renderer = make_renderer(patched, size=(96, 96), texture_blending="per_fragment")
    camera = renderer.camera
    indices, (n_same, n_zero, n_blend) = renderer._classify_faces(
        camera.projection_matrix(1.0) @ camera.view_matrix(), (96, 96))
    order = np.frombuffer(indices, np.int32).reshape(-1, 3)
    single = order[: n_same + n_zero]
    height, width = patch.shape
    uv = patched.uv[single]  # (n, 3, 2)
    cols = (uv[..., 0] * width).astype(int).clip(0, width - 1)
    rows = ((1.0 - uv[..., 1]) * height).astype(int).clip(0, height - 1)
    # No single-layer triangle has a corner on the patch (its UV box is padded beyond that).
    assert not patch[rows, cols].any()
    assert sorted(map(tuple, order)) == sorted(map(tuple, patched.faces))  # a permutation


@pytest.mark.parametrize("fixture, mode", [("package", "convex"), ("linear_package", "linear")])
def test_per_texel_reblending_only_the_differing_tiles_equals_a_full_blend(make_renderer, request, fixture, mode):
    from runtime.package import Textures

    source = request.getfixturevalue(fixture)
    # 4x larger texture (256 x 128): 8 x 4 tiles of 32 texels, the patch covers a few.
    big = source.textures.images.repeat(4, axis=1).repeat(4, axis=2)
    package, _ = _patched(dataclasses.replace(source, textures=Textures(mode, big, source.textures.weights)), mode)
    first, second = np.array([0.5, 1.0, 1.5, -0.5, 0.3, 0.2]), np.array([-1.0, -0.5, 0.5, 1.0, -0.2, 0.4])
    renderer = make_renderer(package, size=(96, 96), texture_blending="per_texel")
    renderer.render(first)
    assert renderer._tile_vao is not None and 0 < renderer._n_dirty_tiles < 32
    partial = renderer.render(second)  # re-blends the dirty tiles only
    fresh = make_renderer(package, size=(96, 96), texture_blending="per_texel").render(second)
    assert np.abs(partial.astype(int) - fresh.astype(int)).max() <= 1
    assert np.abs(partial.astype(int) - renderer.render(first).astype(int)).max() > 10  # the patch changed
