"""talkinghead runtime: conformation packages, the numpy face model, tracks and the GPU player.

Depends on numpy and moderngl only; never imports ``conformation``, ``render`` or the CLI.
"""

__version__ = "0.1.0"
