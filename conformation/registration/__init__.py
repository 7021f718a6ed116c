"""Registration: one mesh brought onto another surface, and the correspondence tools it rests on.

The entry point is :func:`register` (``register(source, target, landmarks, ...)``: the landmark
similarity, optionally the project's matcher onto the surface, and the dense correspondence of
the source's vertices on the target, a :class:`Registration`). A user's head or an avatar rig
onto a speaker (``talkinghead adapt``, the ARKit calibration), a generic onto a session's
fleshpoints (the speaker builder) and a generic bone onto a subject's bone (the bone
normaliser) all go through it.

Rooms: :mod:`.register` (the entry point and its result), :mod:`.surface` (places on a mesh:
``locate``, ``place``, ``vertex_locations``, ``weld``, the facing part of a mesh),
:mod:`.deform` (``FrameDeformer``, the smooth deformation through places, and
``extend_displacements``), :mod:`.strain` (``StrainField``, the deformation that keeps edge
lengths) and :mod:`.laplacian` (the cotangent and uniform Laplacians they are built on).
"""

from conformation.registration.deform import FrameDeformer, extend_displacements
from conformation.registration.laplacian import laplacian
from conformation.registration.register import Registration, RegistrationError, register
from conformation.registration.strain import StrainField
from conformation.registration.surface import (
    facing_faces,
    facing_vertices,
    locate,
    place,
    vertex_locations,
    weld,
)

__all__ = ["FrameDeformer", "Registration", "RegistrationError", "StrainField", "extend_displacements",
           "facing_faces", "facing_vertices", "laplacian", "locate", "place", "register", "vertex_locations",
           "weld"]
