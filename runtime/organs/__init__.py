"""The speech organs' motion in numpy: where teeth, tongue, eyes and lids are at an alpha.

:mod:`runtime.organs.reference` is the reference the GPU's organ pass (``runtime/gl/organs.py``)
is tested against; its names are importable from here (``from runtime.organs import
organ_vertices``), the path tools outside the project use.
"""

from runtime.organs.reference import organ_normals, organ_vertices, rigid_transform, rotation_matrix, step_indices

__all__ = ["organ_normals", "organ_vertices", "rigid_transform", "rotation_matrix", "step_indices"]
