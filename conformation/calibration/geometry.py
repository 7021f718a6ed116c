"""A package calibrated against a rig from the rig's geometry and landmarks alone.

The rig's neutral head is placed on the speaker (:func:`.placement.place_rig`). The speaker's
face is known best where it was measured, at its fleshpoints: its model there (the package's
marker model, the guided PCA that ``track`` fits) is ``x_j(alpha) = m_j + C_j alpha``, taken into
the rig's frame. Each fleshpoint snaps to the rig's nearest vertex ``i(j)``, found on the rig
*posed as the speaker's mean face is* (lips parted as the mean's are, so a lower-lip point meets
the lower lip): the pose is the fit's own answer at alpha = 0, and the snap and the fit repeat
until the snap no longer changes. The rig's weights that reproduce a frame are then the bounded
least-squares fit of the rig's blend-shape deltas ``D`` at those vertices::

    w(alpha) = argmin_{0 <= w <= 1}  sum_j omega_j |D_i(j)' w - (m_j + C_j alpha - v_i(j))|^2

whose normal equations the package stores; ``omega_j`` is 1 for a fleshpoint within ``near_mm``
of its vertex, falling to 0 at ``far_mm`` (no rig vertex there). Back, for a frame of rig
weights, the alpha that reproduces their displacement at the fleshpoints:
``alpha(w) = (C' W C)^-1 C' W (D' w - m + v)``. Each shape on the speaker's own mesh (for
``export --arkit``) is the rig's delta at every speaker vertex's closest place on the placed rig.
"""

from __future__ import annotations

import numpy as np

from conformation.calibration.placement import place_rig
from conformation.registration import locate, place, vertex_locations
from runtime.package import Calibration
from runtime.rigs.names import scheme_of
from runtime.rigs.solve import bounded_least_squares, weights_from_alpha

__all__ = ["correspondence_weights", "geometric_calibration", "shapes_on_speaker"]

# A tiny ridge keeps the normal matrix positive definite when two shapes move the same vertices
# the same way (left/right pairs on a symmetric face are not, but a rig may have duplicates).
RIDGE = 1e-6


def correspondence_weights(distances, near_mm, far_mm):
    """omega per fleshpoint: 1 within ``near_mm`` of its rig place, 0 beyond ``far_mm``, linear between."""
    d = np.asarray(distances, dtype=np.float64)
    return np.clip((far_mm - d) / max(far_mm - near_mm, 1e-9), 0.0, 1.0)


def fleshpoint_model(package, source="markers"):
    """The speaker's face at its fleshpoints: labels, (N, 3) mean and (P, N, 3) basis, mm.

    ``source='markers'``: the package's marker model (the guided PCA that ``track`` fits, so
    a tracked alpha reproduces the markers through it best); ``'mesh'``: M and A at the
    fleshpoints' places on the mesh.
    """
    if source == "markers" and package.markers is not None:
        mk = package.markers
        return list(mk.labels), np.asarray(mk.mean, dtype=np.float64), np.asarray(mk.columns, dtype=np.float64)
    labels = list(package.fleshpoints)
    tri = np.array([package.fleshpoints[n][0] for n in labels])
    bary = np.array([package.fleshpoints[n][1:] for n in labels], dtype=np.float64)
    faces = np.asarray(package.faces)
    return (labels, place(np.asarray(package.mean, dtype=np.float64), faces, tri, bary),
            place(np.asarray(package.basis, dtype=np.float64), faces, tri, bary))


def shapes_on_speaker(placement, rig_vertices, rig_faces, deltas, speaker_vertices):
    """Each rig shape's displacement at the speaker's vertices (K, V, 3) mm, in the speaker's frame.

    Every speaker vertex takes the deltas of its closest place on the placed rig.
    """
    placed = placement.to_speaker(rig_vertices)
    tri, bary, _ = locate(placed, np.asarray(rig_faces), np.asarray(speaker_vertices, dtype=np.float64))
    moved = placement.scale * np.asarray(deltas) @ placement.rotation.T
    return place(moved, rig_faces, tri, bary)


