"""Normalised bone meshes: the generic skull or mandible matched onto a subject's surface.

A whole bone is matched in one go (rigid [+ similarity], then lattice levels, symmetric term).
A partial scan (the field of view cuts the bone: the method's partial skulls) takes the
method's two stages:

1. the generic is cut by the field-of-view planes (after a global alignment that leaves out
   points past the target's open border) and that *partial* generic is matched onto the
   partial surface;
2. the *whole* generic is brought onto its transformed part: mapped through the partial
   match's transform, every kept vertex lands exactly on its matched position and the missing
   region follows the lattice deformation of the measured one (see :func:`normalise` for
   why this is not a second LM match).

The result has the generic's topology, so normalised meshes of many subjects are in
correspondence and feed :mod:`conformation.bones.shapes`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from conformation.bones.ct import submesh
from conformation.registration import register

__all__ = ["Normalised", "fov_planes", "cut_generic", "decimate", "normalise"]


@dataclass
class Normalised:
    """A generic bone matched onto a subject.

    Attributes
    ----------
    vertices : (V, 3) float64, mm
    faces : (F, 3) int64 (the generic's)
    measured : (V,) bool
        Vertices matched onto measured surface (all of them for a whole scan; the partial
        generic's for a partial one).
    report : dict
        Distances (mm) both ways of the final surface stage, and per stage the matching
        report of :class:`conformation.matching.matcher.MatchReport`.
    """

    vertices: np.ndarray
    faces: np.ndarray
    measured: np.ndarray
    report: dict = field(default_factory=dict)


def fov_planes(volume, vertices, *, axes=None, tolerance=1.5):
    """Field-of-view planes where a surface extracted from ``volume`` is cut open.

    Parameters
    ----------
    volume : conformation.bones.ct.Volume
    vertices : (V, 3) float64
        Surface vertices in the frame of :func:`conformation.bones.ct.isosurface` (head frame).
    axes : str or None
        As given to :func:`conformation.bones.ct.isosurface`.
    tolerance : float
        In voxels: a box face counts when surface vertices lie this close to it.

    Returns
    -------
    list of (point (3,), normal (3,))
        Normals point out of the volume (toward the missing part of the bone).
    """
    from conformation.bones.ct import head_frame

    m = head_frame(volume, axes)
    if m is None:
        m = volume.affine()
    # Vertices back to index coordinates, where the box faces are i, j, k = 0 or N - 1.
    idx = (np.asarray(vertices) - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
    planes = []
    for axis in range(3):
        for end, sign in ((0.0, -1.0), (volume.shape[axis] - 1.0, 1.0)):
            near = np.abs(idx[:, axis] - end) <= tolerance
            if near.sum() >= 10:
                e = np.zeros(3)
                e[axis] = end
                normal_idx = np.zeros(3)
                normal_idx[axis] = sign
                # The normal maps with the inverse transpose; the point with the matrix.
                n = np.linalg.inv(m[:3, :3]).T @ normal_idx
                planes.append((m[:3, :3] @ e + m[:3, 3], n / np.linalg.norm(n)))
    return planes


def cut_generic(vertices, faces, planes, *, margin=0.0):
    """Faces of a mesh that lie wholly inside every plane by ``margin`` mm.

    Returns
    -------
    vertices (V', 3), faces (F', 3), index (V',) original vertex of each kept one
    """
    v = np.asarray(vertices, dtype=np.float64)
    inside = np.ones(len(v), bool)
    for point, normal in planes:
        inside &= (v - np.asarray(point)) @ np.asarray(normal) < -margin
    keep = inside[np.asarray(faces)].all(axis=1)
    if not keep.any():
        raise ValueError("cut_generic: no face of the generic lies inside the field of view")
    return submesh(v, faces, keep)


def decimate(vertices, faces, n_vertices):
    """Quadric edge-collapse simplification to about ``n_vertices`` (fast-simplification);
    the mesh is returned unchanged when it is already smaller."""
    import fast_simplification

    if len(vertices) <= n_vertices:
        return np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    v, f = fast_simplification.simplify(np.asarray(vertices, np.float32),
                                        np.asarray(faces, np.int32),
                                        target_reduction=1.0 - n_vertices / len(vertices))
    return np.asarray(v, np.float64), np.asarray(f, np.int64)


def _summary(result):
    r = result.report
    return {"source_to_target_mean": r.source_to_target_mean,
            "source_to_target_max": r.source_to_target_max,
            "target_to_source_mean": r.target_to_source_mean,
            "target_to_source_max": r.target_to_source_max,
            "seconds": float(sum(s.seconds for s in r.stages))}


def normalise(generic, target, *, planes=None, symmetric=True, linear="similarity", levels=2,
              cells=4, margin=3.0, initial=None, iterations=20):
    """Match a generic bone onto a subject's bone surface.

    Parameters
    ----------
    generic : ((V, 3), (F, 3))
        Generic mesh, mm.
    target : ((Nt, 3), (Ft, 3))
        Subject's surface (e.g. :func:`conformation.bones.ct.isosurface`, decimated), mm.
    planes : list of (point, normal) or None
        Field-of-view planes of a partial scan (normals toward the missing part), e.g. from
        :func:`fov_planes`; None or empty: a whole scan, one stage.
    symmetric : bool
        The symmetric term in the surface stages.
    linear : {None, 'similarity', 'affine'}
        Global stage after the rigid one.
    levels, cells, iterations : int
        Lattice levels, level-0 cells, LM steps per stage (see :func:`match`).
    margin : float
        mm: generic vertices closer than this to a plane (after the global alignment) are left
        out of the partial generic, so it lies within the scanned region.
    initial : (4, 4) or None
        Starting global matrix (default: centroid alignment).

    Returns
    -------
    Normalised
    """
    gv, gf = (np.asarray(generic[0], np.float64), np.asarray(generic[1], np.int64))
    tv, tf = (np.asarray(target[0], np.float64), np.asarray(target[1], np.int64))
    # Each stage is a registration without landmarks (the matcher's global stages place the
    # generic from ``initial``); its surface match carries the transform the next stage starts from.
    if not planes:
        r = register((gv, gf), (tv, tf), symmetric=symmetric, linear=linear, levels=levels,
                      cells=cells, initial=initial, iterations=iterations).match
        return Normalised(r.vertices, gf, np.ones(len(gv), bool),
                          {"stages": ["whole"], "whole": _summary(r), **_summary(r)})
    # Stage 0: global pose of the whole generic; points past the cut are left out by the
    # matcher's border test, so the missing part does not pull.
    r0 = register((gv, gf), (tv, tf), symmetric=False, linear=linear, levels=0, initial=initial,
                   iterations=iterations).match
    aligned = r0.transform(gv)
    pv, pf, kept = cut_generic(aligned, gf, planes, margin=margin)
    # Stage 1: the partial generic (original coordinates) onto the partial surface.
    r1 = register((gv[kept], pf), (tv, tf), symmetric=symmetric, linear=linear, levels=levels,
                   cells=cells, initial=r0.transform.matrix, iterations=iterations).match
    # Stage 2: the whole generic through the partial match's transform. It takes every
    # kept vertex exactly onto its matched position and continues the deformation smoothly
    # (C0 trilinear, decaying to the global map one lattice cell past the measured part).
    # A second LM match of the whole generic onto its matched part (kept vertices paired,
    # rw up to 1e4) was tried and is unstable with the current matcher: lattice nodes that
    # only generic points past the cut reach drift by 20-300 mm (phantom, 700 vertices).
    whole = r1.transform(gv)
    measured = np.zeros(len(gv), bool)
    measured[kept] = True
    report = {"stages": ["global", "partial", "whole-by-partial-transform"],
              "global": _summary(r0), "partial": _summary(r1),
              "kept_vertices": int(len(kept)), "planes": [[np.asarray(p).tolist(),
                                                          np.asarray(n).tolist()]
                                                         for p, n in planes]}
    report.update(_summary(r1))
    return Normalised(whole, gf, measured, report)
