"""Texture models: the linear model recovers linear textures, the convex model its keys and blend."""

import numpy as np
import pytest

from conformation.appearance.texture_models import (fit_convex, fit_linear, fit_texture_model, generic_textures, predict, psnr)
from runtime.geometry.model import blend_textures, texture_weights

H, W = 12, 16
# Raw key weights on [1, jaw_open, lip_round, lip_open]: the barycentric coordinates of
# (round, open) in the triangle [u] = (1, 0), [S] = (1, 1), [i] = (0, 1); clamped beyond it.
TRUE_WT = np.array([[1.0, 0.0, 0.0, -1.0], [-1.0, 0.0, 1.0, 1.0], [1.0, 0.0, -1.0, 0.0]])
KEY_POSES = np.array([[0.3, 1.0, 0.0], [0.5, 1.0, 1.0], [-0.2, 0.0, 1.0]])


def smooth_images(rng, n, c=3):
    u, v = np.meshgrid(np.linspace(0, 1, W), np.linspace(0, 1, H))
    return np.stack([np.stack([0.5 + 0.2 * np.sin(rng.uniform(1, 6) * u + rng.uniform(0, 6) * v + rng.uniform(0, 6))
                               for _ in range(c)], axis=-1) for _ in range(n)])


def test_linear_model_recovers_linear_textures():
    rng = np.random.default_rng(0)
    truth = smooth_images(rng, 7)
    truth[1:] -= 0.5                           # signed basis textures
    truth[1:] *= 0.1
    alpha = rng.normal(size=(20, 6))
    frames = np.einsum("nk,khwc->nhwc", np.c_[np.ones(20), alpha], truth)
    model = fit_linear(frames, alpha)
    assert model.mode == "linear" and model.images.dtype == np.float16 and model.images.shape == (7, H, W, 3)
    np.testing.assert_allclose(model.images, truth, atol=1e-3)          # float16 storage
    np.testing.assert_array_equal(model.weights, np.eye(7))
    held_out = rng.normal(size=6)
    expected = np.clip(np.einsum("k,khwc->hwc", np.r_[1.0, held_out], truth), 0, 1)
    assert psnr(predict(model, held_out), expected) > 50.0
    # predict is the runtime's blend of the same images and weights.
    np.testing.assert_array_equal(predict(model, held_out), blend_textures(
        model.images, texture_weights(model.weights, held_out, "linear")))


def test_linear_model_needs_enough_frames_that_span_alpha():
    rng = np.random.default_rng(1)
    with pytest.raises(ValueError, match="at least P \\+ 1 = 7 frames"):
        fit_linear(smooth_images(rng, 5), rng.normal(size=(5, 6)))
    alpha = rng.normal(size=(10, 6))
    alpha[:, 3] = 0.0
    with pytest.raises(ValueError, match="rank-deficient"):
        fit_linear(smooth_images(rng, 10), alpha)


def convex_session(rng, n_random, keys=None):
    keys = np.rint(smooth_images(rng, 3) * 255) / 255 if keys is None else keys
    # (round, open) in and a little beyond the triangle (where the runtime clamps weights).
    lips = rng.uniform(0.0, 1.2, (4 * n_random, 2))
    lips = lips[lips.sum(axis=1) >= 1.0][:n_random]
    alpha = np.r_[KEY_POSES, np.c_[rng.normal(size=len(lips)), lips]]
    w = texture_weights(TRUE_WT, alpha, "convex")
    frames = np.einsum("nk,khwc->nhwc", w, keys)
    return keys, alpha, frames


def test_convex_model_takes_keys_from_labels_and_tracks_the_frames():
    rng = np.random.default_rng(2)
    keys, alpha, frames = convex_session(rng, 30)
    labels = ["u", "S", "i"] + [""] * (len(alpha) - 3)
    model = fit_convex(frames, alpha, labels=labels)
    assert model.mode == "convex" and model.images.dtype == np.uint8 and model.weights.shape == (3, 4)
    np.testing.assert_allclose(model.images / 255.0, keys, atol=0.5 / 255)
    _, test_alpha, test_frames = convex_session(np.random.default_rng(3), 10, keys)
    for a, frame in zip(test_alpha, test_frames):
        assert psnr(predict(model, a), frame) > 40.0


def test_convex_model_without_labels_uses_the_lip_extremes():
    rng = np.random.default_rng(4)
    keys, alpha, frames = convex_session(rng, 30)
    model = fit_convex(frames, alpha, n_extreme=2)
    r, o = alpha[:, 1], alpha[:, 2]
    for k, score in enumerate((r - o, r + o, o - r)):
        top = np.argsort(-score)[:2]
        np.testing.assert_allclose(model.images[k] / 255.0, frames[top].mean(axis=0), atol=0.5 / 255)
    with pytest.raises(ValueError, match="no frame labelled"):
        fit_convex(frames, alpha, labels=["u"] * len(alpha))


def test_builder_entry_point_dispatches_and_falls_back_to_the_generic_texture():
    rng = np.random.default_rng(5)
    frames, alpha = smooth_images(rng, 9), rng.normal(size=(9, 6))
    assert fit_texture_model("none", frames, alpha) is None
    assert fit_texture_model("linear", frames, alpha).images.shape[0] == 7
    generic = (smooth_images(rng, 1)[0] * 255).astype(np.uint8)
    # 'none' keeps the generic texture, static.
    assert fit_texture_model("none", frames, alpha, generic=generic).images.shape[0] == 1
    textures = fit_texture_model("convex", None, None, generic=generic)
    assert textures.mode == "linear" and textures.weights.tolist() == [[1, 0, 0, 0, 0, 0, 0]]
    np.testing.assert_allclose(predict(textures, rng.normal(size=6)), generic / 255.0, atol=1e-12)
    assert fit_texture_model("linear", None, None) is None
    assert generic_textures(generic.astype(np.float64) / 255, 6).images.dtype == np.float16
    with pytest.raises(ValueError, match="texture model must be one of"):
        fit_texture_model("pca", frames, alpha)


def test_psnr_known_values():
    a = np.zeros((4, 4, 3))
    assert psnr(a, a + 0.1) == pytest.approx(20.0)
    mask = np.zeros((4, 4), bool)
    mask[0, 0] = True
    b = a.copy()
    b[1:, :] = 1.0
    assert psnr(a, b, mask) == np.inf
