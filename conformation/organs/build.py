"""What a package gets: the organs fitted into its speaker, and the report of how.

``build_organs(face, jaw)`` takes the face model (M, A, faces, parameters, landmarks), the jaw's
rigid motion and the occlusion pose, and returns the organs:

=================  ==========================================  =================================
organ              mesh                                        motion
=================  ==========================================  =================================
``upper_teeth``    the generic upper crowns                    fixed to the skull
``lower_teeth``    the generic lower crowns                    the jaw (rigid)
``upper_gums``     their gum band                              fixed to the skull
``lower_gums``     their gum band                              the jaw (rigid)
``tongue``         resting on the floor of the mouth           the jaw (rigid)
``mouth_cavity``   an ellipsoid facing inward, its front       linear: its lower half the jaw's,
                   pressed behind the lips                     its front the face's there
=================  ==========================================  =================================

The teeth are placed from the landmarks (:mod:`conformation.organs.fitting`), their crowns no
taller than the mouth's inside (measured before a face's own mouth inside is removed), then
moved along z until they keep ``margin`` mm behind the lips over a sweep of alpha
(:mod:`conformation.organs.clearance`). The cavity's front is pressed back behind the face's front
limit (:mod:`conformation.organs.cavity`). The lower organs are made in occlusion and stored so
that the jaw motion brings them there at the occlusion pose (their rest vertices are the inverse
motion of that pose applied). The jaw never closes past occlusion: jaw_open is clamped below at
the occlusion pose's value.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from conformation.organs.cavity import FOLLOW_MM, FRONT_DEPTH, pressed_back
from conformation.organs.clearance import Clearance, FaceSweep, sweep_alphas, sweep_clearance
from conformation.organs.dentition import dentition, exposed_crown
from conformation.organs.fitting import VERTICAL_RANGE, Placement, incisor_depth, labial_z, mouth_interior, mouth_of
from conformation.organs.jaw import JawEstimate, jaw_motion
from conformation.organs.meshes import Mesh
from conformation.organs.shading import shaded
from conformation.organs.soft import cavity, cavity_jaw_weights, tongue
from runtime.organs import rigid_transform
from runtime.package import LinearMotion, Organ, RigidMotion

__all__ = ["COLOURS", "FaceModel", "OrganBuild", "axis_against_tragions", "build_organs", "organs_for_build",
           "replace_mouth_inside"]

#: Albedo of each organ (linear RGB in [0, 1]).
COLOURS = {
    "upper_teeth": (0.98, 0.96, 0.90),
    "lower_teeth": (0.97, 0.95, 0.89),
    "upper_gums": (0.80, 0.42, 0.45),
    "lower_gums": (0.80, 0.42, 0.45),
    "tongue": (0.74, 0.36, 0.39),
    "mouth_cavity": (0.28, 0.08, 0.09),
}
#: Clearance the teeth keep behind the lips over the sweep (mm).
MARGIN_MM = 0.8
#: The sweep visits each parameter over [-SWEEP_SD, SWEEP_SD] (most of a speaker's poses).
SWEEP_SD = 2.0
#: The clearance may move the arches back this far behind the depth the landmarks give (mm):
#: the lips' inner surface is where the incisors are, so a pose at the sweep's edge that would
#: need more is reported (``clearance``), not paid for by teeth centimetres behind the lips.
MAX_PUSH_MM = 1.0
#: The teeth's sweep visits each parameter alone, not the box's corners (the whole box is
#: reported apart: ``clearance_whole_box``).
CORNERS = False
#: Face triangles this far beyond the checked organs' box are left out of a sweep (mm): the face
#: moves less near the mouth within the sweep, the teeth less over the placement rounds.
SWEEP_REACH_MM = 40.0
#: How far the cavity's front keeps behind the face's front limit (mm): close, so that a line
#: of sight grazing the lips' inner edge still meets it (its front faces away, never drawn).
CAVITY_MARGIN_MM = 0.3
#: Values of jaw_open (occlusion to its max) the cavity is pressed back over.
CAVITY_STEPS = 5


@dataclass
class FaceModel:
    """The face the organs go into: M (V, 3) mm, A (P, V, 3) mm per SD, faces (F, 3),
    parameters (P runtime.package.Parameter), landmarks (name -> vertex index), fdp (MPEG-4
    feature point name -> vertex index; may be empty)."""

    mean: np.ndarray
    basis: np.ndarray
    faces: np.ndarray
    parameters: list
    landmarks: dict
    fdp: dict = field(default_factory=dict)

    @classmethod
    def of(cls, package):
        return cls(mean=package.mean, basis=package.basis, faces=package.faces, parameters=list(package.parameters),
                   landmarks=dict(package.landmarks), fdp=dict(getattr(package, "fdp", None) or {}))

    @property
    def parameter_names(self):
        return [p.name for p in self.parameters]

    def at(self, alpha):
        """(V, 3) float64, the face at alpha ((P,) SD units), mm."""
        return (np.asarray(self.mean, dtype=np.float64)
                + np.einsum("k,kvc->vc", np.asarray(alpha, dtype=np.float64), np.asarray(self.basis, dtype=np.float64)))


@dataclass
class OrganBuild:
    """The organs and how they were placed.

    Attributes
    ----------
    organs : list of runtime.package.Organ
    placement : Placement
    clearance : Clearance, teeth behind the lips over the sweep
    jaw : JawEstimate
    report : dict, JSON-serialisable (for the package's provenance): the jaw, the placement,
        the clearances, ``cavity_front`` (how far the generic and the fitted cavity stood in
        front of the face's front limit, mm, over the poses they were pressed back at)
    mouth_inside : (F,) bool or None, faces of the face mesh lining the mouth's inside, which
        the organs replace (:func:`conformation.organs.interior.mouth_inside_faces`)
    """

    organs: list
    placement: Placement
    clearance: Clearance
    jaw: JawEstimate
    report: dict
    mouth_inside: np.ndarray | None = None


def _mesh_organ(name, mesh, motion):
    return Organ(name=name, vertices=mesh.vertices.astype(np.float32), faces=mesh.faces.astype(np.int32),
                 motion=motion, colour=COLOURS[name])


def _inverse_at(motion, occlusion, names):
    """(4, 4) float64: the inverse of the jaw's motion at the occlusion pose. A lower organ made
    in occlusion, moved by it, is stored at rest: the motion brings it back at occlusion."""
    return np.linalg.inv(rigid_transform(motion, occlusion, names))


def _at_rest(mesh, inverse):
    """The mesh (placed in occlusion) moved by ``inverse`` (:func:`_inverse_at`)."""
    return Mesh(mesh.vertices @ inverse[:3, :3].T + inverse[:3, 3], mesh.faces)


def _cavity_basis(motion, names, weights):
    """The cavity's linear motion: each vertex follows ``weights`` of the jaw's rigid motion,
    linearised at the occlusion pose.

    Returns
    -------
    callable, (V, 3) head-frame vertices at occlusion (mm) -> (P, V, 3) mm per SD
    """
    pivot = np.asarray(motion.pivot, dtype=np.float64)
    index = {n: i for i, n in enumerate(names)}
    w = np.asarray(weights, dtype=np.float64)[:, None]

    def basis_of(vertices):
        basis = np.zeros((len(names), len(vertices), 3))
        for step in motion.steps:
            rate = np.deg2rad(step.degrees_per_sd) * np.asarray(step.axis, dtype=np.float64)
            # d/da of R(a rate)(x - pivot) + a t at the occlusion pose: rate x (x - pivot) + t.
            basis[index[step.parameter]] = w * (np.cross(rate, vertices - pivot)
                                                + np.asarray(step.translation_mm_per_sd, dtype=np.float64))
        return basis

    return basis_of


def _cavity_organ(head, faces, basis, occlusion):
    """The cavity organ from its vertices at the occlusion pose and their motion per SD."""
    rest = head - np.einsum("k,kvc->vc", np.asarray(occlusion, dtype=np.float64), basis)
    return Organ(name="mouth_cavity", vertices=rest.astype(np.float32), faces=np.asarray(faces).astype(np.int32),
                 motion=LinearMotion(basis=basis.astype(np.float32)), colour=COLOURS["mouth_cavity"])


def _teeth(placement, motion, inverse, generic):
    """The two arches' crowns in the head frame (what the clearance is checked on)."""
    fixed = RigidMotion(pivot=np.zeros(3), steps=[])
    return [_mesh_organ("upper_teeth", generic["upper"].teeth.transformed(placement.matrix("upper")), fixed),
            _mesh_organ("lower_teeth", _at_rest(generic["lower"].teeth.transformed(placement.matrix("lower")),
                                                inverse), motion)]


def _soft_organs(placement, motion, inverse, generic):
    """The gums and the tongue in the head frame."""
    fixed = RigidMotion(pivot=np.zeros(3), steps=[])
    m, m_low = placement.matrix("upper"), placement.matrix("lower")
    return [_mesh_organ("upper_gums", generic["upper"].gums.transformed(m), fixed),
            _mesh_organ("lower_gums", _at_rest(generic["lower"].gums.transformed(m_low), inverse), motion),
            _mesh_organ("tongue", _at_rest(generic["tongue"].transformed(m_low), inverse), motion)]


def build_organs(face, jaw, *, occlusion=None, interior=None, margin=MARGIN_MM, rounds=3, where="package", steps=13):
    """Fit the generic organs into a speaker (module docstring).

    Parameters
    ----------
    face : FaceModel, the face the organs go into (without its own mouth inside, when it had one)
    jaw : JawEstimate, the jaw's rotation and advance per SD (estimated, or the phantom's truth)
    occlusion : (P,) float array, optional, the pose where the teeth meet, SD units (default
        alpha = 0)
    interior : dict, optional, the mouth's inside (:func:`conformation.organs.fitting.mouth_interior`)
        as measured on the face *before* its own mouth inside was removed: the room the crowns
        get up and down is the air between that inside's roof and floor. None: measured here,
        on ``face``
    margin : float, mm the teeth keep behind the lips over the sweep (and the cavity behind
        the face's front limit, :mod:`conformation.organs.cavity`)
    rounds : int, placement rounds (each moves the arches along z by the clearance's excess)
    where : str, named in errors
    steps : int, values per parameter in the sweep

    Returns
    -------
    OrganBuild

    Raises
    ------
    OrganFitError
        The landmarks cannot place the teeth (:func:`conformation.organs.fitting.mouth_of`).
    """
    names = face.parameter_names
    occlusion = np.zeros(len(names)) if occlusion is None else np.asarray(occlusion, dtype=np.float64)
    open_index = names.index("jaw_open") if "jaw_open" in names else None
    jaw_max = face.parameters[open_index].max if open_index is not None else 3.0
    motion = jaw_motion(jaw, names, occlusion=None if open_index is None else float(occlusion[open_index]),
                        upper=jaw_max)
    inverse = _inverse_at(motion, occlusion, names)
    rest_face = face.at(occlusion)
    mouth = mouth_of(rest_face, face.landmarks, where=where)
    placement = Placement.of(mouth)
    if interior is None:
        interior = mouth_interior(rest_face, face.faces, mouth)
    if interior is not None:
        # Start just behind the lips' inner surface; crowns no taller than the mouth's inside.
        placement = replace(placement, origin=placement.origin + [0.0, 0.0, interior["inner_z"] - margin
                                                                   - placement.origin[2]])
        room = {jaw_: (np.inf if interior[key] is None else interior[key] - margin)
                / (placement.scale * exposed_crown(jaw_)) for jaw_, key in (("upper", "up_mm"), ("lower", "down_mm"))}
        placement = replace(placement, vertical={k: float(np.clip(v, *VERTICAL_RANGE)) for k, v in room.items()})
    generic = {"upper": dentition("upper"), "lower": dentition("lower"), "tongue": tongue(), "cavity": cavity()}
    depth = incisor_depth(rest_face, face.landmarks, face.fdp)
    if depth is not None:
        placement = placement.shifted(depth["labial_z_mm"] - labial_z(generic["upper"].teeth, placement))
    deepest = placement.origin[2] - MAX_PUSH_MM
    floor = {} if open_index is None else {"jaw_open": float(occlusion[open_index])}
    alphas = np.concatenate([sweep_alphas(face.parameters, steps=steps, floor=floor, corners=CORNERS,
                                          reach=SWEEP_SD), occlusion[None]])
    z_min = float(mouth.stomion[2] - 60.0 * placement.scale)
    # The face at the sweep's poses, once: the rounds move only the teeth (a few mm; the
    # reach covers them).
    sweep = FaceSweep.around(face.mean, face.basis, face.faces, alphas,
                             _teeth(placement, motion, inverse, generic)
                             + _soft_organs(placement, motion, inverse, generic)[:2], reach=SWEEP_REACH_MM)
    history = []
    for _ in range(rounds):
        teeth = _teeth(placement, motion, inverse, generic)
        clear = sweep.clearance(teeth, names, z_min=z_min)
        history.append(float(clear.minimum_mm) if np.isfinite(clear.minimum_mm) else None)
        if not np.isfinite(clear.minimum_mm) or (depth is None and abs(clear.minimum_mm - margin) < 0.05):
            break
        shift = clear.minimum_mm - margin
        if depth is not None:
            # The landmarks' depth, moved back (never forward) by the upper teeth's clearance
            # alone (the lower ones ride the jaw: moving the arches does not clear them), at
            # most MAX_PUSH_MM.
            upper = clear.per_organ_mm.get("upper_teeth", np.inf)
            z = placement.origin[2]
            shift = float(np.clip(z + min(upper - margin, 0.0), deepest, deepest + MAX_PUSH_MM)) - z
            if abs(shift) < 0.05:
                break
        placement = placement.shifted(shift)
    teeth = _teeth(placement, motion, inverse, generic)
    clear = sweep.clearance(teeth, names, z_min=z_min)
    soft = _soft_organs(placement, motion, inverse, generic)
    gum_clear = sweep.clearance(soft[:2], names, z_min=z_min)
    # The cavity pressed back behind the face's front limit at the occlusion pose and along the
    # jaw's range (its front then follows the face), and checked over every parameter's range.
    mesh = generic["cavity"]
    head = mesh.transformed(placement.matrix("upper"))
    front_z_min = float(mouth.stomion[2] - FRONT_DEPTH * mouth.width)
    as_organ = [_mesh_organ("mouth_cavity", head, RigidMotion(pivot=np.zeros(3), steps=[]))]
    jaw_poses = np.repeat(occlusion[None], CAVITY_STEPS, axis=0)
    if open_index is not None:
        jaw_poses[:, open_index] = np.linspace(occlusion[open_index], jaw_max, CAVITY_STEPS)
    pushed, basis, before, after = pressed_back(
        head.vertices, _cavity_basis(motion, names, cavity_jaw_weights(mesh.vertices)),
        FaceSweep.around(face.mean, face.basis, face.faces, jaw_poses, as_organ, reach=SWEEP_REACH_MM),
        occlusion=occlusion, margin=CAVITY_MARGIN_MM, z_min=front_z_min)
    organs = [shaded(o) for o in (teeth[0], teeth[1], soft[0], soft[1], soft[2])]
    organs.append(_cavity_organ(pushed, head.faces, basis, occlusion))
    # The whole box [-3, 3]^P as well, jaw_open below occlusion included (the face closing past
    # the teeth: no pose a jaw takes, reported for what it is).
    box = sweep_clearance(face.mean, face.basis, face.faces, names, teeth, sweep_alphas(face.parameters, steps=steps),
                          z_min=z_min)
    report = {
        "jaw": jaw.to_dict(),
        "axis_against_tragions": axis_against_tragions(jaw, rest_face, face.landmarks),
        "placement": {**placement.to_dict(), "stomion_mm": [float(v) for v in mouth.stomion],
                      "mouth_width_mm": mouth.width,
                      "behind_stomion_mm": float(mouth.stomion[2] - placement.origin[2]),
                      "incisor_depth": depth,
                      "upper_labial_z_mm": labial_z(generic["upper"].teeth, placement),
                      "clearance_rounds_mm": history},
        "mouth_interior": interior,
        "clearance": clear.to_dict(),
        "gum_clearance": gum_clear.to_dict(),
        "clearance_whole_box": box.to_dict(),
        "cavity_front": {"generic_in_front_mm": before, "in_front_mm": after, "poses": int(len(jaw_poses)),
                         "follows_face_within_mm": FOLLOW_MM},
        "occlusion_alpha": [float(a) for a in occlusion],
        "margin_mm": float(margin),
        "organs": [{"name": o.name, "vertices": int(len(o.vertices)), "faces": int(len(o.faces)),
                    "motion": "linear" if isinstance(o.motion, LinearMotion) else "rigid"} for o in organs],
    }
    return OrganBuild(organs=organs, placement=placement, clearance=clear, jaw=jaw, report=report)


def axis_against_tragions(jaw, vertices, landmarks):
    """Where the jaw axis passes each tragion (the condyle lies below and in front of it).

    Returns
    -------
    dict, tragion name -> {"below_mm", "in_front_mm", "distance_mm"} (the axis point level with
    the tragion in x, against the tragion), or {} when the package names no tragion
    """
    out = {}
    axis = np.asarray(jaw.axis, dtype=np.float64)
    for name in ("tragion_l", "tragion_r"):
        if name not in landmarks:
            continue
        tragion = np.asarray(vertices, dtype=np.float64)[landmarks[name]]
        t = (tragion[0] - jaw.pivot[0]) / axis[0] if abs(axis[0]) > 1e-9 else 0.0
        point = jaw.pivot + t * axis
        d = point - tragion
        out[name] = {"below_mm": float(-d[1]), "in_front_mm": float(d[2]), "distance_mm": float(np.linalg.norm(d))}
    return out


def organs_for_build(package, model, groups, occlusion, *, where="build"):
    """The organs of a built speaker: the jaw fitted to its jaw and chin fleshpoints' motion.

    Parameters
    ----------
    package : runtime.package.ConformationPackage, with M, A and landmarks
    model : the build's guided-PCA model (``conformation.speaker.articulation.ArticulationModel``)
    groups : dict, the session's point groups
    occlusion : (P,) float, alpha of the neutral frame (the teeth meet there)
    where : str, named in errors

    Returns
    -------
    OrganBuild, with ``mouth_inside`` the faces the package should drop (the scan's mouth bag)
    """
    from conformation.organs.jaw import jaw_from_model
    from conformation.organs.mandible import jaw_from_face

    if "jaw_open" not in model.names:
        jaw_from_model(model, groups)  # the error that says so
    face = FaceModel.of(package)
    # The condyles in front of the tragions, the rate and glide that carry the lower lip and the
    # chin; without tragions (or the witnesses), the rigid fit to the jaw and chin fleshpoints.
    jaw = jaw_from_face(face, face.fdp, occlusion=occlusion) or jaw_from_model(model, groups)
    return replace_mouth_inside(face, jaw, occlusion=occlusion,
                                keep=[where_[0] for where_ in package.fleshpoints.values()], where=where)


def replace_mouth_inside(face, jaw, *, occlusion, keep=(), where="package"):
    """The organs, in place of the face's own mouth inside (:mod:`conformation.organs.interior`).

    Parameters
    ----------
    face : FaceModel
    jaw : JawEstimate
    occlusion : (P,) float array
    keep : sequence of int, faces that stay (where fleshpoints lie)
    where : str, named in errors

    Returns
    -------
    OrganBuild, placed against the face without its mouth inside, ``mouth_inside`` the faces
    the package should drop
    """
    from conformation.organs.interior import hidden_inside_faces

    rest = face.at(occlusion)
    mouth = mouth_of(rest, face.landmarks, where=where)
    inside = np.zeros(len(face.faces), bool)
    lips = mouth_interior(rest, face.faces, mouth)
    if lips is not None:
        inside = hidden_inside_faces(rest, face.faces, mouth, behind=lips["inner_z"] - 2.0, keep=keep)
    # The room the crowns get is measured before the inside goes (its roof and floor bound it).
    built = build_organs(replace(face, faces=np.asarray(face.faces)[~inside]), jaw, occlusion=occlusion,
                         interior=lips, where=where)
    built.mouth_inside = inside
    built.report["mouth_inside_faces_dropped"] = int(inside.sum())
    return built
