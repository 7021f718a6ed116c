"""Texture models: how a speaker's skin texture changes with the articulation (method 3.2).

Both models are what the runtime blends (:func:`runtime.geometry.model.texture_weights`,
:func:`runtime.geometry.model.blend_textures`): ``w = Wt @ [1, alpha]``, ``T(alpha) = sum_k w_k T_k``.

``linear`` (K = P + 1 = 7)
    ``T(alpha) = T0 + sum_k alpha_k T_k``, fitted per texel by least squares over the frames'
    shape-free textures; ``Wt`` is the identity. T_k are signed, so images are float16.
``convex`` (K = 3)
    Three key textures: rounded lips closed ([u]), rounded open ([S]), spread open ([i]),
    each the mean shape-free texture of the frames labelled with that key (or, without labels,
    of the frames at the extremes of lip_round +- lip_open); ``Wt`` (3, P + 1) is fitted so that
    the runtime's clamped, normalised blend tracks the frames' textures (least squares on the
    texture error, computed through the keys' Gram matrix, so each evaluation costs O(N K^2)).

Without photos (or with model 'none') the generic mesh's own texture becomes T0 of a static,
one-texture linear model (:func:`generic_textures`); without that texture either, no textures.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

from runtime.geometry.model import blend_textures, texture_weights
from runtime.package import Textures

__all__ = ["TEXTURE_MODELS", "KEY_NAMES", "DEFAULT_KEY_LABELS", "fit_linear", "fit_convex",
           "generic_textures", "fit_texture_model", "psnr", "predict"]

#: Choices of ``talkinghead build --texture-model``.
TEXTURE_MODELS = ("linear", "convex", "none")
KEY_NAMES = ("rounded-closed", "rounded-open", "spread-open")
#: Frame labels that select each key (visemes, SAMPA-like).
DEFAULT_KEY_LABELS = {"rounded-closed": ("u", "w", "y"), "rounded-open": ("S", "sh", "Z", "o"),
                      "spread-open": ("i", "e", "E")}
# Columns of alpha used to pick keys without labels (default parameter order).
_LIP_ROUND, _LIP_OPEN = 1, 2


def _check(textures, alpha):
    textures = np.asarray(textures)
    alpha = np.asarray(alpha, dtype=np.float64)
    if textures.ndim != 4 or textures.shape[3] not in (1, 3, 4):
        raise ValueError(f"textures must be (N, H, W, C), got {textures.shape}")
    if alpha.ndim != 2 or alpha.shape[0] != textures.shape[0]:
        raise ValueError(f"alpha must be (N={textures.shape[0]}, P), got {alpha.shape}")
    if not np.all(np.isfinite(alpha)):
        raise ValueError("alpha contains NaN or inf")
    return textures, alpha


def _flat(textures, mask):
    """(N, H, W, C) -> (N, D) float64 over the masked texels (all when mask is None)."""
    textures = np.asarray(textures)
    scale = 1.0 / 255.0 if textures.dtype == np.uint8 else 1.0
    if mask is None:
        return textures.reshape(len(textures), -1).astype(np.float64) * scale
    return textures[:, np.asarray(mask, bool)].reshape(len(textures), -1).astype(np.float64) * scale


def fit_linear(textures, alpha):
    """Linear texture model ``T0 + sum_k alpha_k T_k`` fitted per texel by least squares.

    Parameters
    ----------
    textures : (N, H, W, C) float array in [0, 1] (or uint8)
        Shape-free textures of N >= P + 1 frames.
    alpha : (N, P) float array
        The frames' articulation parameters, SD units.

    Returns
    -------
    runtime.package.Textures
        mode 'linear', images (P + 1, H, W, C) float16 (T0 first), weights the identity.
    """
    textures, alpha = _check(textures, alpha)
    n, p = alpha.shape
    if n < p + 1:
        raise ValueError(f"the linear texture model needs at least P + 1 = {p + 1} frames, got {n}")
    design = np.c_[np.ones(n), alpha]
    if np.linalg.matrix_rank(design) < p + 1:
        raise ValueError("the frames' alpha do not span the parameter space (rank-deficient [1, alpha])")
    # coef[k, d] minimises sum_n (sum_k design[n, k] coef[k, d] - T[n, d])^2 for every texel d.
    # Blocks of rows keep the float64 working set small (N 1024^2 textures are GBs in float64).
    solve = np.linalg.pinv(design)
    scale = 1.0 / 255.0 if textures.dtype == np.uint8 else 1.0
    images = np.empty((p + 1,) + textures.shape[1:], np.float16)
    for start in range(0, textures.shape[1], 64):
        block = textures[:, start:start + 64]
        coef = solve @ (block.reshape(n, -1).astype(np.float64) * scale)
        images[:, start:start + 64] = coef.reshape((p + 1,) + block.shape[1:])
    return Textures(mode="linear", images=images, weights=np.eye(p + 1))


def _key_frames(alpha, labels, key_labels, n_extreme):
    """Indices of the frames that make each key texture."""
    n = len(alpha)
    if labels is not None:
        if len(labels) != n:
            raise ValueError(f"{len(labels)} labels for {n} frames")
        chosen = []
        for key in KEY_NAMES:
            names = set(key_labels[key])
            idx = [i for i, label in enumerate(labels) if label in names]
            if not idx:
                raise ValueError(f"no frame labelled {sorted(names)} for the {key!r} key texture "
                                 f"(labels found: {sorted(set(l for l in labels if l))})")
            chosen.append(np.asarray(idx))
        return chosen
    if alpha.shape[1] <= _LIP_OPEN:
        raise ValueError("choosing key frames without labels needs lip_round and lip_open (P >= 3)")
    r, o = alpha[:, _LIP_ROUND], alpha[:, _LIP_OPEN]
    scores = (r - o, r + o, o - r)        # rounded-closed, rounded-open, spread-open
    m = max(1, min(n_extreme, n))
    return [np.argsort(-s, kind="stable")[:m] for s in scores]


def fit_convex(textures, alpha, *, labels=None, key_labels=None, n_extreme=3, mask=None):
    """Three key textures and the affine weights whose convex blend tracks the frames.

    Parameters
    ----------
    textures : (N, H, W, C) float array in [0, 1] (or uint8)
    alpha : (N, P) float array, SD units
    labels : sequence of N str, optional
        Frame labels (visemes); a key is the mean of the frames labelled as in ``key_labels``.
        Without labels a key is the mean of the ``n_extreme`` frames at its extreme of
        ``lip_round - lip_open`` ([u]), ``lip_round + lip_open`` ([S]), ``lip_open - lip_round``
        ([i]).
    key_labels : dict, optional
        Key name -> labels (default :data:`DEFAULT_KEY_LABELS`).
    n_extreme : int
    mask : (H, W) bool, optional
        Texels the weight fit looks at (e.g. the face region); default all.

    Returns
    -------
    runtime.package.Textures
        mode 'convex', images (3, H, W, C) uint8, weights (3, P + 1).
    """
    textures, alpha = _check(textures, alpha)
    n, p = alpha.shape
    chosen = _key_frames(alpha, labels, key_labels or DEFAULT_KEY_LABELS, n_extreme)
    scale = 1.0 / 255.0 if textures.dtype == np.uint8 else 1.0
    keys = np.stack([textures[idx].astype(np.float64).mean(axis=0) * scale for idx in chosen])
    keys_u8 = np.clip(np.rint(keys * 255.0), 0, 255).astype(np.uint8)
    keys_q = keys_u8.astype(np.float64) / 255.0     # fit against what the package will hold
    # Gram matrix of the keys and cross terms with the frames, summed over blocks of rows.
    G, B, n_texels = np.zeros((3, 3)), np.zeros((n, 3)), 0
    for start in range(0, textures.shape[1], 64):
        rows = slice(start, start + 64)
        block_mask = None if mask is None else np.asarray(mask, bool)[rows]
        keys_flat, frames_flat = _flat(keys_q[:, rows], block_mask), _flat(textures[:, rows], block_mask)
        G += keys_flat @ keys_flat.T
        B += frames_flat @ keys_flat.T
        n_texels += keys_flat.shape[1]
    design = np.c_[np.ones(n), alpha]

    # The texture error of a blend w is a quadratic form around the frame's best unconstrained
    # blend w*_n = G^-1 B_n: ||sum_k w_k K_k - T_n||^2 = (w - w*_n) G (w - w*_n) + const_n, so the
    # residuals L^T (w_n - w*_n) (G = L L^T) give the exact texture error at O(N K^2) per step.
    ridge = 1e-9 * np.trace(G) / 3
    best = np.linalg.solve(G + ridge * np.eye(3), B.T).T                # (N, 3)
    chol = np.linalg.cholesky(G + ridge * np.eye(3))
    n_texels = max(n_texels, 1)
    # Start: each frame's best blend projected onto sum 1, regressed on [1, alpha].
    projected = best + (1.0 - best.sum(axis=1, keepdims=True)) / 3.0
    start = np.linalg.lstsq(design, projected, rcond=None)[0].T         # (3, P + 1)

    def residuals(flat_wt):
        wt = flat_wt.reshape(3, p + 1)
        w = texture_weights(wt, alpha, "convex")
        raw = design @ wt.T
        # Convex weights do not change when Wt is scaled: pin the scale (raw sums near 1).
        return np.r_[((w - best) @ chol).ravel() / np.sqrt(n_texels), 1e-2 * (raw.sum(axis=1) - 1.0)]

    result = optimize.least_squares(residuals, start.ravel(), method="trf", x_scale="jac", max_nfev=400)
    weights = result.x.reshape(3, p + 1)
    if not np.all(np.isfinite(weights)):
        raise RuntimeError("convex texture weights did not converge to finite values")
    return Textures(mode="convex", images=keys_u8, weights=weights)


def generic_textures(image, n_parameters):
    """The generic mesh's own texture as T0 of a linear model (no photos).

    Parameters
    ----------
    image : (H, W, C) uint8 or float array, C in {3, 4}
    n_parameters : int

    Returns
    -------
    runtime.package.Textures
        mode 'linear', one image, weights ``[[1, 0, ..., 0]]``.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ValueError(f"generic texture must be (H, W, 3|4), got {image.shape}")
    if image.dtype != np.uint8:
        image = image.astype(np.float16)
    weights = np.zeros((1, int(n_parameters) + 1))
    weights[0, 0] = 1.0
    return Textures(mode="linear", images=image[None], weights=weights)


