"""Phantom skulls and mandibles with known shape modes, and CT volumes voxelised from them.

The generic bones are solids: signed distance fields (negative inside) of smooth unions of
ellipsoids and capsules (cranium, skull base, brow, cheekbones and zygomatic arches, nasal
bridge, maxilla with its alveolar ridge, mastoids; orbits and the nasal aperture carved out)
and a mandible (a U-shaped body of two rows of capsules, rami, condyles, coronoid processes,
chin, alveolar ridge), meshed by marching cubes and simplified to the vertex budget.

A subject is the generic warped by known smooth *modes* (displacement fields, linear in their
coefficients, so the shape space has exactly that many dimensions)::

    skull(x)    = x + sum_k z_k phi_k(x)                       k = 1..4 (SKULL_MODES)
    mandible(x) = x + sum_k z_k psi_k(x) + sum_j w_j chi_j(x)  (MANDIBLE_COUPLED, _OWN)

``psi_k`` are the mandible's share of the skull modes (breadth widens the back of the jaw,
face height stretches it vertically, prognathism brings the chin forward): the mandible is
partly driven by the skull, and the part the skull modes explain is known. ``w`` are the
mandible's own modes (gonial angle, chin height).

Every field has its rotation and uniform-scale part (least squares over the generic bone's
vertices, about their centroid) taken out: Procrustes removes similarities, nonlinearly, so
a mode with a similarity part would not give the designed number of dimensions after
alignment. What is left beyond them is Procrustes' own curvature (its scale is second order
in the fields), kept small by the amplitudes. Translations are kept (Procrustes removes them
exactly) and the mandible's is the skull's field over it, so the jaw moves with the face.

Training subjects use a whitened design (the sample covariance of [z, w] is the identity),
so the sample variances are the designed ones and z and w are uncorrelated in the sample
too. Each subject is then posed by a small rigid motion.

CT: intensity in Hounsfield-like units (air -1000, soft tissue 40, bone 1000) with partial
volume over one voxel and Gaussian noise; the soft tissue is a 10 mm shell around the bones.
A partial scan stops at a field-of-view plane through the cranium (the method's partial
skulls).

Frame: millimetres, y up, the face toward +z, x toward the subject's left.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from conformation.phantom.sdf import cone, ellipsoid, smax, smin, taubin

__all__ = ["SKULL_MODES", "MANDIBLE_COUPLED", "MANDIBLE_OWN", "skull_sdf", "mandible_sdf",
           "GenericBones", "generic_bones", "skull_displacement", "mandible_displacement",
           "Subject", "make_subjects", "voxelise", "true_skull", "true_mandible",
           "write_skull_set"]

SKULL_MODES = ("cranial_length", "cranial_breadth", "face_height", "prognathism")
MANDIBLE_COUPLED = ("jaw_breadth<-cranial_breadth", "ramus_height<-face_height",
                    "chin_forward<-prognathism")
MANDIBLE_OWN = ("gonial_angle", "chin_height")
# Bone and tissue values (HU-like) of the voxelised CT.
AIR, TISSUE, BONE = -1000.0, 40.0, 1000.0
# Mandible mode amplitudes per SD: posterior breadth (fraction of x), vertical stretch
# (fraction of y - 10), chin forward (mm), gonial angle (mm), chin height (mm).
MANDIBLE_AMPLITUDES = (0.04, 0.06, 2.1, 1.8, 3.6)


# ----------------------------------------------------------------------------- fields


def _capsule(p, a, b, ra, rb=None):
    """Capsule from a to b, radius ra (to rb when given): the head phantom's primitive."""
    return cone(p, a, b, ra, ra if rb is None else rb)


def skull_sdf(p):
    """Signed distance bound (mm, negative inside) of the generic skull without mandible.

    Parameters
    ----------
    p : tuple of three arrays (x, y, z), mm, head frame
    """
    d = ellipsoid(p, (0, 40, -10), (70, 64, 90))                         # cranial vault
    d = smin(d, ellipsoid(p, (0, -12, -22), (54, 28, 58)), 14)          # skull base
    d = smin(d, ellipsoid(p, (0, 30, 52), (58, 30, 30)), 14)            # frontal / brow
    d = smin(d, ellipsoid(p, (0, -20, 52), (38, 30, 30)), 12)           # maxilla
    d = smin(d, ellipsoid(p, (0, -42, 55), (28, 8, 24)), 8)             # upper alveolar
    d = smin(d, _capsule(p, (0, 16, 74), (0, -6, 86), 5.0, 4.0), 6)      # nasal bridge
    for s in (-1, 1):
        d = smin(d, ellipsoid(p, (s * 46, -6, 48), (14, 12, 18)), 8)    # cheekbones
        d = smin(d, _capsule(p, (s * 52, -8, 40), (s * 60, -10, 0), 5.5), 8)  # zygomatic arch
        d = smin(d, ellipsoid(p, (s * 56, -24, -32), (9, 14, 9)), 8)    # mastoids
    for s in (-1, 1):
        d = smax(d, -ellipsoid(p, (s * 31, 10, 78), (16, 14, 16)), 4)   # orbits
    d = smax(d, -ellipsoid(p, (0, -16, 86), (11, 14, 12)), 3)           # nasal aperture
    return d


