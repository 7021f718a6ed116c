"""One registration: a source mesh brought onto a target surface from named landmarks.

The source is any mesh to put in correspondence with a target: a user's head or an avatar rig
onto a speaker's face, a generic head onto a session's fleshpoints, a generic bone onto a
subject's bone surface. :func:`register` composes, in order:

1. the *similarity* of the landmark pairs (the names both sides have; rotation, translation and
   one scale, :func:`conformation.matching.matcher.similarity_from_pairs`), which also brings the
   source to the target's units (a glTF head in metres onto a speaker in mm: scale ~1000);
2. when ``levels`` is given, the project's matcher (:func:`conformation.matching.match`: its
   global stages, then ``levels`` lattice levels) from there onto the target surface, the
   landmark pairs weighing in; with ``facing_mm`` only the part of the source within that distance
   of the target, facing the same way, takes part (the back of a whole head would be pulled onto a
   face-only target), and the free-form part of the transform found is extended smoothly over the
   rest (:func:`~.deform.extend_displacements`);
3. the *dense correspondence*: each registered source vertex's closest place on the target
   (triangle and barycentric coordinates, :func:`~.surface.locate`), computed when first asked
   for, so that anything defined on the target's vertices (a speaker's mean and basis, a frame)
   can be read at the source's vertices with :meth:`Registration.on_target`.

Without landmarks (fewer than three pairs) the matcher's global stages place the source from
``initial`` (or the centroids), as a bone normalisation does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from runtime.errors import InputError

__all__ = ["Registration", "RegistrationError", "register"]


class RegistrationError(InputError):
    """Meshes or landmarks that cannot be registered as given."""


@dataclass
class Registration:
    """A source mesh registered onto a target surface (see the module docstring).

    Attributes
    ----------
    vertices : (V, 3) float64, the registered source, in the target's units
    placed : (V, 3) float64, the source after the landmark similarity only
    similarity : (4, 4) float64, source coordinates to target coordinates (identity without pairs)
    scale : float, the similarity's scale (target units per source unit)
    pairs : list of str, the landmark names both sides have
    landmark_errors : dict str -> float, |registered source landmark - target landmark|, target units
    target_vertices : (Vt, 3) float64, target_faces : (Ft, 3) int64 or None
    match : conformation.matching.MatchResult or None, the surface match when ``levels`` was given
    part : (V,) bool or None, the source vertices that took part in the match (``facing_mm``)
    """

    vertices: np.ndarray
    placed: np.ndarray
    similarity: np.ndarray
    scale: float
    pairs: list
    landmark_errors: dict
    target_vertices: np.ndarray
    target_faces: np.ndarray | None
    match: object = None
    part: np.ndarray | None = None
    _places: tuple | None = field(default=None, repr=False)

    def _correspondence(self):
        if self._places is None:
            if self.target_faces is None:
                raise RegistrationError("registration: the dense correspondence needs a target with faces, "
                                        "found a point set")
            from conformation.registration.surface import locate

            self._places = locate(self.target_vertices, self.target_faces, self.vertices)
        return self._places

    @property
    def triangles(self):
        """(V,) int64: the target triangle each registered source vertex lies closest to."""
        return self._correspondence()[0]

    @property
    def barycentric(self):
        """(V, 3) float64: its barycentric coordinates in that triangle."""
        return self._correspondence()[1]

    @property
    def residual(self):
        """(V,) float64: each registered source vertex's distance to the target, target units."""
        return self._correspondence()[2]

    def on_target(self, vertices):
        """The source vertices' places on vertices in correspondence with the target.

        Parameters
        ----------
        vertices : (..., Vt, 3) float, e.g. a speaker's mean (Vt, 3) or basis (P, Vt, 3)

        Returns
        -------
        (..., V, 3) float64
        """
        from conformation.registration.surface import place

        return place(vertices, self.target_faces, self.triangles, self.barycentric)

    def summary(self):
        """A dict for provenance: scale, pairs, landmark and surface distances."""
        out = {"scale": self.scale, "pairs": list(self.pairs),
               "landmark_errors": {k: float(v) for k, v in self.landmark_errors.items()}}
        if self.target_faces is not None:
            r = self.residual
            out["surface_mm"] = {"mean": float(r.mean()), "p95": float(np.percentile(r, 95)), "max": float(r.max())}
        if self.match is not None:
            out["match"] = {k: v for k, v in self.match.report.to_dict().items()
                            if k in ("source_to_target", "target_to_source", "landmarks", "seconds")}
        return out