def fit_texture_model(model, textures, alpha, *, labels=None, generic=None, n_parameters=6, mask=None):
    """The builder's entry point: ``--texture-model {linear,convex,none}``.

    Parameters
    ----------
    model : {'linear', 'convex', 'none'}
    textures : (N, H, W, C) float array or None
        Shape-free textures of the frames with photos (:func:`conformation.appearance.unwrap.
        shape_free_textures`); None when the session has no photos.
    alpha : (N, P) float array (or (0, P) / None without photos)
    labels : sequence of str, optional
        Frame labels of those N frames (for 'convex').
    generic : (H, W, C) array, optional
        The generic mesh's own texture: T0 of a one-texture linear model when there are no
        photos or the model is 'none' (a static texture).
    n_parameters : int
        P, for the weights of that one-texture model.
    mask : (H, W) bool, optional
        Face region for the convex weight fit.

    Returns
    -------
    runtime.package.Textures or None
        None when there is nothing to texture with (no photos used and no generic texture).
    """
    if model not in TEXTURE_MODELS:
        raise ValueError(f"texture model must be one of {TEXTURE_MODELS}, got {model!r}")
    if model == "none" or textures is None or len(textures) == 0:
        if generic is None:
            return None
        return generic_textures(generic, n_parameters)
    if model == "linear":
        return fit_linear(textures, alpha)
    return fit_convex(textures, alpha, labels=labels, mask=mask)


def predict(model_textures, alpha):
    """The texture the runtime blends at alpha, in numpy: (H, W, C) float64 in [0, 1]."""
    w = texture_weights(model_textures.weights, np.asarray(alpha, dtype=np.float64), model_textures.mode)
    return blend_textures(model_textures.images, w)


def psnr(a, b, mask=None, *, peak=1.0):
    """Peak signal-to-noise ratio in dB between two images in [0, peak] (over ``mask``)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"psnr of images of different shapes {a.shape} and {b.shape}")
    diff = a - b if mask is None else (a - b)[np.asarray(mask, bool)]
    mse = float(np.mean(diff ** 2))
    return float("inf") if mse == 0.0 else 10.0 * np.log10(peak ** 2 / mse)
