"""The ``talkinghead`` command line: the composition root of runtime, render and conformation.

``create_parser()`` builds the argparse tree and ``main(argv)`` runs it, so tests call both
directly. Errors the user caused (a bad file, a bad option value) print one line and exit 2;
anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings

from . import commands

EXIT_USER_ERROR = 2


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    pass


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


def main(argv=None):
    """Run the CLI; returns the process exit status."""
    parser = create_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            # Library warnings (clamped values, dropped frames) reach the user as one line each.
            warnings.showwarning = _show_warning
            return int(args.run(args) or 0)
    except BrokenPipeError:
        # The reader went away (`talkinghead info x | head`): stop quietly, as Unix tools do;
        # point stdout at /dev/null so the interpreter's final flush does not fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:
        print(f"talkinghead {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as error:
        if not commands.is_user_error(error):
            raise
        print(f"talkinghead {args.command}: error: {_one_line(error)}", file=sys.stderr)
        return EXIT_USER_ERROR


def _one_line(error):
    text = str(error) if not isinstance(error, KeyError) else str(error.args[0])
    if isinstance(error, OSError) and error.filename and error.strerror:
        text = f"{error.filename}: {error.strerror}"
    return " ".join(text.split())


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"talkinghead: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