_ARCH = ((0, 68), (22, 58), (37, 40), (45, 18), (48, 0))   # (|x|, z) along the mandible body


def mandible_sdf(p):
    """Signed distance bound (mm, negative inside) of the generic mandible.

    Parameters
    ----------
    p : tuple of three arrays (x, y, z), mm, head frame
    """
    d = None
    for y, r in ((-66.0, 6.5), (-80.0, 7.5)):                 # body: two rows of capsules
        for s in (-1, 1):
            for (x0, z0), (x1, z1) in zip(_ARCH[:-1], _ARCH[1:]):
                c = _capsule(p, (s * x0, y, z0), (s * x1, y - (2 if x1 > 40 else 0), z1), r)
                d = c if d is None else smin(d, c, 6)
    d = smin(d, ellipsoid(p, (0, -86, 70), (14, 8, 8)), 6)              # chin
    d = smin(d, ellipsoid(p, (0, -64, 52), (24, 6, 20)), 6)             # lower alveolar
    for s in (-1, 1):
        d = smin(d, _capsule(p, (s * 48, -80, 0), (s * 50, -46, -4), 7.0, 6.0), 8)  # ramus
        d = smin(d, ellipsoid(p, (s * 50, -43, -4), (10, 5, 7)), 4)     # condyle
        d = smin(d, _capsule(p, (s * 46, -62, 14), (s * 44, -46, 20), 4.0, 2.5), 5)  # coronoid
    return d


# ----------------------------------------------------------------------------- meshing


def _mesh_sdf(sdf, lo, hi, voxel, n_vertices):
    """Marching cubes of ``sdf`` on a uniform grid, Taubin-smoothed, simplified to about
    ``n_vertices`` and oriented outward."""
    import fast_simplification
    from skimage.measure import marching_cubes

    axes = [np.arange(lo[k], hi[k] + voxel, voxel) for k in range(3)]
    grid = np.meshgrid(*axes, indexing="ij")
    field_ = sdf(tuple(g.astype(np.float32) for g in grid))
    verts, faces, _, _ = marching_cubes(field_, level=0.0, spacing=(voxel,) * 3)
    v = verts + np.array([a[0] for a in axes])
    f = faces.astype(np.int64)
    v = taubin(v, f)
    if n_vertices < len(v):
        v, f = fast_simplification.simplify(v.astype(np.float32), f.astype(np.int32),
                                            target_reduction=1.0 - n_vertices / len(v))
        v = taubin(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64), 2)
    f = np.asarray(f, dtype=np.int64)
    tri = v[f]
    if np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() < 0:
        f = f[:, ::-1]
    return np.asarray(v, dtype=np.float64), np.ascontiguousarray(f)


@dataclass
class GenericBones:
    """The generic skull and mandible: ``(V, 3)`` float64 mm vertices, ``(F, 3)`` int64
    faces each."""

    skull_vertices: np.ndarray
    skull_faces: np.ndarray
    mandible_vertices: np.ndarray
    mandible_faces: np.ndarray


def generic_bones(*, skull_vertices=4000, mandible_vertices=1500, voxel=1.5):
    """Mesh the generic bones.

    Parameters
    ----------
    skull_vertices, mandible_vertices : int
        Vertex budgets after simplification. The defaults give a full-size generic of at
        least 3,000 skull and 1,000 mandible vertices (closed and outward); tests pass
        smaller budgets with a coarser ``voxel``.
    voxel : float
        Marching-cubes grid step, mm (coarser is faster, for tests).

    Returns
    -------
    GenericBones
    """
    sv, sf = _mesh_sdf(skull_sdf, (-80, -60, -110), (80, 110, 100), voxel, skull_vertices)
    mv, mf = _mesh_sdf(mandible_sdf, (-66, -100, -16), (66, -34, 84), voxel,
                       mandible_vertices)
    return GenericBones(sv, sf, mv, mf)