def geometric_calibration(package, rig, landmarks, *, rig_info=None, near_mm=2.0, far_mm=4.0, rounds=20,
                          source="markers", snap=True, where="landmarks"):
    """The :class:`runtime.package.Calibration` of ``package`` against ``rig``.

    Parameters
    ----------
    package : runtime.package.ConformationPackage
    rig : render.avatar.MorphMesh, its vertices and deltas in millimetres
    landmarks : dict, name -> rig vertex index
    rig_info : dict, what the calibration records about the rig (file, mesh)
    near_mm, far_mm : float, the correspondence weights' ramp (:func:`correspondence_weights`)
    rounds : int, the most snap-and-fit rounds
    source : {'markers', 'mesh'}, the speaker's model at its fleshpoints (:func:`fleshpoint_model`)
    snap : bool, fleshpoints to the rig's nearest vertex (True) or nearest surface point

    Returns
    -------
    Calibration
    """
    v = np.asarray(rig.vertices, dtype=np.float64)
    d = np.asarray(rig.deltas, dtype=np.float64)
    k = len(d)
    placement = place_rig(v, rig.faces, landmarks, package, where=where)
    faces = np.asarray(package.faces)
    mean = np.asarray(package.mean, dtype=np.float64)
    flat_d = d.reshape(k, -1)
    labels, flesh_mean, flesh_basis = fleshpoint_model(package, source)
    offset = placement.to_rig(flesh_mean)                               # (N, 3) in the rig's frame
    basis = placement.to_rig(flesh_basis, displacement=True)           # (P, N, 3)
    rig_faces = np.asarray(rig.faces)
    posed = v
    previous = None
    for _ in range(rounds):
        # Each fleshpoint's place on the rig, found on the rig posed as the speaker's mean face
        # is (its lips parted as the mean's are), so lip meets lip.
        if snap:
            from scipy.spatial import cKDTree

            dist, nearest = cKDTree(posed).query(offset)
            tri, bary = vertex_locations(rig_faces, nearest)
        else:
            tri, bary, dist = locate(posed, rig_faces, offset)
        at_v = place(v, rig_faces, tri, bary)                          # (N, 3) neutral rig there
        at_d = place(d, rig_faces, tri, bary)                          # (K, N, 3)
        omega = correspondence_weights(dist, near_mm, far_mm)
        dw = (at_d * omega[None, :, None]).reshape(k, -1)
        flat_d = at_d.reshape(k, -1)
        normal = dw @ flat_d.T
        normal += RIDGE * np.trace(normal) / k * np.eye(k)
        targets = np.concatenate([(offset - at_v)[None], basis]).reshape(len(basis) + 1, -1)
        rhs = dw @ targets.T
        w0 = bounded_least_squares(normal, rhs[:, 0])
        posed = v + np.einsum("k,kvc->vc", w0, d)
        # Done when the rig posed by the new fit gives every fleshpoint the same place again.
        key = np.concatenate([tri, bary.ravel()])
        if previous is not None and previous.shape == key.shape and np.allclose(previous, key, atol=1e-6):
            break
        previous = key
    used = omega > 0
    bw = (basis * omega[None, :, None]).reshape(len(basis), -1)
    gram = bw @ basis.reshape(len(basis), -1).T
    gram += RIDGE * np.trace(gram) / max(len(basis), 1) * np.eye(len(basis))
    solve = np.linalg.solve(gram, bw)                       # (P, N*3): alpha = solve @ (D' w - c)
    inverse = np.concatenate([-(solve @ (offset - at_v).ravel())[:, None], solve @ flat_d.T], axis=1)
    d_fit, c_fit = at_d, offset - at_v
    calibration = Calibration(scheme=scheme_of(rig.names), names=list(rig.names), rig=dict(rig_info or {}),
                              method="geometry", shapes=np.zeros((k, package.n_vertices, 3), dtype=np.float32),
                              normal=normal, rhs=rhs, inverse=inverse)
    # The fit's residual where it is fitted: at the mean face and one SD either way of each parameter.
    probes = np.concatenate([np.zeros((1, len(basis))), np.eye(len(basis)), -np.eye(len(basis))])
    w = weights_from_alpha(calibration, probes)
    err = np.linalg.norm(np.einsum("nk,kvc->nvc", w, d_fit) - c_fit[None] - np.einsum("np,pvc->nvc", probes, basis), axis=2)
    calibration.residual_mm = float((err[:, used] * omega[used]).sum() / (omega[used].sum() * len(probes)))
    calibration.shapes = shapes_on_speaker(placement, v, rig.faces, d, package.mean).astype(np.float32)
    calibration.fit = {"landmarks": placement.shared, "landmark_rms_mm": placement.landmark_rms_mm,
                       "scale": placement.scale, "rotation": placement.rotation.tolist(),
                       "translation_mm": placement.translation.tolist(),
                       "points_fitted": int(used.sum()), "near_mm": near_mm, "far_mm": far_mm,
                       "registration": "landmark similarity + closest points"}
    return calibration
