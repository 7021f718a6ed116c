"""The phantom speaker: a synthetic head with known ground-truth articulation.

``make_phantom(seed)`` builds a head that reads as a human head at a glance (cranium, brow,
eyes, nose, lips around a real mouth opening, chin, jaw line, ears, neck; about 8,000
vertices, UVs, procedural skin textures), with seeded anatomy. ``Phantom.shape(alpha)`` is
the ground-truth motion: six real articulations with the default parameter names and sign
rules (``jaw_open`` is a rotation about the condyle axis, so it is nonlinear in alpha).
``phantom_package(seed)`` fits the linear model ``M + sum_k alpha_k A_k`` (Eq. 4) to that
motion by least squares and returns a conformation package with three key textures in
``convex`` mode. The real builder replaces the fit; the ground truth stays for its tests.

Geometry: :mod:`conformation.phantom.sdf`; motion: :mod:`conformation.phantom.motion`;
atlas: :mod:`conformation.phantom.uv`; textures: :mod:`conformation.phantom.texture`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from conformation.phantom.motion import AMPLITUDES, MotionRig, make_rig
from conformation.phantom.sdf import build_mesh, draw_anatomy, head_sdf, layout
from conformation.phantom.texture import KEY_NAMES, paint_key_textures
from conformation.phantom.uv import MOUTH_DEPTH0, body_uv, cut_mesh, mouth_uv

__all__ = ["Phantom", "LinearFit", "make_phantom", "fit_linear_model", "phantom_package",
           "KEY_WEIGHTS", "N_PARAMETERS"]

GENERATOR = "conformation.phantom.head"
N_PARAMETERS = 6
# Convex-mode key weights Wt (3, P + 1) on [1, jaw_open, lip_round, lip_open, lip_raise,
# jaw_advance, larynx]: rounding favours keys 0/1 over 2, opening (lips or jaw) 1/2 over 0.
KEY_WEIGHTS = np.array([
    [1 / 3, -0.15, 0.5, -0.5, 0.0, 0.0, 0.0],   # rounded-closed [u]
    [1 / 3, 0.15, 0.5, 0.5, 0.0, 0.0, 0.0],     # rounded-open [S]
    [1 / 3, 0.15, -0.5, 0.5, 0.0, 0.0, 0.0],    # spread-open [i]
])


@dataclass
class Phantom:
    """A synthetic speaker and its ground truth.

    Attributes
    ----------
    seed : int
    anatomy : dict of str -> float
        Seeded measures (millimetres) plus the derived ``condyle_y``, ``condyle_z`` (the
        left-right jaw axis), ``mouth_y`` (stomion height) and ``larynx_y``, ``larynx_z``.
    neutral : (V, 3) float64, millimetres
    faces : (F, 3) int32, counter-clockwise seen from outside
    uv : (V, 2) float64 in [0, 1]; vertices are split at the UV seams
    texture_size : int
    landmarks : dict of str -> int (vertex indices)
    interior : (V,) bool
        Vertices inside the mouth (the dark interior chart).
    """

    seed: int
    anatomy: dict
    neutral: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    texture_size: int
    landmarks: dict
    interior: np.ndarray
    rig: MotionRig = field(repr=False)
    _textures: np.ndarray | None = field(default=None, repr=False)

    def shape(self, alpha):
        """Ground-truth vertex positions at ``alpha`` ((6,) or (N, 6), SD units).

        Returns
        -------
        (V, 3) or (N, V, 3) float64, millimetres
        """
        return self.rig.shape(alpha)

    def key_textures(self):
        """Key textures rounded-closed, rounded-open, spread-open.

        Returns
        -------
        (3, H, W, 3) uint8, H = W = texture_size, row 0 the top of the image (v = 1)
        """
        if self._textures is None:
            self._textures = paint_key_textures(self.uv, self.neutral, self.faces, ~self.interior,
                                                self.anatomy, self.seed, self.texture_size)
        return self._textures.copy()


def _profile_extremum(v, candidates, y_lo, y_hi, sign):
    """Index of the most anterior (sign=+1) or most posterior (-1) point of the midline profile.

    The profile is the front surface of the midline strip: in each 1 mm height bin the vertex
    with the largest z. Searching it, not the whole strip, keeps the back of the head and the
    hidden sides of the nose out of "deepest point" searches (nasion, subnasale).
    """
    idx = np.flatnonzero(candidates & (v[:, 1] > y_lo) & (v[:, 1] < y_hi))
    if len(idx) == 0:
        raise RuntimeError(f"phantom landmark: no midline vertex between y={y_lo:.1f} and {y_hi:.1f} mm")
    bins = np.floor(v[idx, 1]).astype(np.int64)
    order = np.lexsort((-v[idx, 2], bins))                # by bin, then front-most first
    first = np.ones(len(order), bool)
    first[1:] = bins[order][1:] != bins[order][:-1]
    front = idx[order[first]]
    return int(front[np.argmax(sign * v[front, 2])])


def _landmarks(v, exterior, anatomy, lip_edge):
    """Anthropometric landmarks as vertex indices on the neutral exterior surface."""
    L = layout(anatomy)
    sx, sy = L["sx"], L["sy"]
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    mid = exterior & (np.abs(x) < 2.5) & (z > 0)
    ym = L["mouth_y"] * sy
    ny = L["nasion_y"] * sy

    def pick(mask, score, name):
        idx = np.flatnonzero(mask)
        if len(idx) == 0:
            raise RuntimeError(f"phantom landmark {name!r}: no candidate vertex")
        return int(idx[np.argmax(score[idx])])

    out = {}
    out["pronasale"] = _profile_extremum(v, mid, ym + 10, ny, +1)
    yp = y[out["pronasale"]]
    out["subnasale"] = _profile_extremum(v, mid, ym + 4, yp - 1, -1)
    ys = y[out["subnasale"]]
    out["labrale_superius"] = _profile_extremum(v, mid, ym + 0.5, ys, +1)
    out["labrale_inferius"] = _profile_extremum(v, mid, ym - 20, ym - 0.5, +1)
    yi = y[out["labrale_inferius"]]
    out["pogonion"] = _profile_extremum(v, mid, ym - 60 * sy, yi - 8, +1)
    zp = z[out["pogonion"]]
    chin = mid & (z > zp - 30) & (y < y[out["pogonion"]])
    out["menton"] = pick(chin, -y, "menton")
    out["gnathion"] = pick(chin, z - y, "gnathion")    # on the chin contour, at 45 degrees
    out["nasion"] = _profile_extremum(v, mid, ny - 10, ny + 12, -1)
    out["glabella"] = _profile_extremum(v, mid, y[out["nasion"]] + 3, ny + 30, +1)
    out["vertex"] = pick(exterior, y, "vertex")
    out["laryngeal_prominence"] = _profile_extremum(
        v, mid, anatomy["larynx_y"] - 18, anatomy["larynx_y"] + 18, +1)
    # Mouth corners: the extreme points of the lip-to-interior boundary.
    out["cheilion_l"] = pick(lip_edge, x, "cheilion_l")
    out["cheilion_r"] = pick(lip_edge, -x, "cheilion_r")
    front = exterior & (z > 40)
    for s, tag in ((1, "l"), (-1, "r")):
        for name, dx in (("exocanthion", 12.5), ("endocanthion", -12.5)):
            target = np.array([s * (L["eye_x"] + dx) * sx, L["eye_y"] * sy])
            d2 = (x - target[0]) ** 2 + (y - target[1]) ** 2
            out[f"{name}_{tag}"] = pick(front, -d2, f"{name}_{tag}")
    return out


def make_phantom(seed: int = 0, *, texture_size: int = 512) -> Phantom:
    """Build the phantom speaker of ``seed``.

    Parameters
    ----------
    seed : int
        Seeds the anatomy (seed 0 is the nominal speaker) and the skin noise.
    texture_size : int
        Height and width of the key textures, texels (>= 16).

    Returns
    -------
    Phantom
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(texture_size, (int, np.integer)) or texture_size < 16:
        raise ValueError(f"texture_size must be an integer >= 16, got {texture_size!r}")
    anatomy = draw_anatomy(int(seed))
    L = layout(anatomy)
    vertices, faces = build_mesh(anatomy)

    # Mouth interior: the carved surface lies inside the uncarved head; cut at a fixed depth.
    depth = -head_sdf(vertices, anatomy, carve=False)
    ym = L["mouth_y"] * L["sy"]
    near_mouth = ((np.abs(vertices[:, 1] - ym) < 25) & (np.abs(vertices[:, 0]) < anatomy["mouth_width"])
                  & (vertices[:, 2] > 50 * L["sz"]))
    cut = cut_mesh(vertices, faces, depth - MOUTH_DEPTH0, near_mouth[faces].all(axis=1))
    interior = cut.side
    lip_edge = cut.on_seam & ~cut.side
    vertices, faces = cut.vertices, cut.faces

    # Back seam at x = 0, z < 0: the triangles whose u would wrap around.
    u = 0.5 + np.arctan2(vertices[:, 0], vertices[:, 2]) / (2 * np.pi)
    span = np.ptp(u[faces], axis=1)
    seam = cut_mesh(vertices, faces, vertices[:, 0], (span > 0.5) & ~interior[faces].any(axis=1))
    n_new = len(seam.vertices) - len(vertices)
    interior = np.concatenate([interior, np.zeros(n_new, bool)])
    lip_edge = np.concatenate([lip_edge, np.zeros(n_new, bool)])
    vertices, faces = seam.vertices, seam.faces

    y_range = (vertices[:, 1].min() - 0.5, vertices[:, 1].max() + 0.5)
    uv = body_uv(vertices, y_range, on_seam=seam.on_seam, positive=seam.side)
    depth = -head_sdf(vertices, anatomy, carve=False)
    uv[interior] = mouth_uv(vertices[interior], depth[interior], 0.5 * anatomy["mouth_width"])

    anatomy = dict(anatomy)
    anatomy.update(
        condyle_y=L["condyle_y"] * L["sy"], condyle_z=L["condyle_z"] * L["sz"],
        mouth_y=ym, larynx_y=-142.0 * L["sy"], larynx_z=40.0 * L["sz"],
    )
    landmarks = _landmarks(vertices, ~interior, anatomy, lip_edge)
    rig = make_rig(vertices, anatomy)
    return Phantom(seed=int(seed), anatomy=anatomy, neutral=vertices, faces=faces, uv=uv,
                   texture_size=int(texture_size), landmarks=landmarks, interior=interior, rig=rig)


