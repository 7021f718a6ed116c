"""The adapted package: the user's head as the face, the speaker's articulation on it, organs in its mouth.

:func:`adapt_package` composes:

- the face: the head's vertices in their order (its neutral face: the package at the speaker's
  neutral alpha is the head exactly), its faces, UVs and texture (static, one image);
- M and A by :func:`conformation.adapt.transfer.transfer_articulation`; the speaker's parameters
  with their ranges and statistics, so one track plays on both;
- FDP points and FAPUs from the head's own landmarks (:func:`conformation.speaker.fdp.speaker_mpeg4`);
- the speech organs fitted to the new mouth by the organ builder
  (:func:`conformation.organs.build.build_organs`) on the jaw that the adapted chin's motion
  shows (:func:`conformation.organs.jaw.estimate_jaw`); the meshes the head's file has beside the
  head kept as organs where they are (fixed to the skull; a teeth mesh's parts below the mouth
  move with the jaw, and then stand in for the builder's teeth and gums; a single connected teeth
  mesh is split at its middle height);
- provenance: what was adapted from what, the registration, the anatomy scale, the organs.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

import numpy as np

from conformation.adapt.transfer import mouth_inside, transfer_articulation

__all__ = ["ADAPTER", "Adapted", "adapt_package"]

ADAPTER = "conformation.adapt"
#: Albedo of a mesh beside the head that has no texture of its own.
SIDE_COLOUR = (0.85, 0.85, 0.82)


@dataclass
class Adapted:
    """The new package, the transfer it was made by and its provenance summary."""

    package: object
    transfer: object
    summary: dict


def _chin_jaw(mean, basis, landmarks, names, inside):
    """The jaw's rotation fitted to the adapted chin's motion along jaw_open (as the builder fits
    its jaw and chin fleshpoints), or None when the package has no jaw_open or no chin landmarks."""
    from conformation.organs.jaw import estimate_jaw

    need = ("stomion_lower", "cheilion_l", "cheilion_r")
    if "jaw_open" not in names or any(n not in landmarks for n in need):
        return None
    width = float(np.linalg.norm(mean[landmarks["cheilion_l"]] - mean[landmarks["cheilion_r"]]))
    d = mean - mean[landmarks["stomion_lower"]]
    chin = ~inside & (d[:, 1] < -0.2 * width) & (np.abs(d[:, 0]) < 0.6 * width) & (d[:, 2] > -0.8 * width)
    if chin.sum() < 4:
        return None
    advance = basis[names.index("jaw_advance")][chin] if "jaw_advance" in names else None
    return estimate_jaw(mean[chin], basis[names.index("jaw_open")][chin], advance)


def _organ_name(name, taken):
    base = re.sub(r"[^a-z0-9_]", "_", re.sub(r"(?<=[a-z0-9])([A-Z])", r"_\1", name).lower()).strip("_") or "mesh"
    base = f"head_{base}"
    out, k = base, 2
    while out in taken:
        out, k = f"{base}_{k}", k + 1
    return out


def _components(faces, n):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _side_organs(head, jaw_motion_, mouth_y, taken):
    """The meshes beside the head as organs; a teeth mesh's parts below ``mouth_y`` on the jaw."""
    from runtime.package import Organ, RigidMotion

    fixed = RigidMotion(pivot=np.zeros(3), steps=[])
    organs, own_teeth = [], False
    for side in head.others:
        parts = [(side.name, np.ones(len(side.vertices), bool), fixed)]
        if "teeth" in side.name.lower() and jaw_motion_ is not None:
            # Upper and lower rows: by connected part (above or below the mouth) when they are
            # apart, else by vertex at the mesh's middle height (the faces across it go).
            label = _components(side.faces, len(side.vertices))
            low = np.isin(label, [c for c in np.unique(label) if side.vertices[label == c, 1].mean() < mouth_y])
            if low.all() or not low.any():
                y = side.vertices[:, 1]
                low = y < 0.5 * (y.min() + y.max())
            if low.any() and (~low).any():
                parts = [(side.name + "_upper", ~low, fixed), (side.name + "_lower", low, jaw_motion_)]
                own_teeth = True
        for name, keep, motion in parts:
            kept_faces = keep[side.faces].all(axis=1)
            index = -np.ones(len(side.vertices), np.int64)
            index[keep] = np.arange(int(keep.sum()))
            organ_name = _organ_name(name, taken)
            taken.add(organ_name)
            organs.append(Organ(name=organ_name, vertices=side.vertices[keep].astype(np.float32),
                                faces=index[side.faces[kept_faces]].astype(np.int32), motion=motion,
                                colour=None if side.texture is not None else SIDE_COLOUR,
                                uv=None if side.uv is None or side.texture is None else side.uv[keep].astype(np.float32),
                                texture=side.texture if side.uv is not None else None))
    return organs, own_teeth


