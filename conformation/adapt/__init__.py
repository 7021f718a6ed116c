"""Adapt: a speaker's articulation carried onto a new head mesh, no motion capture needed.

``talkinghead adapt`` (:mod:`talkinghead.cmd_adapt`) composes, room by room: :mod:`.head` (the
user's head file: one mesh, its units, texture, landmarks and the meshes beside it),
:mod:`.transfer` (the head registered onto the speaker's neutral face, each column of A read at
its places, turned and scaled to the head's anatomy), :mod:`.build` (the new package: the head
as its face, FDP points and FAPUs from its landmarks, the organs fitted to its mouth, the
speaker's parameters, provenance) and :mod:`.report` (the HTML report: before and after, and
the adapted head at +-2 SD per parameter).
"""
