"""The subcommands of ``talkinghead``: the registry, one entry per command or family.

Each command module has a ``register_*(subparsers, formatter)`` that adds its parser and sets
``run`` to its handler; the module is imported only when the parser is built, and heavy imports
(moderngl, PyAV, OpenImageIO, the builder) happen inside the handlers, so ``talkinghead --help``
is instant and a missing optional piece fails only the command that needs it.

=================  ==========================================================
module             commands
=================  ==========================================================
``cmd_play``       ``demo``, ``play``, ``stream``
``cmd_serve``      ``serve``
``cmd_render``     ``render``
``cmd_package``    ``info``, ``phantom``
``cmd_build``      ``build``, ``track``
``cmd_calibrate``  ``calibrate``
``cmd_mpeg4``      ``convert``, ``export``
``cmd_match``      ``match``
``cmd_shapes``     ``ct``, ``shapes``
``cmd_diff``       ``diff``
``cmd_speech``     ``say``, ``lipsync``
``batch.cli``      ``batch``
=================  ==========================================================

Shared options are :mod:`talkinghead.options`'s; the track readers ``play`` and ``batch``
share are :mod:`talkinghead.inputs`'s; the user-error test is :mod:`talkinghead.errors`'s.
"""

from __future__ import annotations

import importlib

__all__ = ["REGISTRY", "version"]


def version():
    from runtime import __version__

    return __version__


def _lazy(module, function):
    """A register function that imports ``talkinghead.MODULE`` only when the parser is built."""

    def register(subparsers, formatter):
        getattr(importlib.import_module(f"talkinghead.{module}"), function)(subparsers, formatter)

    return register


#: The subcommands in ``talkinghead --help`` order.
REGISTRY = (
    _lazy("cmd_play", "register_demo"), _lazy("cmd_play", "register_play"), _lazy("cmd_play", "register_stream"),
    _lazy("cmd_serve", "register_serve"), _lazy("cmd_render", "register_render"),
    _lazy("cmd_package", "register_info"), _lazy("cmd_package", "register_phantom"),
    _lazy("cmd_build", "register_build"), _lazy("cmd_build", "register_track"),
    _lazy("cmd_calibrate", "register_calibrate"),
    _lazy("cmd_mpeg4", "register_convert"), _lazy("cmd_mpeg4", "register_export"),
    _lazy("cmd_match", "register_match"),
    _lazy("cmd_shapes", "register_ct"), _lazy("cmd_shapes", "register_shapes"), _lazy("cmd_diff", "register_diff"),
    _lazy("cmd_speech", "register_say"), _lazy("cmd_speech", "register_lipsync"),
    _lazy("batch.cli", "register_batch"), _lazy("cmd_adapt", "register_adapt"),
)
