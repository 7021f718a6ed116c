"""Session -> conformation package: the builder's pipeline (method 3.1, 4, 5).

``build_session(session, generic)`` runs guided PCA on the session's fleshpoints
(:mod:`conformation.speaker.articulation`), matches the generic mesh to the neutral frame and
follows every frame (:mod:`conformation.registration`: the landmark similarity
and the frame deformer), regresses the mesh on the frames'
alpha, adds the package's textures (:mod:`conformation.speaker.textures`) and returns the package
with everything it was made from in its provenance. The report is
:mod:`conformation.speaker.report`, tracking of new frames :mod:`conformation.speaker.tracking`.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from conformation.registration import FrameDeformer, RegistrationError, place, register
from conformation.speaker.articulation import ArticulationModel, guided_pca
from conformation.speaker.fdp import speaker_mpeg4
from conformation.speaker.generic import Generic
from conformation.speaker.sessions import Session
from conformation.speaker.settings import BUILDER, BuildError, BuildSettings
from conformation.speaker.neutral import fit_neutral
from conformation.speaker.textures import package_textures
from conformation.speaker.tracking import quadratic_terms, regularised_alpha, tracking_statistics
from conformation.speaker.transfer import triangulate_fleshpoints

__all__ = ["BuildResult", "build_session"]


def _significant_coefficients(design, targets, significance):
    """Least-squares coefficients of ``targets`` on ``design``, insignificant slopes set to zero.

    Parameters
    ----------
    design : (T, 1 + P) float array, [1, alpha] per frame
    targets : (T, D) float array, fleshpoint displacement coordinates per frame
    significance : float or None
        A slope smaller than this many standard errors (noise SD per coordinate from the fit's
        residual) is zero; the intercept is always kept. None keeps every coefficient.

    Returns
    -------
    (1 + P, D) float64 array
    """
    coef = np.linalg.lstsq(design, targets, rcond=None)[0]
    dof = design.shape[0] - design.shape[1]
    if significance is None or dof <= 0:
        return coef
    residual = targets - design @ coef
    sigma = np.sqrt(np.sum(residual ** 2, axis=0) / dof)                     # (D,)
    spread = np.sqrt(np.diag(np.linalg.pinv(design.T @ design)))             # (1 + P,)
    slopes = coef[1:]
    slopes[np.abs(slopes) < significance * spread[1:, None] * sigma[None, :]] = 0.0
    return coef


@dataclass
class BuildResult:
    """A build: the package, the articulatory model, the session, the provenance summary, the
    fitted neutral mesh and the generic as the landmark similarity placed it (both (V, 3), mm)."""

    package: object
    model: ArticulationModel
    session: Session
    summary: dict
    matched_neutral: np.ndarray
    placed_generic: np.ndarray


def _progress(quiet, total):
    from render.progress import progress_bar

    return progress_bar(total=total, desc="build", unit="step", quiet=quiet)


def _add_organs(package, model, session, summary):
    """The speech organs, fitted after M and A exist (a session without jaw points or mouth
    landmarks gets none, and a note says why)."""
    from conformation.organs.build import organs_for_build
    from conformation.organs.fitting import OrganFitError

    try:
        built = organs_for_build(package, model, session.groups, model.scores[session.neutral], where=str(session.root))
    except OrganFitError as error:
        summary["notes"] = list(summary.get("notes", [])) + [f"no organs: {error}"]
        return
    if built.mouth_inside is not None and built.mouth_inside.any():
        _drop_faces(package, built.mouth_inside)
    package.organs = built.organs
    summary["organs"] = built.report


def _drop_faces(package, drop):
    """Remove faces (the scan's own mouth inside, which the organs replace; no fleshpoint lies
    on them); the fleshpoints' triangle indices follow. Vertices stay (unused by any face)."""
    new_index = np.cumsum(~drop) - 1
    package.faces = np.ascontiguousarray(package.faces[~drop])
    package.fleshpoints = {label: [int(new_index[where[0]])] + list(where[1:])
                           for label, where in package.fleshpoints.items()}


