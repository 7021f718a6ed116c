"""The package's textures: the generic's own, or a texture model fitted to the session's photos.

With photos in the session, each photo frame's deformed mesh (head pose re-applied,
:func:`photo_meshes`) unwraps its photos into shape-free textures
(:func:`conformation.appearance.unwrap.shape_free_textures`) and the settings' texture model is
fitted to them; without photos (or with model 'none') the generic mesh's own texture is used.
"""

from __future__ import annotations

import time

import numpy as np

from conformation.speaker.settings import BuildError

__all__ = ["package_textures", "photo_meshes"]


def _generic_textures(generic, p):
    """The package textures without photos: the generic's own, made to fit P parameters.

    A generic with a texture model of its own (a phantom's key textures and their weights)
    keeps it, its weights cut or padded to P + 1 columns; a bare image (a scanned head's colour
    map) becomes T0 of a static linear model (weights ``[[1, 0, ..., 0]]``).

    Returns
    -------
    runtime.package.Textures or None, and what was done (for the provenance)
    """
    from conformation.appearance.texture_models import generic_textures
    from runtime.package import Textures

    textures = generic.textures
    if textures is None:
        return None, "none (the generic mesh has no texture)"
    k = textures.images.shape[0]
    weights = textures.weights
    if weights is None and k == 1:
        return generic_textures(textures.images[0], p), "generic texture as T0 (static)"
    if weights is not None and np.shape(weights) == (k, p + 1):
        return Textures(mode=textures.mode, images=textures.images, weights=np.asarray(weights)), \
            f"generic texture model ({textures.mode}, {k} textures)"
    # Generic key weights for another number of DOFs: keep the columns in common.
    w = np.zeros((k, p + 1))
    if weights is not None and np.shape(weights)[0] == k:
        src = np.asarray(weights)
        common = min(src.shape[1], p + 1)
        w[:, :common] = src[:, :common]
    else:
        w[:, 0] = 1.0 / k
    return Textures(mode=textures.mode, images=textures.images, weights=w), \
        f"generic texture model ({textures.mode}, {k} textures, weights refitted to {p} parameters)"


def photo_meshes(session, mean, deformer, frames):
    """The deformed hi-def mesh of some frames in the room frame the cameras are calibrated in.

    A frame's mesh is the mean face deformed through the frame's fleshpoints (``mean + K d_f``,
    d_f the frame's fleshpoints less their places on ``mean``), in the neutral frame's head
    frame; the frame's head pose is re-applied: the session's head motion maps a frame onto the
    neutral one, ``x_head = R x_room + t``, so ``x_room = R^T (x_head - t)``.

    Parameters
    ----------
    session : Session
    mean : (V, 3) float64, the package's mean face, mm
    deformer : conformation.registration.FrameDeformer
    frames : (N,) int, motion-capture frames

    Returns
    -------
    (N, V, 3) float64, mm
    """
    from conformation.registration import place

    frames = np.asarray(frames, dtype=np.int64)
    disp = session.points[frames] - place(mean, deformer.faces, deformer.triangles, deformer.barycentric)[None]
    head = mean[None] + deformer.displacements(disp)
    rot = session.head_motion.rotations[frames]
    shift = session.head_motion.translations[frames]
    # room[n, v, i] = sum_j R[n, j, i] (head[n, v, j] - t[n, j])
    return np.einsum("nji,nvj->nvi", rot, head - shift[:, None, :])


def _default_texture_model(alpha, p):
    design = np.c_[np.ones(len(alpha)), alpha]
    if len(alpha) >= p + 1 and np.linalg.matrix_rank(design) == p + 1:
        return "linear"
    return "convex" if len(alpha) >= 3 else "none"


def _key_labels(labels):
    """The labels when they name every convex key, else None (keys from the lip extremes)."""
    from conformation.appearance.texture_models import DEFAULT_KEY_LABELS

    names = set(labels)
    return list(labels) if all(names & set(v) for v in DEFAULT_KEY_LABELS.values()) else None


def package_textures(session, generic, settings, model, mean, deformer):
    """Package textures and the provenance of how they were made (see :class:`BuildSettings`)."""
    from conformation.appearance.texture_models import (
        TEXTURE_MODELS,
        fit_texture_model,
        predict,
        psnr,
    )
    from conformation.appearance.unwrap import rasterise_uv, shape_free_textures

    requested = settings.texture_model
    if requested is not None and requested not in TEXTURE_MODELS:
        raise BuildError(f"texture_model: expected one of {TEXTURE_MODELS} or None, found {requested!r}")
    p = len(model.names)
    photos = session.photos
    if photos is None or requested == "none":
        textures, how = _generic_textures(generic, p)
        why = "no photos in the session" if photos is None else "texture model 'none' requested"
        return textures, {"model": "none", "requested": requested, "textures": how, "reason": why}
    alpha = model.scores[photos.frames]
    chosen = requested or _default_texture_model(alpha, p)
    if chosen == "none":
        textures, how = _generic_textures(generic, p)
        return textures, {"model": "none", "requested": requested, "textures": how,
                          "reason": f"{photos.n_frames} photo frames: too few for a texture model"}
    if settings.texture_size is not None:
        size = (int(settings.texture_size),) * 2
    elif generic.textures is not None:
        size = (int(generic.textures.images.shape[2]),) * 2
    else:
        size = (1024, 1024)
    if min(size) < 16:
        raise BuildError(f"texture_size: expected at least 16 texels, found {size[0]}")
    t0 = time.perf_counter()
    meshes = photo_meshes(session, mean, deformer, photos.frames)
    sft = shape_free_textures(meshes, generic.faces, generic.uv, photos.paths, photos.cameras, size=size)
    t_unwrap = time.perf_counter() - t0
    # The texels every photo frame saw: where the fit is judged (and the convex weights fitted).
    seen_all = sft.seen.all(axis=0)
    labels = [label or session.frame_labels.get(int(f), "") for label, f in zip(photos.labels, photos.frames)]
    key_labels = _key_labels(labels) if chosen == "convex" else None
    t0 = time.perf_counter()
    try:
        textures = fit_texture_model(chosen, sft.images, alpha, labels=key_labels, n_parameters=p,
                                     mask=seen_all if seen_all.any() else None)
    except ValueError as exc:
        raise BuildError(f"{photos.index}: texture model {chosen!r} on {photos.n_frames} photo frames: {exc}") from None
    t_fit = time.perf_counter() - t0
    mask = seen_all if seen_all.any() else None
    fit_db = [psnr(predict(textures, a), img, mask) for a, img in zip(alpha, sft.images)]
    covered = rasterise_uv(generic.uv, generic.faces, size).covered
    coverage = sft.seen[:, covered].mean(axis=1)
    return textures, {
        "model": chosen, "requested": requested, "textures": f"fitted to the photos ({textures.mode}, "
        f"{textures.images.shape[0]} textures)", "photo_frames": photos.frames.tolist(),
        "labels_for_keys": key_labels is not None if chosen == "convex" else None,
        "cameras": [c.name for c in photos.cameras], "texture_size": list(size),
        "coverage": {"mean": float(coverage.mean()), "min": float(coverage.min()),
                     "seen_by_every_frame": float(seen_all[covered].mean())},
        # Each photo frame's model texture at its alpha against its own unwrapped texture, over the
        # texels every frame saw: how well the model fits its training frames (not held out).
        "fit_psnr_db": {"mean": float(np.mean(fit_db)), "min": float(np.min(fit_db))},
        "unwrap_s": t_unwrap, "fit_s": t_fit}
