"""talkinghead runtime: conformation packages, the numpy face model, tracks and the GPU player.

Depends on numpy and moderngl (``runtime.live`` also on websockets and python-osc); never imports
``conformation``, ``render``, ``speech`` or the CLI.
"""

__version__ = "0.1.0"