# ----------------------------------------------------------------------------- modes


def _step(t, a, b):
    """Smoothstep from 0 at t = a to 1 at t = b."""
    s = np.clip((t - a) / (b - a), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def _skull_fields(p, z):
    """The skull modes as designed (before the similarity part is projected out)."""
    x, y, zz = p[:, 0], p[:, 1], p[:, 2]
    vault = _step(y, -20.0, 20.0)
    face = 1.0 - _step(y, -10.0, 20.0)
    front = _step(zz, 15.0, 60.0)
    d = np.zeros_like(p)
    d[:, 2] += z[0] * 0.055 * (zz + 10.0) * vault
    d[:, 0] += z[1] * 0.06 * x * vault
    d[:, 1] += z[2] * 0.10 * (y - 10.0) * face
    d[:, 2] += z[3] * 7.0 * face * front
    return d


def _mandible_fields(p, c):
    """The mandible modes as designed; c (6,) = [z (4,), w (2,)]."""
    x, y, zz = p[:, 0], p[:, 1], p[:, 2]
    d = np.zeros_like(p)
    d[:, 0] += c[1] * MANDIBLE_AMPLITUDES[0] * x * (1.0 - _step(zz, 10.0, 60.0))
    d[:, 1] += c[2] * MANDIBLE_AMPLITUDES[1] * (y - 10.0)
    d[:, 2] += c[3] * MANDIBLE_AMPLITUDES[2] * _step(zz, 40.0, 65.0)
    gon = np.exp(-((np.abs(x) - 48.0) ** 2 + (y + 80.0) ** 2 + zz ** 2) / (2 * 14.0 ** 2))
    d[:, 1] -= c[4] * MANDIBLE_AMPLITUDES[3] * gon
    d[:, 2] -= c[4] * MANDIBLE_AMPLITUDES[3] * gon
    chin = np.exp(-(x ** 2 + (y + 90.0) ** 2 + (zz - 66.0) ** 2) / (2 * 16.0 ** 2))
    d[:, 1] -= c[5] * MANDIBLE_AMPLITUDES[4] * chin
    return d


_DEFAULT_REFERENCE = {}
_SIMILARITY_PARTS = {}


def _default_reference(which):
    """Vertices of the default generic bone (:func:`generic_bones` with its defaults)."""
    if not _DEFAULT_REFERENCE:
        g = generic_bones()
        _DEFAULT_REFERENCE.update(skull=g.skull_vertices, mandible=g.mandible_vertices)
    return _DEFAULT_REFERENCE[which]


def _similarity_parts(fields, n_modes, reference):
    """Rotation + uniform-scale part of every unit mode field at the reference vertices.

    Least squares over the 7 infinitesimal similarities (3 translations, 3 rotations and a
    uniform scale about the centroid c) in the vertex-coordinate inner product. Returns
    c (3,) and A (K, 3, 3) with the part of mode k equal to (x - c) @ A[k].T. The
    translations are not returned: Procrustes removes them exactly and linearly, and keeping
    them keeps the mandible under the skull when the face lengthens.
    """
    ref = np.ascontiguousarray(reference, dtype=np.float64)
    key = (n_modes, fields.__name__, ref.shape, hash(ref.tobytes()))
    if key in _SIMILARITY_PARTS:
        return _SIMILARITY_PARTS[key]
    c = ref.mean(axis=0)
    q = ref - c
    basis = [np.broadcast_to(np.eye(3)[i], q.shape) for i in range(3)]
    basis += [np.cross(np.eye(3)[i], q) for i in range(3)] + [q]
    b = np.stack([v.ravel() for v in basis], axis=1)            # (3V, 7)
    a = np.zeros((n_modes, 3, 3))
    for k in range(n_modes):
        unit = np.zeros(n_modes)
        unit[k] = 1.0
        coef = np.linalg.lstsq(b, fields(ref, unit).ravel(), rcond=None)[0]
        om, s = coef[3:6], coef[6]
        # (x - c) @ A.T = om x (x - c) + s (x - c)
        a[k] = np.array([[0, -om[2], om[1]], [om[2], 0, -om[0]], [-om[1], om[0], 0]]) \
            + s * np.eye(3)
    _SIMILARITY_PARTS[key] = (c, a)
    return c, a


def _projected(fields, coefficients, points, reference):
    p = np.asarray(points, dtype=np.float64)
    coefficients = np.asarray(coefficients, dtype=np.float64)
    c, a = _similarity_parts(fields, len(coefficients), reference)
    return fields(p, coefficients) - (p - c) @ np.einsum("k,kij->ij", coefficients, a).T


def skull_displacement(points, z, *, reference=None):
    """Displacement (N, 3) mm of the skull modes at ``points`` (N, 3) for coefficients z (4,).

    phi_1 cranial length: the vault stretches front-back (5.5 % of z + 10, above the orbits);
    phi_2 cranial breadth: the vault widens (6 % of x); phi_3 face height: the face below the
    orbits stretches downward (10 % of y - 10); phi_4 prognathism: the lower face moves forward
    (up to 7 mm at the front). From each field its rotation and uniform-scale part (least
    squares at the reference vertices, about their centroid) is taken out: a similarity is
    what Procrustes removes, and removes nonlinearly, so without this the aligned shapes would
    not span the designed 4 dimensions. What remains is an affine-corrected smooth field,
    defined everywhere (the CT's inverse warp uses it off the mesh).

    Parameters
    ----------
    points : (N, 3) float, mm
    z : (4,) float, SD units
    reference : (V, 3) float, optional
        Vertices whose inner product defines the projection: the generic skull's vertices
        (default: those of :func:`generic_bones` with its default arguments).
    """
    ref = _default_reference("skull") if reference is None else reference
    return _projected(_skull_fields, np.asarray(z, dtype=np.float64).reshape(4), points, ref)


_JAW_TRANSLATIONS = {}


def _jaw_translations(reference, skull_reference):
    """(4, 3) mm: per skull mode, how far the mandible is carried (the mean of the skull's
    projected field over the mandible's vertices) minus the mean of the mandible's own
    projected share, so the jaw moves with the face it hangs from."""
    key = (hash(np.ascontiguousarray(reference, dtype=np.float64).tobytes()),
           hash(np.ascontiguousarray(skull_reference, dtype=np.float64).tobytes()))
    if key not in _JAW_TRANSLATIONS:
        t = np.zeros((4, 3))
        for k in range(4):
            unit = np.zeros(6)
            unit[k] = 1.0
            carried = skull_displacement(reference, unit[:4], reference=skull_reference)
            own = _projected(_mandible_fields, unit, reference, reference)
            t[k] = carried.mean(axis=0) - own.mean(axis=0)
        _JAW_TRANSLATIONS[key] = t
    return _JAW_TRANSLATIONS[key]


def mandible_displacement(points, z, w, *, reference=None, skull_reference=None):
    """Displacement (N, 3) mm of the mandible: its share of the skull modes z (4,) and its
    own modes w (2,).

    The skull's breadth widens the back of the jaw (4 % of x, fading toward the chin), its
    face height stretches the mandible vertically (6 % of y - 10), its prognathism brings the
    chin forward (2.1 mm); cranial length does not deform the jaw. Own modes: gonial angle
    (the gonion moves down and back, 1.8 mm), chin height (the symphysis lengthens downward,
    3.6 mm); amplitudes per SD in :data:`MANDIBLE_AMPLITUDES`. They are chosen so the five
    fields, with their similarity part out, each carry more than 5 % of the variance (a near
    combination of x, y and z stretches would be almost a uniform scale, which Procrustes
    takes out) and so the aligned shapes' curvature (Procrustes scale is second order in the
    fields) stays well below the registration noise. As for the skull, each field's rotation
    and uniform-scale part at the reference vertices is taken out; its translation is
    replaced by the mean of the skull's field over the mandible, so the jaw moves with the
    face (translation is what Procrustes removes exactly and linearly).

    Parameters
    ----------
    points : (N, 3) float, mm
    z : (4,) float, SD units
    w : (2,) float, SD units
    reference, skull_reference : (V, 3) float, optional
        The generic mandible's and skull's vertices (default: those of
        :func:`generic_bones` with its default arguments).
    """
    ref = _default_reference("mandible") if reference is None else reference
    sref = _default_reference("skull") if skull_reference is None else skull_reference
    c = np.concatenate([np.asarray(z, dtype=np.float64).reshape(4),
                        np.asarray(w, dtype=np.float64).reshape(2)])
    return _projected(_mandible_fields, c, points, ref) + c[:4] @ _jaw_translations(ref, sref)


# ----------------------------------------------------------------------------- subjects


@dataclass
class Subject:
    """One phantom subject.

    Attributes
    ----------
    name : str
    role : {'train', 'test'}
    z : (4,) float64
        Skull mode coefficients (SD units of the design).
    w : (2,) float64
        Mandible's own mode coefficients.
    pose : (4, 4) float64
        Rigid placement of both bones in the scanner (head-frame axes).
    fov_top : float or None
        Partial scans: the field of view ends at this height y (mm, scanner frame).
    """

    name: str
    role: str
    z: np.ndarray
    w: np.ndarray
    pose: np.ndarray
    fov_top: float | None = None
    meta: dict = field(default_factory=dict)


def _whitened(rng, n, k):
    """n x k design with zero mean and identity sample covariance (n > k)."""
    x = rng.standard_normal((n, k))
    x -= x.mean(axis=0)
    u, _, vt = np.linalg.svd(x, full_matrices=False)
    return u @ vt * np.sqrt(n - 1)


def _pose(rng, degrees=4.0, mm=4.0):
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(np.radians(degrees) * rng.uniform(-1, 1, 3)).as_matrix()
    m[:3, 3] = rng.uniform(-mm, mm, 3)
    return m


def make_subjects(*, n_train=12, n_test=2, seed=0, partial_every=2):
    """Phantom subjects: a whitened training design and random held-out subjects.

    Parameters
    ----------
    n_train, n_test : int
    seed : int
    partial_every : int
        Every ``partial_every``-th subject (1-based odd ones: 2nd, 4th...) is a partial scan
        whose field of view ends between y = 55 and 80 mm; 0: none.

    Returns
    -------
    list of Subject
    """
    rng = np.random.default_rng(seed)
    k = len(SKULL_MODES) + len(MANDIBLE_OWN)
    if n_train <= k:
        raise ValueError(f"n_train: expected more than {k} training subjects, found {n_train}")
    design = np.concatenate([_whitened(rng, n_train, k),
                             np.clip(rng.standard_normal((n_test, k)), -2, 2)])
    out = []
    for i, row in enumerate(design):
        role = "train" if i < n_train else "test"
        partial = partial_every and (i % partial_every == partial_every - 1)
        out.append(Subject(name=f"S{i + 1:02d}", role=role, z=row[:4].copy(),
                           w=row[4:].copy(), pose=_pose(rng),
                           fov_top=float(rng.uniform(55.0, 80.0)) if partial else None))
    return out


def _apply(m, p):
    return p @ m[:3, :3].T + m[:3, 3]


def true_skull(generic, subject):
    """The subject's skull: generic vertices warped and posed, (V, 3) float64 mm (full,
    also where the scan does not reach)."""
    v = generic.skull_vertices
    return _apply(subject.pose, v + skull_displacement(v, subject.z, reference=v))


def true_mandible(generic, subject):
    """The subject's mandible, (V, 3) float64 mm."""
    v = generic.mandible_vertices
    return _apply(subject.pose, v + mandible_displacement(
        v, subject.z, subject.w, reference=v, skull_reference=generic.skull_vertices))


def _inverse_warp(y, displacement, iterations=12):
    """x with x + displacement(x) = y by fixed-point iteration (the fields are smooth with
    gradients well below 1, so the iteration contracts)."""
    x = y.copy()
    for _ in range(iterations):
        x = y - displacement(x)
    return x


def voxelise(subject, *, voxel=1.5, noise=40.0, seed=0, lo=(-92, -116, -116),
             hi=(92, 112, 108), generic=None):
    """CT volume of a subject: bones warped by its modes, posed, with tissue and noise.

    Parameters
    ----------
    subject : Subject
    voxel : float
        Isotropic voxel size, mm.
    noise : float
        Gaussian noise SD in HU.
    seed : int
    lo, hi : (3,) float
        Scanner box (head-frame axes), mm; a partial subject's box stops at ``fov_top``.
    generic : GenericBones, optional
        The generic bones whose vertices define the modes' similarity projection (see
        :func:`skull_displacement`); default: :func:`generic_bones` with its defaults.

    Returns
    -------
    conformation.bones.ct.Volume
        Space LPS with directions such that :func:`conformation.bones.ct.head_frame` is the
        scanner's head-frame box (axes x left, y up, z front).
    """
    from conformation.bones.ct import Volume

    hi = list(hi)
    if subject.fov_top is not None:
        hi[1] = min(hi[1], subject.fov_top)
    axes = [np.arange(lo[k], hi[k] + 1e-9, voxel) for k in range(3)]
    shape = tuple(len(a) for a in axes)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inv = np.linalg.inv(subject.pose)
    local = _apply(inv, grid)
    rs = None if generic is None else generic.skull_vertices
    rm = None if generic is None else generic.mandible_vertices
    xs = _inverse_warp(local, lambda x: skull_displacement(x, subject.z, reference=rs))
    xm = _inverse_warp(local, lambda x: mandible_displacement(x, subject.z, subject.w,
                                                              reference=rm,
                                                              skull_reference=rs))
    ds = skull_sdf(tuple(xs[:, k].astype(np.float32) for k in range(3)))
    dm = mandible_sdf(tuple(xm[:, k].astype(np.float32) for k in range(3)))
    d = np.minimum(ds, dm)
    bone = np.clip(0.5 - d / voxel, 0.0, 1.0)
    tissue = np.clip(0.5 - (d - 10.0) / voxel, 0.0, 1.0)
    rng = np.random.default_rng(seed)
    values = AIR + (TISSUE - AIR) * tissue + (BONE - TISSUE) * bone
    values = values + noise * rng.standard_normal(values.shape)
    data = values.reshape(shape).astype(np.float32)
    # Head axes in LPS: left = +L, up = +S, front = -P.
    directions = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    origin_head = np.array([a[0] for a in axes])
    origin_lps = np.array([origin_head[0], -origin_head[2], origin_head[1]])
    return Volume(data, (voxel,) * 3, origin_lps, directions, "LPS",
                  f"phantom subject {subject.name}")


# ----------------------------------------------------------------------------- files


def write_skull_set(folder, *, seed=0, n_train=12, n_test=2, voxel=1.5, noise=40.0,
                    skull_vertices=4000, mandible_vertices=1500, mesh_voxel=1.5, quiet=True):
    """Write the generic bones, every subject's CT and its ground truth.

    Layout::

        generic/skull.ply generic/mandible.ply
        S01/ct.nrrd S01/truth_skull.ply S01/truth_mandible.ply S01/truth.json ...
        truth.json      modes, design, roles, partial scans, mode descriptions

    Parameters
    ----------
    folder : path
    seed : int
    n_train, n_test : int
    voxel, noise : float
        CT voxel size (mm) and noise SD (HU).
    skull_vertices, mandible_vertices : int
    mesh_voxel : float
        Marching-cubes step of the generic meshes, mm.
    quiet : bool

    Returns
    -------
    list of Subject
    """
    from conformation.bones.ct import write_nrrd
    from conformation.meshio import save_mesh
    from render.progress import progress_bar
    from runtime.atomic import atomic_path

    folder = Path(folder)
    (folder / "generic").mkdir(parents=True, exist_ok=True)
    generic = generic_bones(skull_vertices=skull_vertices, mandible_vertices=mandible_vertices,
                            voxel=mesh_voxel)
    save_mesh(folder / "generic" / "skull.ply", generic.skull_vertices, generic.skull_faces)
    save_mesh(folder / "generic" / "mandible.ply", generic.mandible_vertices,
              generic.mandible_faces)
    subjects = make_subjects(n_train=n_train, n_test=n_test, seed=seed)
    with progress_bar(total=len(subjects), desc="phantom skulls", unit="subject",
                      quiet=quiet) as bar:
        for i, s in enumerate(subjects):
            d = folder / s.name
            d.mkdir(exist_ok=True)
            write_nrrd(d / "ct.nrrd", voxelise(s, voxel=voxel, noise=noise, seed=seed + i,
                                               generic=generic))
            save_mesh(d / "truth_skull.ply", true_skull(generic, s), generic.skull_faces)
            save_mesh(d / "truth_mandible.ply", true_mandible(generic, s),
                      generic.mandible_faces)
            with atomic_path(d / "truth.json") as tmp:
                tmp.write_text(json.dumps(_subject_json(s), indent=1))
            bar.update(1)
    summary = {"skull_modes": SKULL_MODES, "mandible_coupled": MANDIBLE_COUPLED,
               "mandible_own": MANDIBLE_OWN, "seed": seed, "voxel_mm": voxel,
               "noise_hu": noise, "subjects": [_subject_json(s) for s in subjects]}
    with atomic_path(folder / "truth.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=1))
    return subjects


def _subject_json(s):
    return {"name": s.name, "role": s.role, "z": s.z.tolist(), "w": s.w.tolist(),
            "pose": s.pose.tolist(), "fov_top": s.fov_top}
