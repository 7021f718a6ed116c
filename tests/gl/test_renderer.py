"""The GPU renderer against the numpy model (known answers) and basic image sanity."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from runtime import model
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
