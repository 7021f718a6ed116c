"""The ``talkinghead`` command line: the composition root of runtime, render and conformation.

``create_parser()`` builds the argparse tree and ``main(argv)`` runs it, so tests call both
directly. Errors the user caused (a bad file, a bad option value) print one line and exit 2;
anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import warnings

from . import commands, outputs
from .errors import is_user_error

EXIT_USER_ERROR = 2


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Help with each option's default as one would type it (``512x512``, ``#ffffff``).

    An option's ``type`` may carry a ``show`` function that turns a parsed value back into its
    text; options without a default (None), flags and required options show none.
    """

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("%(default)" in text or default is None or default is False or default is argparse.SUPPRESS
                or action.required or isinstance(action, argparse._HelpAction) or default == []):
            return text
        show = getattr(action.type, "show", None)
        shown = show(default) if show is not None else default
        return f"{text} (default: {str(shown).replace('%', '%%')})"


def create_parser():
    """The argument parser of ``talkinghead`` and all its subcommands."""
    parser = argparse.ArgumentParser(
        prog="talkinghead",
        description=(
            "MPEG-4-style talking heads: build a speaker's conformation package, then play\n"
            "six-parameter articulation tracks on any package, headless.\n\n"
            "Start with `talkinghead demo`, then `talkinghead phantom -o speaker.cpkg` and\n"
            "`talkinghead play speaker.cpkg track.csv -o out.mp4`."
        ),
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {commands.version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for register in commands.REGISTRY:
        register(subparsers, _Formatter)
    return parser


class _Terminated(BaseException):
    """SIGTERM or SIGHUP arrived: unwinds like Ctrl-C, so every writer removes its temporary
    output (a BaseException, so no ``except Exception`` on the way swallows it)."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


def _terminate(signum, frame):
    raise _Terminated(signum)


@contextlib.contextmanager
def _termination_unwinds():
    """SIGTERM and SIGHUP raise :class:`_Terminated` while the command runs (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, _terminate) for signum in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def main(argv=None):
    """Run the CLI; returns the process exit status."""
    parser = create_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings(), _termination_unwinds():
            # Library warnings (clamped values, dropped frames) reach the user as one line each,
            # whatever filters the host process set (a test runner turns them into errors).
            warnings.simplefilter("default", UserWarning)
            warnings.showwarning = _show_warning
            args.option_names = _option_names(parser, args)     # for a command's own output checks
            outputs.check_command_outputs(args)
            with _stdout_named():
                return int(args.run(args) or 0)
    except _Terminated as stop:
        name = signal.Signals(stop.signum).name
        print(f"talkinghead {args.command}: stopped by {name}; nothing was left half-written", file=sys.stderr)
        return 128 + stop.signum
    except BrokenPipeError:
        # The reader went away (`talkinghead info x | head`): stop quietly, as Unix tools do;
        # point stdout at /dev/null so the interpreter's final flush does not fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:
        print(f"talkinghead {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as error:
        if not is_user_error(error):
            raise
        print(f"talkinghead {args.command}: error: {one_line(error)}", file=sys.stderr)
        return getattr(args, "user_error_status", EXIT_USER_ERROR)


def _option_names(parser, args):
    """Argument name to the option as the user typed it (``-o``, ``--fit-report``, ``OUTPUT``),
    from the parser of the (sub)command that ran, for messages about outputs."""
    while True:
        chosen = [action.choices[getattr(args, action.dest)] for action in parser._actions
                  if isinstance(action, argparse._SubParsersAction) and getattr(args, action.dest, None)]
        if not chosen:
            break
        parser = chosen[0]
    return {action.dest: action.option_strings[0] if action.option_strings else (action.metavar or action.dest.upper())
            for action in parser._actions if not isinstance(action.metavar, tuple)}


class _NamedStdout:
    """``sys.stdout`` whose write errors name it: printing to ``> /dev/full`` gives "stdout: No
    space left on device", not an errno without a file. Everything else is the stream's own."""

    def __init__(self, stream):
        self._stream = stream

    def __getattr__(self, name):
        return getattr(self._stream, name)

    def _failed(self, error):
        from runtime.errors import OutputError

        with contextlib.suppress(OSError, ValueError, AttributeError):
            # The unwritten bytes go nowhere, so the interpreter's last flush does not fail again.
            os.dup2(os.open(os.devnull, os.O_WRONLY), self._stream.fileno())
        return OutputError(f"stdout: {error.strerror or error}: what the command printed could not be written whole")

    def write(self, text):
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            raise
        except OSError as error:
            raise self._failed(error) from error

    def flush(self):
        try:
            return self._stream.flush()
        except BrokenPipeError:
            raise
        except OSError as error:
            raise self._failed(error) from error


@contextlib.contextmanager
def _stdout_named():
    """Stdout's write errors name stdout while the command runs (and at its final flush)."""
    stream = sys.stdout
    sys.stdout = _NamedStdout(stream)
    try:
        yield
        sys.stdout.flush()
    finally:
        sys.stdout = stream


def one_line(error):
    """An error's message on one line, as the CLI prints it (``OSError``: file and reason)."""
    text = str(error) if not isinstance(error, KeyError) else str(error.args[0])
    if isinstance(error, OSError) and error.filename and error.strerror:
        text = f"{error.filename}: {error.strerror}"
    return " ".join(text.split())


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"talkinghead: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