def build_session(session: Session, generic: Generic, *, settings=None, quiet=True, speaker=None, organs=True):
    """Build a conformation package from a session and a generic mesh.

    Textures come from :func:`conformation.speaker.textures.package_textures` (a texture model
    fitted to the session's photos, or the generic's own); provenance ``appearance`` records
    which, and the fit. With ``organs`` the package gets teeth, gums, tongue and mouth cavity
    on the jaw its jaw and chin fleshpoints show (:func:`conformation.organs.build.organs_for_build`);
    provenance ``organs`` says how (or ``notes`` why not).

    Returns
    -------
    BuildResult
    """
    from runtime.package import PARAMETER_DESCRIPTIONS, ConformationPackage, MarkerModel, Parameter

    settings = settings or BuildSettings()
    t_start = time.perf_counter()
    timings = {}
    bar = _progress(quiet, 5)
    skull = set(session.skull)
    model_labels = [s for s in session.labels if s not in skull]
    model_idx = session.index(model_labels)

    # 1. Guided PCA.
    t0 = time.perf_counter()
    model = guided_pca(session.points[:, model_idx], model_labels, session.groups, recipe=session.recipe,
                       where=session.description or str(session.root))
    timings["guided_pca_s"] = time.perf_counter() - t0
    bar.update(1)

    # 2. Neutral match, the generic first brought to mm by the landmark similarity.
    t0 = time.perf_counter()
    pairs = [n for n in generic.landmarks if n in session.landmarks]
    if len(pairs) < 4:
        raise BuildError(f"generic landmarks {sorted(generic.landmarks)} and session landmarks "
                         f"{sorted(session.landmarks)}: expected at least 4 names in common, found {pairs}")
    neutral = session.neutral_points
    lab_pos = {s: i for i, s in enumerate(session.labels)}
    target_lm = {n: neutral[lab_pos[session.landmarks[n]]] for n in pairs}
    surf_points = neutral[model_idx]
    # The matching's lattice only when asked for: then only the generic's part facing the
    # fleshpoint surface takes part (ears, the mouth's inside and the back of the head would be
    # pulled onto the face patch), and the transform found moves every vertex, its free-form
    # part extended smoothly beyond the matched part.
    target = (surf_points, triangulate_fleshpoints(surf_points, max_edge_ratio=settings.max_edge_ratio)
              if settings.levels > 0 else None)
    try:
        reg = register((generic.vertices, generic.faces), target, (generic.landmarks, target_lm),
                       levels=settings.levels if settings.levels > 0 else None,
                       facing_mm=settings.facing_mm if settings.levels > 0 else None, linear=settings.linear,
                       symmetric=settings.symmetric, rw=settings.rw, iterations=settings.iterations, mu=settings.mu,
                       eps=settings.eps, laplacian=settings.laplacian, where=str(session.root))
    except RegistrationError as error:
        raise BuildError(str(error)) from None
    scale, gv, placed = reg.scale, reg.vertices, reg.placed
    match_summary = None if reg.match is None else {
        k: v for k, v in reg.match.report.to_dict().items()
        if k in ("source_to_target", "target_to_source", "landmarks", "seconds")}
    # Every fleshpoint placed on the generic and the generic deformed through them.
    fit = fit_neutral(gv, generic.faces, generic.landmarks, session, strain=settings.neutral_strain,
                      mu=settings.neutral_mu, lam=settings.neutral_lam, eps=settings.neutral_eps,
                      far_mm=settings.neutral_far_mm, rounds=settings.neutral_rounds, facing_mm=settings.facing_mm,
                      max_edge_ratio=settings.max_edge_ratio)
    matched, tri, bary, dist = fit.vertices, fit.triangles, fit.barycentric, fit.residual
    timings["neutral_fit_s"] = time.perf_counter() - t0
    bar.update(1)

    # 3. Every frame: the fitted neutral deformed through the frame's fleshpoints.
    t0 = time.perf_counter()
    deformer = FrameDeformer(matched, generic.faces, tri, bary, mu=settings.mu, eps=settings.eps,
                             laplacian=settings.laplacian, lam=settings.lam)
    # Each frame's fleshpoints, absolute: displacements from their places on the fitted neutral
    # (the fit's residual, well under a millimetre, included).
    disp = session.points - place(matched, generic.faces, tri, bary)[None]
    # The regression of the frames' meshes on alpha is the deformers applied to the regression
    # of the fleshpoint displacements: P + 1 solves instead of T (identical M and A). The
    # frames' meshes themselves are solved for a sample of frames, to report how well they follow.
    design = np.concatenate([np.ones((session.n_frames, 1)), model.scores], axis=1)
    coef = _significant_coefficients(design, disp.reshape(session.n_frames, -1), settings.significance)
    # A frame's mesh is the mean deformed through the frame's fleshpoints: the deformer
    # interpolates, so it meets them.
    u = deformer.displacements(coef.reshape(len(coef), -1, 3))
    mean, basis = matched + u[0], u[1:]
    sample = np.unique(np.linspace(0, session.n_frames - 1, min(session.n_frames, settings.sample_frames)).astype(int))
    at_mean = place(mean, generic.faces, tri, bary)
    frames = mean[None] + deformer.displacements(session.points[sample] - at_mean[None])
    timings["frames_s"] = time.perf_counter() - t0
    bar.update(1)
    follow_err = np.linalg.norm(place(frames, generic.faces, tri, bary) - session.points[sample], axis=-1)

    # 5. The regression's residual on the sampled frames.
    t0 = time.perf_counter()
    fitted = mean[None] + np.einsum("tp,pvc->tvc", model.scores[sample], basis)
    reg_rms = float(np.sqrt(np.mean(np.sum((fitted - frames) ** 2, axis=-1))))
    timings["regression_s"] = time.perf_counter() - t0
    bar.update(1)
    recon = place(mean[None] + np.einsum("tp,pvc->tvc", model.scores, basis), generic.faces, tri, bary)
    fp_err = np.linalg.norm(recon - session.points, axis=-1)[:, model_idx]
    # The low-definition model, so track gives new frames alpha exactly as the build did.
    markers = MarkerModel(labels=list(model_labels), mean=model.mean, columns=model.columns, steps=model.steps,
                          skull={lab: neutral[i].tolist() for lab, i in zip(session.skull, session.index(session.skull))})
    # What the tracker weighs points by, and how well the build's own frames fit its estimator.
    tracking = tracking_statistics(model_labels, recon[:, model_idx], session.points[:, model_idx], model.names,
                                   scores=model.scores)
    at_points = place(np.concatenate([mean[None], basis]), generic.faces, tri[model_idx], bary[model_idx])
    sigma = np.array([tracking["residual_sd_mm"][s] for s in model_labels])
    _, own = regularised_alpha(at_points[0], at_points[1:], session.points[:, model_idx], sigma=sigma,
                               quadratic=quadratic_terms(markers, model_labels))
    own_rms = np.sqrt(np.mean(np.sum(own ** 2, axis=-1), axis=1))
    tracking["fit_rms_mm"] = {q: float(np.percentile(own_rms, v)) for q, v in
                              (("median", 50), ("p95", 95), ("p99", 99), ("max", 100))}

    # 6. Appearance: the photos' shape-free textures and a texture model, or the generic's own.
    t0 = time.perf_counter()
    textures, appearance = package_textures(session, generic, settings, model, mean, deformer)
    timings["appearance_s"] = time.perf_counter() - t0
    parameters = [Parameter(name=n, description=PARAMETER_DESCRIPTIONS.get(n, ""), mean=0.0, sd=1.0, min=-3.0,
                            max=3.0) for n in model.names]
    from runtime import __version__

    summary = {
        "builder": BUILDER,
        "version": __version__,
        "settings": asdict(settings),
        "session": {**session.source, "root": str(session.root), "neutral_frame": session.neutral,
                    "skull_markers": list(session.skull), "model_points": len(model_labels),
                    "groups": {g: len(v) for g, v in session.groups.items()},
                    "frame_labels": {str(k): v for k, v in session.frame_labels.items()},
                    "gaps": [asdict(g) for g in session.gaps]},
        "head_motion": session.head_motion.summary(),
        "generic": {**generic.source, "scale_to_mm": scale},
        "variance": model.variance,
        "notes": model.notes,
        "lattice_match": match_summary,
        "neutral_fit": fit.summary,
        "fleshpoints_on_mesh_mm": {"mean": float(dist.mean()), "max": float(dist.max())},
        "frame_following_mm": {"mean": float(follow_err.mean()), "max": float(follow_err.max()),
                               "frames": len(sample)},
        "regression_residual_rms_mm": reg_rms,
        # Markers placed from M + A alpha (training alpha) with the manifest's barycentric
        # locations, against the measured ones.
        "fleshpoint_reconstruction_mm": {"mean": float(fp_err.mean()), "rms": float(np.sqrt(np.mean(fp_err ** 2))),
                                         "max": float(fp_err.max())},
        "tracking": tracking,
        "parameter_statistics": {n: {"mean": float(model.scores[:, k].mean()), "sd": float(model.scores[:, k].std()),
                                     "min": float(model.scores[:, k].min()), "max": float(model.scores[:, k].max())}
                                 for k, n in enumerate(model.names)},
        "appearance": appearance,
        "timings_s": timings,
        "neutral_alpha": model.scores[session.neutral].tolist(),
    }
    fleshpoints = {s: [int(tri[i])] + [float(b) for b in bary[i]] for i, s in enumerate(session.labels)}
    # The MPEG-4 layer, on the package's neutral face.
    neutral_face = mean + np.einsum("p,pvc->vc", model.scores[session.neutral], basis)
    annotation = generic.fdp_annotation
    fdp, fapu, fdp_sources = speaker_mpeg4(
        neutral_face, generic.faces, generic.landmarks, contour=fit.contour,
        places={s: (int(tri[i]), bary[i]) for i, s in enumerate(session.labels)}, annotation=annotation)
    summary["mpeg4"] = {"fdp_sources": {src: sorted((k for k, v in fdp_sources.items() if v == src),
                                                    key=lambda n: [int(x) for x in n.split(".")])
                                        for src in sorted(set(fdp_sources.values()))},
                        "annotation": generic.source.get("fdp_annotation"), "fapu": fapu}
    package = ConformationPackage(
        speaker=speaker or session.speaker, mean=mean.astype(np.float32), basis=basis.astype(np.float32),
        faces=generic.faces.astype(np.int32), uv=np.asarray(generic.uv, dtype=np.float32), parameters=parameters,
        textures=textures, landmarks=dict(generic.landmarks), fdp=fdp, fapu=fapu, fleshpoints=fleshpoints,
        markers=markers, provenance=summary)
    if organs:
        _add_organs(package, model, session, summary)
    summary["total_s"] = time.perf_counter() - t_start
    bar.update(1)
    bar.close()
    return BuildResult(package=package, model=model, session=session, summary=summary, matched_neutral=matched,
                       placed_generic=placed)
