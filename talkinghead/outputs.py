"""One rule for every file a command writes: no output over an input, no two outputs on one file,
all outputs or none.

A command's main output is ``args.output``; the others it writes (``--timings``, ``--report``,
``--fit-report`` ...) it names in ``side_outputs`` (its parser's defaults). Every other file-like
argument is an input. :func:`refuse_clashes` runs for every command before its work starts
(:func:`talkinghead.cli.main`), and again in a command for outputs it derives itself (``track``'s
default fit report beside the track). "The same file" follows symbolic links and, where both
files exist, compares inodes, so a hard link or ``./x`` is caught as well as ``x``.

:func:`outputs_together` stages the outputs in temporaries beside their destinations and renames
them into place only when the whole command has worked: a failed command leaves none of them.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from .errors import UserError

__all__ = ["OutputClashError", "check_command_outputs", "file_arguments", "outputs_together", "refuse_clashes",
           "same_file"]


class OutputClashError(UserError):
    """An output names an input, or two outputs name one file."""


def same_file(a, b):
    """Whether paths ``a`` and ``b`` name one file (symbolic links followed; by inode where both exist).

    A name the file system cannot take (too long, a NUL byte) names no file: False.
    """
    try:
        a, b = Path(a), Path(b)
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except (OSError, ValueError):
        return False


def _names_file(text):
    """Whether an argument given as text (``say``'s TEXT, ``match``'s meshes) names an existing file.

    Text too long for a file name, or holding a NUL byte, is not one (no ``File name too long``).
    """
    try:
        return bool(text) and Path(text).is_file()
    except (OSError, ValueError):
        return False


def _writes_a_file(value):
    """An output value that names one file: not stdout (``-``) nor an image pattern (``%03d``)."""
    return isinstance(value, (str, os.PathLike)) and str(value) not in ("", "-") and "%" not in str(value)


def file_arguments(args):
    """The outputs and inputs of a parsed command line.

    Returns
    -------
    outputs : dict of str to Path
        ``output`` and every name in ``args.side_outputs`` that was given and names one file.
    inputs : dict of str to Path
        Every other argument that is a path, or text naming an existing file (list items too).
    """
    side = tuple(getattr(args, "side_outputs", ()))
    outputs, inputs = {}, {}
    for name, value in vars(args).items():
        if name in ("side_outputs", "run", "option_names"):
            continue
        if name == "output" or name in side:
            if _writes_a_file(value):
                outputs[name] = Path(value)
            continue
        items = value if isinstance(value, (list, tuple)) else (value,)
        paths = [Path(item) for item in items
                 if isinstance(item, Path) or (isinstance(item, str) and _names_file(item))]
        for index, path in enumerate(paths):
            inputs[name if len(paths) == 1 else f"{name}[{index}]"] = path
    return outputs, inputs


def _shown(name, option_names):
    """How the user typed the option called ``name`` (``-o``, ``--fit-report``, ``OUTPUT``)."""
    base = name.split("[")[0]
    return option_names.get(base) or ("-o" if base == "output" else f"--{base.replace('_', '-')}")


def refuse_clashes(outputs, inputs, option_names=None):
    """Refuse an output that is an input, and two outputs that name one file.

    Parameters
    ----------
    outputs, inputs : dict of str to Path
        As :func:`file_arguments` returns them (argument name to path).
    option_names : dict of str to str, optional
        Argument name to the option as typed (``{"fit_report": "--fit-report"}``); default
        ``--name-with-dashes`` (``-o`` for ``output``).

    Raises
    ------
    OutputClashError
        Naming the file and both arguments.
    """
    option_names = option_names or {}
    items = list(outputs.items())
    for index, (name, path) in enumerate(items):
        for other, other_path in items[index + 1:]:
            if same_file(path, other_path):
                raise OutputClashError(
                    f"{path}: {_shown(name, option_names)} and {_shown(other, option_names)} name the same "
                    "file: give each output its own name")
        for source, source_path in inputs.items():
            if same_file(path, source_path):
                raise OutputClashError(
                    f"{path}: the output is also an input ({_shown(source, option_names)}); writing it as "
                    f"{_shown(name, option_names)} would destroy that input: choose another output name")


def check_command_outputs(args, option_names=None):
    """:func:`refuse_clashes` on a parsed command line (what :func:`talkinghead.cli.main` runs)."""
    outputs, inputs = file_arguments(args)
    refuse_clashes(outputs, inputs, option_names or getattr(args, "option_names", None))


class _Staging:
    """The outputs of one command, written to temporaries until :func:`outputs_together` ends."""

    def __init__(self):
        self.staged = []

    def reserve(self, path):
        """A temporary beside ``path`` (same suffix) that becomes ``path`` when the command succeeds.

        Reserved at once, so an output folder that is missing or read-only fails before the work.
        """
        from runtime import atomic

        tmp = atomic.reserve(path)
        self.staged.append((tmp, Path(path)))
        return tmp

    def stage(self, path, write):
        """``write(tmp)`` writes the output for ``path`` into its temporary."""
        from runtime import atomic

        tmp = self.reserve(path)
        try:
            write(tmp)
        except OSError as error:
            raise atomic.output_error(error, path, tmp) from error
        return tmp

    def __call__(self, path, write):
        return self.stage(path, write)


@contextlib.contextmanager
def outputs_together():
    """Stage a command's outputs and rename them into place only if the block succeeds.

    Yields a staging object: ``stage.reserve(path)`` returns a temporary to write ``path``
    into; ``stage(path, write)`` calls ``write(tmp)`` at once. An error anywhere in the block
    (Ctrl-C and SIGTERM included) removes every temporary: either all outputs appear or none.

    Examples
    --------
    >>> with outputs_together() as stage:  # doctest: +SKIP
    ...     track_tmp, report_tmp = stage.reserve("t.csv"), stage.reserve("t.fit.csv")
    ...     write_track(track, track_tmp); write_report(report_tmp)
    """
    from runtime import atomic

    staging = _Staging()
    try:
        yield staging
        for tmp, path in staging.staged:
            atomic.commit(tmp, path)
    except BaseException:
        for tmp, _ in staging.staged:
            atomic.discard(tmp)
        raise
