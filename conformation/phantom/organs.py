"""The phantom's speech organs, placed with its true jaw (the rig's condyle axis and amplitudes)."""

from __future__ import annotations

import numpy as np

from conformation.organs.build import FaceModel, replace_mouth_inside
from conformation.organs.jaw import JawEstimate
from conformation.phantom.motion import AMPLITUDES

__all__ = ["phantom_jaw", "phantom_organs"]


def phantom_jaw(phantom):
    """The phantom's true jaw motion per phantom SD: jaw_open turns about the left-right axis
    through the condyles (``rig.condyle``, (y, z)), jaw_advance translates forward.

    Returns
    -------
    conformation.organs.jaw.JawEstimate (``source`` "phantom truth", no residual)
    """
    y, z = phantom.rig.condyle
    return JawEstimate(pivot=np.array([0.0, float(y), float(z)]), axis=np.array([1.0, 0.0, 0.0]),
                       degrees_per_sd=float(AMPLITUDES["jaw_open_deg"]),
                       advance_mm_per_sd=np.array([0.0, 0.0, float(AMPLITUDES["jaw_advance_z"])]),
                       residual_mm=0.0, residual_fraction=0.0, points_used=0, points_given=0, source="phantom truth")


def phantom_organs(phantom, package):
    """The organs fitted into a phantom package (occlusion at alpha = 0, the phantom's neutral).

    The organs replace the phantom's carved mouth inside behind its lips' inner surfaces, as a
    built speaker's replace its generic's (:func:`conformation.organs.build.replace_mouth_inside`):
    the build's ``mouth_inside`` faces, which the package drops.

    Returns
    -------
    conformation.organs.build.OrganBuild
    """
    from conformation.phantom.fdp import with_mpeg4

    # The mouth's feature points place the incisors (FDP 2.2: the inner upper lip's midpoint).
    return replace_mouth_inside(FaceModel.of(with_mpeg4(package)), phantom_jaw(phantom),
                                occlusion=np.zeros(package.n_parameters),
                                where=f"phantom-{phantom.seed}")