def _mesh(obj, what, *, faces_required):
    if isinstance(obj, (tuple, list)) and len(obj) == 2:
        v, f = obj
    elif hasattr(obj, "vertices"):
        v, f = obj.vertices, getattr(obj, "faces", None)
    else:
        v, f = obj, None
    v = np.asarray(v, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise RegistrationError(f"{what}: vertices: expected an (N, 3) array, found shape {v.shape}")
    if not np.isfinite(v).all():
        raise RegistrationError(f"{what}: vertices: expected finite coordinates, found NaN or infinity")
    if f is not None:
        f = np.asarray(f, dtype=np.int64)
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise RegistrationError(f"{what}: faces: expected an (F, 3) array of triangles, found shape {f.shape}")
        if f.min() < 0 or f.max() >= len(v):
            raise RegistrationError(f"{what}: faces: expected vertex indices in [0, {len(v)}), "
                                    f"found {f.min()}..{f.max()}")
    elif faces_required:
        raise RegistrationError(f"{what}: faces: expected a mesh with triangles, found none")
    return v, f


def _marks(marks, vertices, what):
    """Dict name -> (3,) point from {name: vertex index or [x, y, z]}."""
    out = {}
    for name, m in (marks or {}).items():
        m = np.asarray(m)
        if m.ndim == 0 and np.issubdtype(m.dtype, np.integer):
            i = int(m)
            if not 0 <= i < len(vertices):
                raise RegistrationError(f"{what}: landmark {name!r}: expected a vertex index in "
                                        f"[0, {len(vertices)}), found {i}")
            out[name] = vertices[i]
        elif m.shape == (3,) and np.isfinite(m.astype(np.float64)).all():
            out[name] = m.astype(np.float64)
        else:
            raise RegistrationError(f"{what}: landmark {name!r}: expected a vertex index or [x, y, z], "
                                    f"found {m.tolist()}")
    return out


def _submesh(vertices, faces, mask, where):
    keep = mask[faces].all(axis=1)
    used = np.unique(faces[keep])
    index = -np.ones(len(vertices), dtype=np.int64)
    index[used] = np.arange(len(used))
    if len(used) < 10:
        raise RegistrationError(f"{where}: only {len(used)} source vertices face the target surface: check the "
                                "landmarks (they place the source on the target)")
    return vertices[used], index[faces[keep]], used


def register(source, target, landmarks=None, *, levels=None, facing_mm=None, linear="similarity",
             symmetric=False, rw=10.0, iterations=20, cells=4, initial=None, mu=3e-3, eps=3e-4,
             laplacian="cotangent", where="registration", **match_options):
    """Register a source mesh onto a target surface (module docstring).

    Parameters
    ----------
    source : (vertices (V, 3), faces (F, 3)), a mesh-like with ``vertices`` and ``faces``
    target : (vertices (Vt, 3), faces (Ft, 3) or None), a mesh-like, or an (Vt, 3) point set
    landmarks : (source_marks, target_marks) or None
        Each a dict ``{name: vertex index}`` or ``{name: [x, y, z]}`` (in its mesh's own units);
        the names both have are the pairs. At least three pairs place the source by their
        similarity; fewer need ``levels`` (the matcher then places it).
    levels : int or None
        None: the similarity only. 0: then the matcher's global stages on the surface; n > 0:
        also n lattice levels (:func:`conformation.matching.match`).
    facing_mm : float or None
        Only the source part within this distance of the target (after the similarity), facing
        the same way, is matched; the rest follows smoothly.
    linear, symmetric, rw, iterations, cells, initial, **match_options
        Passed to :func:`conformation.matching.match`.
    mu, eps, laplacian
        The smooth extension beyond the matched part (:func:`~.deform.extend_displacements`).
    where : str
        What the source is (a file name), for error messages.

    Returns
    -------
    Registration

    Raises
    ------
    RegistrationError
        Malformed meshes or landmarks, too few pairs without ``levels``, a source part that does
        not face the target.
    """
    from conformation.matching.matcher import match, similarity_from_pairs

    sv, sf = _mesh(source, f"{where}: source", faces_required=levels is not None)
    tv, tf = _mesh(target, f"{where}: target", faces_required=facing_mm is not None)
    source_marks, target_marks = landmarks if landmarks is not None else ({}, {})
    s_pts, t_pts = _marks(source_marks, sv, f"{where}: source"), _marks(target_marks, tv, f"{where}: target")
    pairs = [n for n in s_pts if n in t_pts]
    if len(pairs) >= 3:
        sim = similarity_from_pairs(np.array([s_pts[n] for n in pairs]), np.array([t_pts[n] for n in pairs]),
                                    scale=True)
    elif levels is None:
        raise RegistrationError(f"{where}: landmarks: expected at least 3 names both meshes have, found {pairs}")
    else:
        sim = np.eye(4)
    scale = float(np.cbrt(np.linalg.det(sim[:3, :3])))
    placed = sv @ sim[:3, :3].T + sim[:3, 3]
    # A landmark on a vertex is that vertex of the placed mesh (the same numbers as its row).
    placed_marks = {n: (placed[int(np.asarray(m))] if np.asarray(m).ndim == 0 else s_pts[n] @ sim[:3, :3].T + sim[:3, 3])
                    for n, m in (source_marks or {}).items()}
    vertices, result, part = placed, None, None
    if levels is not None:
        options = dict(symmetric=symmetric, rw=rw, linear=linear, levels=levels, iterations=iterations, cells=cells,
                       initial=initial, **match_options)
        marks = dict(source_landmarks=placed_marks or None, target_landmarks=t_pts or None)
        if facing_mm is None:
            result = match((placed, sf), (tv, tf) if tf is not None else tv, **marks, **options)
            vertices = result.vertices
        else:
            from conformation.registration.deform import extend_displacements
            from conformation.registration.surface import facing_vertices

            part = facing_vertices(placed, sf, tv, tf, facing_mm)
            sub_v, sub_f, used = _submesh(placed, sf, part, where)
            result = match((sub_v, sub_f), (tv, tf), **marks, **options)
            affine = result.transform.linear(placed)
            vertices = affine + extend_displacements(placed, sf, used, result.vertices - affine[used], mu=mu, eps=eps,
                                                     laplacian=laplacian)
    errors = {}
    if pairs:
        at = {n: (vertices[int(np.asarray(source_marks[n]))] if np.asarray(source_marks[n]).ndim == 0
                  else placed_marks[n]) for n in pairs}
        errors = {n: float(np.linalg.norm(at[n] - t_pts[n])) for n in pairs}
    return Registration(vertices=vertices, placed=placed, similarity=sim, scale=scale, pairs=pairs,
                        landmark_errors=errors, target_vertices=tv, target_faces=tf, match=result, part=part)