@dataclass
class LinearFit:
    """Least-squares linear model of a phantom's ground-truth motion.

    Attributes
    ----------
    mean : (V, 3) float64, millimetres (M)
    basis : (P, V, 3) float64, millimetres per SD (A)
    rms_mm, max_mm : float
        Vertex distance between ``M + A alpha`` and ``shape(alpha)`` over the samples.
    alpha : (N, P) float64, the samples the model was fitted to
    """

    mean: np.ndarray
    basis: np.ndarray
    rms_mm: float
    max_mm: float
    alpha: np.ndarray


def fit_linear_model(phantom: Phantom, *, n_samples: int = 200, seed: int | None = None) -> LinearFit:
    """Fit ``M`` and ``A`` to the phantom's motion at standard-normal alpha (clipped to +-3).

    Solves ``min ||[1, alpha] @ [M; A] - shape(alpha)||^2`` over the samples, which
    linearises the jaw rotation (the residual measures how much).

    Parameters
    ----------
    phantom : Phantom
    n_samples : int
        Number of alpha samples (> P + 1).
    seed : int, optional
        Seeds the samples; defaults to the phantom's seed.

    Returns
    -------
    LinearFit
    """
    if n_samples <= N_PARAMETERS + 1:
        raise ValueError(f"n_samples must exceed {N_PARAMETERS + 1}, got {n_samples}")
    rng = np.random.default_rng([phantom.seed if seed is None else seed, 1])
    alpha = np.clip(rng.standard_normal((n_samples, N_PARAMETERS)), -3.0, 3.0)
    shapes = phantom.shape(alpha).reshape(n_samples, -1)
    design = np.concatenate([np.ones((n_samples, 1)), alpha], axis=1)
    # The design matrix is tiny (N, P + 1): its pseudo-inverse is cheaper than lstsq on Y.
    coef = np.linalg.pinv(design) @ shapes
    err = np.linalg.norm((design @ coef - shapes).reshape(n_samples, -1, 3), axis=-1)
    n_v = phantom.neutral.shape[0]
    return LinearFit(mean=coef[0].reshape(n_v, 3), basis=coef[1:].reshape(N_PARAMETERS, n_v, 3),
                     rms_mm=float(np.sqrt(np.mean(err ** 2))), max_mm=float(err.max()), alpha=alpha)


