"""``talkinghead batch JOBS -o OUTDIR [--workers N] [--ray [ADDRESS]] [-q]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from runtime.errors import InputError

from ..options import add_framing, whole_number

DESCRIPTION = """\
Render every job of JOBS into OUTDIR: JSON lines (or CSV with the same columns), one job each,
  {"package": "spk1.cpkg", "track": "utt1.csv", "audio": "utt1.wav", "output": "spk1/utt1.mp4"}
with one driver (track: .csv/.json, fap: .fap, phonemes: .txt/.tsv/.lab, or text: words that
eSpeak NG speaks, with optional voice and rate, as `talkinghead say` does) and optional size
("512x512"), fps, camera, view, zoom, orbit ("30,10") and samples; relative paths resolve
against the jobs file.

Jobs run on local worker processes (default: one per CPU), each keeping one GL context and
its loaded packages, or with --ray on Ray actors: alone, a local Ray runtime; --ray auto or
--ray ray://HOST:PORT joins a cluster. A failed job is recorded in OUTDIR/batch-summary.jsonl
and the others go on (exit status 1 if any failed); a job whose worker dies is retried once;
a rerun skips jobs whose output exists and whose inputs and settings are unchanged."""


class BatchOptionError(InputError):
    """A batch option that cannot be used here (e.g. --ray without Ray installed)."""


def _address(text):
    if text in ("local", "auto") or text.startswith("ray://") or text.rpartition(":")[2].isdigit():
        return text
    raise argparse.ArgumentTypeError(
        f"expected local, auto, HOST:PORT or ray://HOST:PORT, found {text!r} (put a bare --ray after JOBS)"
    )


def register_batch(subparsers, formatter):
    parser = subparsers.add_parser(
        "batch", help="render a jobs file (JSON lines or CSV) on local workers or a Ray cluster",
        description=DESCRIPTION, formatter_class=formatter,
    )
    parser.add_argument("jobs", type=Path, help="jobs file: JSON lines, or .csv")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUTDIR", help="output folder")
    parser.add_argument(
        "--workers", type=whole_number, metavar="N",
        help="local worker processes (default: the CPU count); with --ray, renderer actors "
        "(default: one per GPU, or per CPU on a cluster without GPUs)",
    )
    parser.add_argument(
        "--ray", nargs="?", const="local", type=_address, metavar="ADDRESS",
        help="run on Ray: alone, a local Ray runtime; 'auto', HOST:PORT or ray://HOST:PORT, a cluster",
    )
    parser.add_argument(
        "--backend", choices=("auto", "egl", "osmesa"), default="auto",
        help="headless OpenGL backend of the workers (auto: EGL, then OSMesa)",
    )
    add_framing(parser.add_argument_group("framing of the jobs that do not give view, zoom or orbit"))
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no closing summary line")
    parser.set_defaults(run=run_batch_command)


def _engine(args):
    if args.ray is None:
        from .pool import LocalPool

        return LocalPool(args.workers, backend=args.backend)
    try:
        from .ray_engine import RayEngine
    except ImportError as error:
        raise BatchOptionError(
            f"--ray: needs the ray package ({error}); install it with pip install 'talkinghead[cluster]'"
        ) from None
    return RayEngine(None if args.ray == "local" else args.ray, actors=args.workers, backend=args.backend)


def run_batch_command(args):
    from .run import run_batch

    framing = {"view": args.view, "zoom": args.zoom, "orbit": tuple(args.orbit)}
    report = run_batch(args.jobs, args.output, engine=_engine(args), quiet=args.quiet, framing=framing)
    for record in report.records:
        for warning in record.warnings:
            print(f"talkinghead batch: warning: {record.job}: {warning}", file=sys.stderr)
        if record.status == "failed":
            print(f"talkinghead batch: failed: {record.job}: {record.error}", file=sys.stderr)
    if not args.quiet:
        print(report.line())
    return 1 if report.failed else 0
