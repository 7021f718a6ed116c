"""MPEG-4 facial animation.

- :mod:`runtime.mpeg4.fap_files`: ``.fap`` streams (the 68 FAPs, their units, the peers'
  dialects), read and written.
- :mod:`runtime.mpeg4.basis`: the FAP basis: FAPU and FDP from a package, FAPs <-> alpha
  (visemes, expressions, head rotation).
"""
