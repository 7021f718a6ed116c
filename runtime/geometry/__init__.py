"""The face's geometry in numpy: the reference the GPU passes are tested against.

- :mod:`runtime.geometry.model`: ``articulate(M, A, alpha)``, vertex normals, texture weights.
- :mod:`runtime.geometry.normals`: exact normals of the articulated surface.

The speech organs' numpy reference is its own room, :mod:`runtime.organs`.
"""