def phantom_package(seed: int = 0, *, texture_size: int = 512, n_samples: int = 200, organs: bool = True,
                    eyes: bool = True):
    """A conformation package for the phantom of ``seed``, with M and A fitted to its motion.

    Parameters
    ----------
    seed : int
    texture_size : int
    n_samples : int
        Alpha samples for the least-squares fit.
    organs : bool
        Teeth, gums, tongue and mouth cavity fitted into its mouth, the lower ones on its true
        jaw axis (:mod:`conformation.phantom.organs`), in place of its carved mouth inside (whose
        faces the package then leaves out); provenance ``organs`` says how.
    eyes : bool
        Eyeballs turned by gaze and lids closed by blink (:mod:`conformation.phantom.eyes`),
        rigid organs over the painted eyes.

    Returns
    -------
    runtime.package.ConformationPackage
        Three key textures in ``convex`` mode (see ``KEY_WEIGHTS``); parameters in SD units
        (mean 0, sd 1, min -3, max 3); provenance with the anatomy and the fit residual.
    """
    from runtime.package import (
        PARAMETER_DESCRIPTIONS,
        PARAMETER_NAMES,
        ConformationPackage,
        Parameter,
        Textures,
    )

    phantom = make_phantom(seed, texture_size=texture_size)
    fit = fit_linear_model(phantom, n_samples=n_samples)
    parameters = [Parameter(name=n, description=PARAMETER_DESCRIPTIONS[n], mean=0.0, sd=1.0,
                            min=-3.0, max=3.0) for n in PARAMETER_NAMES]
    provenance = {
        "generator": GENERATOR,
        "seed": int(seed),
        "anatomy": {k: float(v) for k, v in phantom.anatomy.items()},
        "amplitudes_per_sd": dict(AMPLITUDES),
        "fit": {"method": "least squares on [1, alpha]", "n_samples": int(n_samples),
                "residual_rms_mm": fit.rms_mm, "residual_max_mm": fit.max_mm},
        "texture_keys": list(KEY_NAMES),
        "texture_size": int(texture_size),
    }
    package = ConformationPackage(
        speaker=f"phantom-{int(seed)}",
        mean=fit.mean.astype(np.float32),
        basis=fit.basis.astype(np.float32),
        faces=phantom.faces.astype(np.int32),
        uv=phantom.uv.astype(np.float32),
        parameters=parameters,
        textures=Textures(mode="convex", images=phantom.key_textures(), weights=KEY_WEIGHTS.copy()),
        landmarks=dict(phantom.landmarks),
        provenance=provenance,
    )
    if organs:
        from conformation.phantom.organs import phantom_organs

        built = phantom_organs(phantom, package)
        package.faces = np.ascontiguousarray(package.faces[~built.mouth_inside])
        package.organs = built.organs
        provenance["organs"] = built.report
    if eyes:
        from conformation.phantom.eyes import EYE_RADIUS, eye_organs

        package.organs = list(package.organs) + eye_organs(package, phantom.anatomy)
        provenance["eyes"] = {"eyeball_radius_mm": EYE_RADIUS, "channels": ["blink", "gaze_yaw", "gaze_pitch"]}
    return package
