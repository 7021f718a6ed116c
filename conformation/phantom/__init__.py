"""Synthetic speakers with known ground truth, built on top of the builder (never beneath it).

Rooms: :mod:`.head` (the phantom head and its package), :mod:`.sdf` (signed-distance anatomy,
meshing), :mod:`.uv` (seam-split UVs), :mod:`.texture` (procedural skin), :mod:`.motion` (the six
articulations as real motions), :mod:`.session` (motion-capture sessions with head motion, noise
and gaps), :mod:`.photos` (calibrated photo sessions), :mod:`.skull` (skull and mandible subjects
with CT volumes), :mod:`.fdp` (MPEG-4 feature points), :mod:`.organs` (the phantom's speech
organs on its true jaw), :mod:`.eyes` (eyeballs turned by gaze, lids closed by blink) and :mod:`.speaker` (a phantom session built into a package). The builder's own modules never import this package: a phantom is one
more input to the builder, like a real session.
"""
