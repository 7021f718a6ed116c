"""What a build is told: its settings (recorded in every package's provenance) and its error."""

from __future__ import annotations

from dataclasses import dataclass

from runtime.errors import InputError

__all__ = ["BUILDER", "BuildError", "BuildSettings"]

BUILDER = "conformation.speaker"


class BuildError(InputError):
    """A session and generic mesh that cannot be built as given."""


@dataclass
class BuildSettings:
    """Settings recorded in every package's provenance."""

    # The matching's lattice before the neutral fit (0: none, the landmark similarity only).
    # Its cells follow the creases of the coarse fleshpoint surface and bend a scan's eyes and
    # mouth; the neutral fit does not need it.
    levels: int = 0
    rw: float = 10.0                # landmark weight of the lattice match
    linear: str = "similarity"      # global stage of the lattice match after the rigid one
    symmetric: bool = False
    iterations: int = 20
    # The neutral fit (conformation.speaker.neutral, .shell): strain, bending, membrane and rest
    # weights of the deformation through the neutral frame's fleshpoints (pairing weight 1), and
    # the closest-point rounds.
    neutral_strain: float = 3e-3
    neutral_mu: float = 3e-5
    neutral_lam: float = 3e-4
    neutral_eps: float = 3e-7
    neutral_far_mm: float | None = 15.0   # bending grows over this distance from the face's fleshpoints
    neutral_rounds: int = 4
    # The per-frame deformation (conformation.registration.FrameDeformer), pairing weight 1:
    # near-hard, so every frame's mesh meets its fleshpoints (the lip contour's among them),
    # with a membrane term that keeps the mouth's inside between the lips that carry it.
    mu: float = 3e-3                # bending weight (cotangent)
    lam: float = 3e-3               # membrane weight
    eps: float = 3e-4               # pull to rest
    laplacian: str = "cotangent"    # of the per-frame deformation: 'cotangent' or 'uniform'
    max_edge_ratio: float = 3.0     # fleshpoint triangulation
    facing_mm: float = 12.0         # generic vertices this close to the fleshpoint surface are matched
    sample_frames: int = 12         # frames whose meshes are solved to report the following error
    # Fleshpoint regression coefficients under this many standard errors are zero (None: keep
    # all): measurement noise otherwise moves static skin, the cranium included.
    significance: float | None = 3.0
    # Appearance (method 3.2): 'linear', 'convex', 'none', or None for the default: 'linear'
    # when the photo frames span the parameters ([1, alpha] of full rank, at least P + 1
    # frames: the more accurate model), else 'convex' (3 or more frames), else 'none'.
    texture_model: str | None = None
    texture_size: int | None = None  # texels (square); default the generic texture's width, else 1024
