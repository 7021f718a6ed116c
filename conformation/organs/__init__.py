"""Speech organs for every speaker: teeth, gums, tongue and mouth cavity, and the jaw they ride.

Rooms: :mod:`.meshes` (lofts, ellipsoids), :mod:`.dentition` (the generic teeth and gums on
their arches), :mod:`.soft` (tongue and mouth cavity), :mod:`.cavity` (the cavity's front pressed
behind the lips), :mod:`.jaw` (the jaw axis from the fleshpoints' motion), :mod:`.mandible`
(condyles in front of the tragions, the turn and glide that carry the lower lip and chin),
:mod:`.clearance` (teeth behind the lips over a sweep of alpha), :mod:`.fitting` (the generic
organs placed in a speaker from its landmarks, the incisors' depth), :mod:`.shading` (teeth, gums
and tongue darker toward the back), :mod:`.interior` (a face's own mouth inside, which the organs
replace) and :mod:`.build` (``build_organs``: what a package gets). They use the runtime's
package records; nothing of the speaker pipeline or the phantoms.
"""
