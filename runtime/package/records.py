"""What a conformation package holds: its dataclasses, names and format constants."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from runtime.geometry import model
from runtime.errors import InputError
from runtime.parameters import PARAMETER_NAMES, alpha_vector  # noqa: F401 (PARAMETER_NAMES: runtime.package re-exports it)

FORMAT_NAME = "talkinghead-conformation"
FORMAT_VERSION = (1, 3)
MANIFEST = "manifest.json"
PARAMETER_DESCRIPTIONS = {
    "jaw_open": "jaw rotation about the condyle axis; + opens (chin down)",
    "lip_round": "lip rounding and protrusion; + rounds, - spreads",
    "lip_open": "lip separation independent of the jaw; + lips apart",
    "lip_raise": "upper-lip elevation; + upper lip up",
    "jaw_advance": "jaw protrusion; + forward",
    "larynx": "larynx height; + up",
}


class PackageFormatError(InputError):
    """A conformation package that cannot be read or written as format 1.

    Parameters
    ----------
    path : str or Path
        The package file.
    field : str
        The manifest field or archive member at fault (``"arrays.mean.shape"``, ``"basis.npy"``).
    expected, found : str
        What format 1 requires, and what the file holds.
    """

    def __init__(self, path, field, expected, found):
        self.path = str(path)
        self.field = field
        self.expected = expected
        self.found = found
        super().__init__(f"{self.path}: {field}: expected {expected}, found {found}")


@dataclass
class Parameter:
    """One articulation parameter; values are in SD units of the training frames."""

    name: str
    description: str = ""
    mean: float = 0.0
    sd: float = 1.0
    min: float = -3.0
    max: float = 3.0


@dataclass
class Textures:
    """Key or basis textures and their affine blend weights.

    Attributes
    ----------
    mode : {'linear', 'convex'}
    images : (K, H, W, C) uint8 or float16 array, C in {3, 4}; row 0 is the top of the image.
    weights : (K, P + 1) float array
        ``w = weights @ [1, alpha]`` (see :func:`runtime.geometry.model.texture_weights`).
    """

    mode: str
    images: np.ndarray
    weights: np.ndarray


@dataclass
class MarkerModel:
    """The articulation model at the fleshpoints the package was built from (guided PCA).

    Tracking new marker frames with it gives the training frames their training alpha back and
    new frames alpha on the same scale. Every step removes one parameter's score from the
    residual, in order: ``s_k = r[coords] @ direction / sd``, ``r -= s_k columns_k`` (and, for a
    rotation, its second-order term ``(s_k^2 - 1 - skew s_k) quadratic``).

    Attributes
    ----------
    labels : list of str, the N modelled fleshpoints (skull markers excluded)
    mean : (N, 3) float64, millimetres, in the neutral frame's head frame
    columns : (P, N, 3) float64, millimetres per SD, one per parameter
    steps : list of dict, one per parameter in order: ``name``, ``coords`` (indices into the
        flattened (N * 3) coordinates), ``direction`` (len(coords) floats), ``sd`` (> 0), and
        optionally ``skew`` with ``quadratic`` (N * 3 floats) and ``rotation_rad_per_sd`` (3 floats)
    skull : dict, skull-marker label -> [x, y, z] millimetres at the neutral frame (head motion
        of new frames is removed by fitting these)
    """

    labels: list
    mean: np.ndarray
    columns: np.ndarray
    steps: list
    skull: dict = field(default_factory=dict)


@dataclass
class RigidStep:
    """One parameter's share of a rigid organ motion (per SD of that parameter).

    Attributes
    ----------
    parameter : str, a parameter of the package
    axis : (3,) float64, unit rotation axis in the head frame (right-handed)
    degrees_per_sd : float, rotation about ``axis`` through the motion's pivot
    translation_mm_per_sd : (3,) float64, millimetres
    range : (float, float) or None
        The parameter is clamped to ``[lo, hi]`` (SD units) before it moves the organ (the
        lower teeth stop at occlusion); None: never clamped.
    """

    parameter: str
    axis: np.ndarray
    degrees_per_sd: float = 0.0
    translation_mm_per_sd: np.ndarray = field(default_factory=lambda: np.zeros(3))
    range: tuple | None = None


@dataclass
class RigidMotion:
    """An organ that moves as one rigid body: rotations about a pivot, then a translation.

    ``x(alpha) = pivot + R_n(a_n) ... R_1(a_1) (x - pivot) + sum_k a_k t_k``, with the steps in
    the package's parameter order (the first step's rotation applied first) and ``a_k`` the
    step's parameter clamped to its range (:func:`runtime.organs.rigid_transform`). No steps:
    fixed to the skull.

    Attributes
    ----------
    pivot : (3,) float64, millimetres (the condyle axis for the mandible's organs)
    steps : list of RigidStep
    """

    pivot: np.ndarray
    steps: list = field(default_factory=list)


@dataclass
class LinearMotion:
    """An organ articulated as the face is: its vertices plus ``sum_k alpha_k basis_k``.

    Attributes
    ----------
    basis : (P, V, 3) float32, millimetres per SD, one per package parameter
    """

    basis: np.ndarray


@dataclass
class Organ:
    """A speech organ drawn with the face (teeth, tongue, mouth cavity ...).

    Attributes
    ----------
    name : str, lower case letters, digits and ``_``
    vertices : (V, 3) float32, millimetres, at alpha = 0, in the face's head frame
    faces : (F, 3) int32, counter-clockwise seen from the side that is drawn (the mouth
        cavity's face its inside); back faces are always culled
    motion : RigidMotion or LinearMotion
    colour : (3,) float in [0, 1] or None, the albedo when there is no texture
    uv : (V, 2) float32 or None, v = 0 at the bottom of the texture
    texture : (H, W, 3|4) uint8 or None, row 0 the top of the image
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    motion: object
    colour: tuple | None = None
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None


@dataclass
class Calibration:
    """A map between the package's parameters and a rig's blend shapes (format 1.3).

    Applied by :mod:`runtime.rigs.solve`: for a frame's alpha the rig weights
    ``w = argmin_{0 <= w <= 1} 1/2 w' normal w - w' rhs @ [1, alpha]``; for a frame of rig weights
    ``alpha = inverse @ [1, w]``.

    Attributes
    ----------
    scheme : {'arkit', 'oculus', 'vrm', 'custom'}, the rig's name set
    names : list of str, the K blend-shape names as the rig spells them
    rig : dict, where it came from: ``file`` (name), ``mesh``, ``vertices`` (count)
    method : {'geometry', 'performance'}, what it was fitted from
    shapes : (K, V, 3) float32, millimetres: each blend shape's displacement on the speaker's
        mesh (what ``export --arkit`` writes as morph targets)
    normal : (K, K) float64, symmetric positive definite
    rhs : (K, P + 1) float64
    inverse : (P, K + 1) float64
    residual_mm : float, the fit's mean residual (millimetres on the rig's face)
    fit : dict, more about the fit (JSON-serialisable)
    """

    scheme: str
    names: list
    rig: dict
    method: str
    shapes: np.ndarray
    normal: np.ndarray
    rhs: np.ndarray
    inverse: np.ndarray
    residual_mm: float = 0.0
    fit: dict = field(default_factory=dict)


@dataclass
class ConformationPackage:
    """A speaker: mean face M, articulation basis A, topology, UVs and textures.

    Attributes
    ----------
    speaker : str
    mean : (V, 3) float32 array, millimetres
    basis : (P, V, 3) float32 array, millimetres per SD
    faces : (F, 3) int32 array
    uv : (V, 2) float32 array, v = 0 at the bottom of the texture (OpenGL convention)
    parameters : list of Parameter, length P
    textures : Textures or None
    landmarks : dict, name -> vertex index
    fdp : dict, MPEG-4 feature point name (``"2.1"``) -> vertex index
    fapu : dict, FAPU name -> value in millimetres (or radians for AU)
    fleshpoints : dict, label -> [triangle index, b0, b1, b2]
    markers : MarkerModel or None, the fleshpoint-level model (format 1.1)
    organs : list of Organ, teeth, tongue, mouth cavity ... drawn with the face (format 1.2)
    calibration : Calibration or None, the map to a rig's blend shapes (format 1.3)
    provenance : dict, how the package was made (JSON-serialisable)
    units : str, always ``"mm"`` for format 1
    """

    speaker: str
    mean: np.ndarray
    basis: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    parameters: list
    textures: Textures | None = None
    landmarks: dict = field(default_factory=dict)
    fdp: dict = field(default_factory=dict)
    fapu: dict = field(default_factory=dict)
    fleshpoints: dict = field(default_factory=dict)
    markers: MarkerModel | None = None
    organs: list = field(default_factory=list)
    calibration: Calibration | None = None
    provenance: dict = field(default_factory=dict)
    units: str = "mm"

    @property
    def parameter_names(self):
        return tuple(p.name for p in self.parameters)

    @property
    def n_vertices(self):
        return int(self.mean.shape[0])

    @property
    def n_parameters(self):
        return len(self.parameters)

    def articulate(self, alpha):
        """Vertex positions at ``alpha`` ((P,) or (N, P), SD units), float64 millimetres."""
        return model.articulate(self.mean, self.basis, alpha)

    def organ(self, name):
        """The organ called ``name``; KeyError naming the organs there are."""
        for organ in self.organs:
            if organ.name == name:
                return organ
        raise KeyError(f"no organ {name!r}; this package has {', '.join(o.name for o in self.organs) or 'none'}")

    def alpha_vector(self, values):
        """A (P,) float64 vector from a mapping name -> value; absent names are 0.

        Raises
        ------
        runtime.parameters.ParameterError
            (a KeyError and a ValueError) for a name the package does not have.
        """
        return alpha_vector(values, self.parameter_names, speaker=self.speaker)