def _organs(package, transfer, head, names, occlusion, inside, where, notes):
    """The builder's organs for the new mouth, and the head file's own meshes (module docstring)."""
    from conformation.organs.build import FaceModel, build_organs
    from conformation.organs.fitting import OrganFitError
    from conformation.organs.jaw import jaw_motion

    jaw = _chin_jaw(transfer.mean, transfer.basis, head.landmarks, names, inside)
    built, report = [], None
    if jaw is None:
        notes.append("no builder organs: the speaker has no jaw_open or the head no mouth landmarks")
    else:
        try:
            result = build_organs(FaceModel.of(package), jaw, occlusion=occlusion, where=where)
            built, report = result.organs, result.report
        except OrganFitError as error:
            notes.append(f"no builder organs: {error}")
    motion = None
    if jaw is not None:
        hi = next((p.max for p in package.parameters if p.name == "jaw_open"), 3.0)
        motion = jaw_motion(jaw, names, occlusion=float(occlusion[names.index("jaw_open")]), upper=hi)
    mouth_y = float(np.mean([head.vertices[head.landmarks[n], 1] for n in ("stomion_upper", "stomion_lower")
                             if n in head.landmarks] or [head.vertices[:, 1].mean()]))
    side, own_teeth = _side_organs(head, motion, mouth_y, {o.name for o in built})
    if own_teeth:
        built = [o for o in built if o.name not in ("upper_teeth", "lower_teeth", "upper_gums", "lower_gums")]
        notes.append("the head's own teeth stand in for the builder's teeth and gums")
    return built + side, report, (None if jaw is None else jaw.to_dict())


def adapt_package(speaker, head, *, speaker_path=None, organs=True, where="head"):
    """The speaker adapted onto the head (module docstring).

    Parameters
    ----------
    speaker : runtime.package.ConformationPackage
    head : conformation.adapt.head.Head
    speaker_path : str, optional, for provenance
    organs : bool, fit the speech organs to the new mouth
    where : str, the head's file, named in errors

    Returns
    -------
    Adapted
    """
    from conformation.speaker.fdp import speaker_mpeg4
    from runtime import __version__
    from runtime.package import ConformationPackage, Parameter, Textures

    t0 = time.perf_counter()
    names = list(speaker.parameter_names)
    transfer = transfer_articulation(speaker, head.vertices, head.faces, head.landmarks, where=where)
    occlusion = np.asarray(transfer.summary["neutral_alpha"], dtype=np.float64)
    uv = head.uv
    if uv is None:
        # Cylindrical projection about the vertical axis, seam at the back (no texture then).
        c = head.vertices.mean(axis=0)
        uv = np.stack([0.5 + np.arctan2(head.vertices[:, 0] - c[0], head.vertices[:, 2] - c[2]) / (2 * np.pi),
                       (head.vertices[:, 1] - head.vertices[:, 1].min()) / max(np.ptp(head.vertices[:, 1]), 1e-9)], 1)
    textures = None
    if head.texture is not None:
        weights = np.zeros((1, len(names) + 1))
        weights[0, 0] = 1.0
        textures = Textures(mode="convex", images=head.texture[None], weights=weights)
    fdp, fapu, _ = speaker_mpeg4(head.vertices, head.faces, head.landmarks)
    parameters = [Parameter(name=p.name, description=p.description, mean=p.mean, sd=p.sd, min=p.min, max=p.max)
                  for p in speaker.parameters]
    prov = dict(speaker.provenance or {})
    notes = []
    package = ConformationPackage(
        speaker=f"{speaker.speaker} on {head.source.get('mesh', 'head')}", mean=transfer.mean.astype(np.float32),
        basis=transfer.basis.astype(np.float32), faces=np.asarray(head.faces, dtype=np.int32),
        uv=np.asarray(uv, dtype=np.float32), parameters=parameters, textures=textures, landmarks=dict(head.landmarks),
        fdp=fdp, fapu=fapu)
    organ_report, jaw = None, None
    if organs:
        inside = mouth_inside(head.vertices, head.landmarks)
        package.organs, organ_report, jaw = _organs(package, transfer, head, names, occlusion, inside, where, notes)
    summary = {
        "adapter": ADAPTER, "version": __version__,
        "adapted_from": {"package": None if speaker_path is None else str(speaker_path), "speaker": speaker.speaker,
                         "builder": prov.get("builder") or prov.get("generator"),
                         "session": (prov.get("session") or {}).get("root"), "vertices": int(speaker.n_vertices)},
        "head": head.source,
        "transfer": transfer.summary,
        "neutral_alpha": occlusion.tolist(),
        "parameter_statistics": prov.get("parameter_statistics"),
        "mpeg4": {"fdp_sources": "the head's landmarks", "fapu": fapu},
        "organs": organ_report, "jaw": jaw,
        "notes": notes,
        "total_s": time.perf_counter() - t0,
    }
    package.provenance = summary
    return Adapted(package=package, transfer=transfer, summary=summary)
