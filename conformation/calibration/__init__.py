"""A package calibrated against an avatar rig's blend shapes (format 1.3's ``calibration``).

Rooms: :mod:`.rig` (the rig's morph mesh in mm and its landmarks), :mod:`.placement` (the rig's
neutral head placed on the speaker), :mod:`.geometry` (the map from the rig's geometry alone),
:mod:`.performance` (the map fitted from both sides of a performance), :mod:`.evaluation`
(the measures on a rig: head and mouth distance, jawOpen correlation, and their cross-validation).
"""

from conformation.calibration.geometry import geometric_calibration
from conformation.calibration.placement import CalibrationInputError
from conformation.calibration.rig import load_rig, load_rig_landmarks

__all__ = ["CalibrationInputError", "geometric_calibration", "load_rig", "load_rig_landmarks"]
