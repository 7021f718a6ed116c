"""Lip-sync: phonemes to articulation tracks.

- :mod:`runtime.lipsync.coarticulation`: the viseme table, the demo sentence and the dominance
  model that blends visemes over time (coarticulation).
- :mod:`runtime.lipsync.phonemes`: timings files (``start end phoneme``) to tracks, and back.
- :mod:`runtime.lipsync.contacts`: bilabial and labiodental contacts on a package's mouth points.
"""
