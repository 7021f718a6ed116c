"""Avatars' blend shapes: the name sets (ARKit, Oculus visemes, VRM), Live Link Face's CSV and
UDP packets, and the calibrated map between a package's parameters and a rig's weights.

Rooms: :mod:`.names` (name sets and their spellings), :mod:`.livelink` (CSV takes and UDP
packets), :mod:`.solve` (a frame's alpha -> rig weights by bounded least squares, and back).
Numpy and the standard library only.
"""
