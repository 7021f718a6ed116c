"""``talkinghead diff``: compare two images with idiff's verdicts and exit codes."""

from __future__ import annotations

import sys
from pathlib import Path

from . import options

__all__ = ["register_diff"]


def _usage_errors_exit(parser, status):
    """Make ``parser``'s usage errors exit with ``status`` instead of argparse's 2."""
    def error(message):
        parser.print_usage(sys.stderr)
        parser.exit(status, f"{parser.prog}: error: {message}\n")

    parser.error = error


def register_diff(subparsers, formatter):
    from render.compare import DEFAULT_THRESHOLDS as t

    parser = subparsers.add_parser(
        "diff",
        help="compare two images (idiff's verdicts and exit codes)",
        description="Compare image A with image B through OpenImageIO. Exit status: 0 pass, 1 warn,\n"
        "2 fail, 3 size mismatch, 4 file error. Errors are in [0, 1] channel units.",
        formatter_class=formatter,
    )
    parser.add_argument("a", type=Path, help="image A (e.g. the golden image)")
    parser.add_argument("b", type=Path, help="image B (e.g. the new render)")
    parser.add_argument("--fail", type=options.non_negative_number, default=t.fail, help="per-pixel failure threshold")
    parser.add_argument("--failpercent", type=options.non_negative_number, default=t.failpercent, help="%% of pixels allowed over --fail")
    parser.add_argument("--hardfail", type=options.non_negative_number, default=t.hardfail, help="any pixel over this fails")
    parser.add_argument("--warn", type=options.non_negative_number, default=t.warn, help="per-pixel warning threshold")
    parser.add_argument("--warnpercent", type=options.non_negative_number, default=t.warnpercent, help="%% of pixels allowed over --warn")
    parser.add_argument("-o", "--output", type=Path, help="write a diff image here when the images differ")
    # A file that cannot be read or written is idiff's "file error", not a verdict.
    parser.set_defaults(run=run_diff, user_error_status=4)
    _usage_errors_exit(parser, 4)        # 2 is the FAIL verdict: a mistyped command must not read as one


def run_diff(args):
    from render.compare import compare_files, with_overrides

    thresholds = with_overrides(
        fail=args.fail, failpercent=args.failpercent, hardfail=args.hardfail, warn=args.warn, warnpercent=args.warnpercent
    )
    comparison = compare_files(args.a, args.b, thresholds=thresholds, diff_path=args.output)
    print(comparison.line())
    return comparison.status
