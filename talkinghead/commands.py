"""Subcommands of ``talkinghead``: each registers its parser and sets ``run`` to its handler.

Heavy imports (moderngl, PyAV, OpenImageIO, the builder) happen inside the handlers, so
``talkinghead --help`` is instant and a missing optional piece fails only the command that
needs it.
"""

from __future__ import annotations

import errno
import importlib
import math
import sys
import time
from pathlib import Path

from runtime.errors import InputError, OutputError

from . import playback
from .errors import UserError
from . import options
from .options import add_max_frames

# What the user (or the machine's disk) can cause; anything else is a bug and keeps its
# traceback. Every format and input error of the four packages subclasses InputError, every
# output that could not be written whole is an OutputError, so none needs naming here.
USER_ERRORS = (InputError, OutputError, FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError)
# File-system conditions that are no bug of ours, whoever raised them (a full disk on stdout).
FILE_SYSTEM_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOENT,
                                errno.ENOTDIR, errno.EISDIR, errno.EFBIG, errno.ENAMETOOLONG, errno.EEXIST,
                                errno.EIO, errno.EXDEV, errno.ETXTBSY, errno.EMFILE, errno.ENFILE})


def is_user_error(error):
    """True for an error the user caused (bad file, bad value) or a file-system condition
    (disk full, read-only folder): one line and exit 2."""
    if isinstance(error, USER_ERRORS):
        return True
    return isinstance(error, OSError) and error.errno in FILE_SYSTEM_ERRNOS


def version():
    from runtime import __version__

    return __version__


# ---------------------------------------------------------------------------------------------
# Shared options




def _add_strict(parser):
    from .cmd_mpeg4 import add_strict

    add_strict(parser)


# ---------------------------------------------------------------------------------------------
# demo


def register_demo(subparsers, formatter):
    parser = subparsers.add_parser(
        "demo",
        help="write demo.mp4: the phantom speaker saying a sentence",
        description="Generate the synthetic phantom speaker and make it say the built-in sentence.\n"
        "Needs no data files and no GPU.",
        formatter_class=formatter,
    )
    parser.add_argument("-o", "--output", type=Path, default=Path("demo.mp4"), help="output video (.mp4)")
    parser.add_argument("--seed", type=options.seed, default=0, help="phantom anatomy seed")
    parser.add_argument("--fps", type=options.frame_rate, default=25.0, help="frames per second")
    options.add_view_options(parser)
    options.add_quiet(parser)
    parser.set_defaults(run=run_demo)


def run_demo(args):
    from conformation.phantom.speaker import build_phantom_speaker
    from runtime.lipsync.coarticulation import sentence_track

    # The real pipeline: a phantom motion-capture session, built into a package, then played.
    started = time.perf_counter()
    package = build_phantom_speaker(args.seed, quiet=args.quiet)
    if not args.quiet:
        print(f"built {package.speaker} from a phantom session: {package.n_vertices} vertices "
              f"({time.perf_counter() - started:.1f} s)")
    track = sentence_track("demo", fps=args.fps)
    result = playback.play(package, track, args.output, fps=args.fps, view=options.view_of(args), quiet=args.quiet)
    _report(result, args.quiet)


# ---------------------------------------------------------------------------------------------
# play


def register_play(subparsers, formatter):
    parser = subparsers.add_parser(
        "play",
        help="render a parameter track on a package to video or images",
        description="Play a six-parameter track (CSV or JSON, values in SD units) on any package.\n"
        "OUTPUT is a video (.mp4) or an image sequence pattern (frames/%05d.png, .exr, .tif).",
        formatter_class=formatter,
    )
    parser.add_argument("package", type=Path, help="conformation package (.cpkg)")
    parser.add_argument("track", type=Path, nargs="?", help="parameter track (.csv, .json or MPEG-4 .fap)")
    parser.add_argument(
        "--phonemes", type=Path, metavar="FILE",
        help="lip-sync from phoneme timings instead of a track (start end phoneme per line)",
    )
    parser.add_argument("-o", "--output", type=Path, required=True, help="output .mp4 or image pattern")
    parser.add_argument("--audio", type=Path, help="audio to mux (WAV or anything FFmpeg decodes); cut or padded to the video")
    parser.add_argument("--fps", type=options.frame_rate, default=25.0, help="output frame rate")
    parser.add_argument(
        "--interpolation", choices=("linear", "cubic"), default="cubic",
        help="resampling to the frame rate; cubic is monotone (never overshoots)",
    )
    add_max_frames(parser)
    _add_strict(parser)
    options.add_view_options(parser)
    options.add_quiet(parser)
    parser.set_defaults(run=run_play)


def run_play(args):
    from runtime.package import load_package

    from . import cmd_mpeg4

    if (args.track is None) == (args.phonemes is None):
        raise UserError("give either a TRACK or --phonemes FILE")
    package = load_package(args.package)
    track, duration = cmd_mpeg4.read_play_input(
        args.track or args.phonemes, package=package, fps=args.fps, phonemes=args.phonemes is not None, audio=args.audio,
        strict=args.strict, max_frames=args.max_frames,
    )
    result = playback.play(
        package, track, args.output, fps=args.fps, view=options.view_of(args), audio=args.audio,
        interpolation=args.interpolation, duration=duration, quiet=args.quiet, max_frames=args.max_frames,
    )
    _report(result, args.quiet)


def _report(result, quiet):
    if not quiet:
        print(f"wrote {result.output}: {result.frames} frames, {result.duration:.2f} s at {result.fps:g} fps"
              f" ({result.seconds:.1f} s, {result.frames / max(result.seconds, 1e-9):.0f} frames/s)")


# ---------------------------------------------------------------------------------------------
# stream


def register_stream(subparsers, formatter):
    parser = subparsers.add_parser(
        "stream",
        help="render parameter lines from stdin live",
        description="Read JSON lines {\"t\": 0.04, \"alpha\": {\"jaw_open\": 1.2}} (or CSV lines after a header\n"
        "t,jaw_open,...) from stdin and render them, paced to the wall clock. When input lags the\n"
        "last pose is held; when rendering lags frames are dropped and counted. End of input,\n"
        "Ctrl-C or SIGTERM finish the output cleanly. -o - writes raw RGB frames (W*H*3 bytes each,\n"
        "rows top first) to stdout, e.g. | ffplay -f rawvideo -pixel_format rgb24 -video_size 512x512 -",
        formatter_class=formatter,
    )
    parser.add_argument("package", type=Path, help="conformation package (.cpkg)")
    parser.add_argument("-o", "--output", required=True, help="output .mp4, image pattern, or - for raw RGB on stdout")
    parser.add_argument("--fps", type=options.frame_rate, default=25.0, help="output frame rate")
    parser.add_argument(
        "--as-fast-as-possible", action="store_true",
        help="do not pace to the wall clock: frame k shows the pose at stream time k/fps",
    )
    add_max_frames(parser)
    _add_strict(parser)
    options.add_view_options(parser)
    options.add_quiet(parser)
    parser.set_defaults(run=run_stream)


def run_stream(args):
    import signal
    import statistics

    from runtime.package import load_package

    if sys.stdin is None or sys.stdin.closed:
        raise UserError("stdin is closed: nothing to stream (pipe JSON or CSV lines into it)")
    package = load_package(args.package)
    previous = {}

    def hook(player):
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            previous[signum] = signal.signal(signum, lambda *_: player.stop())

    try:
        stats = playback.stream(
            package, sys.stdin, args.output, fps=args.fps, view=options.view_of(args), paced=not args.as_fast_as_possible,
            quiet=args.quiet, on_player=hook, max_frames=args.max_frames, strict=args.strict,
        )
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if not args.quiet:
        latency = ""
        # As fast as possible, every line is read long before its frame: latency means nothing.
        if stats.latencies and not args.as_fast_as_possible:
            ms = sorted(1000 * v for v in stats.latencies)
            latency = f", latency median {statistics.median(ms):.1f} ms, p99 {ms[min(len(ms) - 1, int(0.99 * len(ms)))]:.1f} ms"
        print(
            f"stream: {stats.frames} frames, {stats.dropped} dropped, {stats.lines} lines ({stats.skipped} skipped){latency}",
            file=sys.stderr,
        )


# ---------------------------------------------------------------------------------------------
# render


def register_render(subparsers, formatter):
    parser = subparsers.add_parser(
        "render",
        help="render one pose to an image",
        description="Render a package at one parameter vector, e.g.\n"
        "  talkinghead render speaker.cpkg --param jaw_open=2 --param lip_round=-1 -o frame.png\n"
        "Head-pose channels turn and move the head: --param head_yaw=20 (degrees; head_pitch, head_roll;\n"
        "head_x, head_y, head_z in mm).",
        formatter_class=formatter,
    )
    parser.add_argument("package", type=Path, help="conformation package (.cpkg)")
    parser.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="parameter value in SD units (repeatable)"
    )
    parser.add_argument("-o", "--output", type=Path, required=True, help="image file (.png, .exr, .tif, ...)")
    options.add_view_options(parser)
    options.add_quiet(parser)
    parser.set_defaults(run=run_render)


def run_render(args):
    from runtime.camera import pose_matrix
    from runtime.package import load_package
    from runtime.parameters import HEAD_CHANNELS, alpha_vector
    from runtime.tracks import head_pose_centre

    package = load_package(args.package)
    values = {}
    for item in args.param:
        name, sep, text = item.partition("=")
        try:
            if not sep:
                raise ValueError
            values[name.strip()] = float(text)
        except ValueError:
            raise UserError(f"--param: expected NAME=VALUE such as jaw_open=2, found {item!r}") from None
        if not math.isfinite(values[name.strip()]):
            raise UserError(f"--param: expected a finite value in SD units, found {item!r}")
    # An explicit request: a parameter this speaker lacks is refused, not ignored.
    head = {k: values.pop(k) for k in list(values) if k in HEAD_CHANNELS}
    alpha = alpha_vector(values, package.parameter_names, speaker=package.speaker, where="--param")
    alpha = _clamp_to_ranges(package, alpha)
    pose = None
    if head:
        pose = pose_matrix(*_clamp_head(alpha_vector(head, HEAD_CHANNELS, where="--param")),
                           centre=head_pose_centre(package))
    playback.render_still(package, alpha, args.output, view=options.view_of(args), head_pose=pose)
    if not args.quiet:
        print(f"wrote {args.output}: {args.size[0]}x{args.size[1]}, {args.camera} camera")


def _clamp_to_ranges(package, alpha):
    """(P,) alpha clamped to the package's parameter ranges, with one warning naming what moved."""
    import warnings

    import numpy as np

    clamped = np.clip(alpha, [p.min for p in package.parameters], [p.max for p in package.parameters])
    moved = [f"{p.name}={a:g} to {c:g}" for p, a, c in zip(package.parameters, alpha, clamped) if a != c]
    if moved:
        warnings.warn(f"clamped to the package's parameter range: {', '.join(moved)}", stacklevel=2)
    return clamped


def _clamp_head(pose):
    """(6,) head-pose values clamped to :data:`runtime.parameters.HEAD_RANGES`, with one warning."""
    import warnings

    from runtime.parameters import HEAD_CHANNELS, clamp_head_pose

    clamped, outside = clamp_head_pose(pose)
    moved = [f"{name}={a:g} to {c:g}" for name, a, c, out in zip(HEAD_CHANNELS, pose, clamped, outside) if out]
    if moved:
        warnings.warn(f"clamped to the head-pose range: {', '.join(moved)}", stacklevel=2)
    return clamped


# ---------------------------------------------------------------------------------------------
# info


def register_info(subparsers, formatter):
    parser = subparsers.add_parser(
        "info", help="summarise a package", description="Print a readable summary of a conformation package.",
        formatter_class=formatter,
    )
    parser.add_argument("package", type=Path, help="conformation package (.cpkg)")
    parser.set_defaults(run=run_info)


def run_info(args):
    from runtime.package import load_package

    print(playback.describe(load_package(args.package), args.package))


# ---------------------------------------------------------------------------------------------
# phantom


def register_phantom(subparsers, formatter):
    parser = subparsers.add_parser(
        "phantom",
        help="write a synthetic speaker with known ground truth",
        description="Generate the phantom speaker (anatomy from --seed) and write its package, with M and A\n"
        "fitted to the phantom's true motion and three convex key textures.",
        formatter_class=formatter,
    )
    parser.add_argument("--seed", type=options.seed, default=0, help="anatomy seed")
    parser.add_argument("--texture-size", type=int, default=512, help="texture width and height in texels")
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("-o", "--output", type=options.package_output, help="package to write (.cpkg)")
    target.add_argument(
        "--session", type=Path, metavar="DIR",
        help="write a phantom motion-capture session (C3D, session.toml, ground-truth alpha) instead",
    )
    target.add_argument(
        "--skulls", type=Path, metavar="DIR",
        help="write phantom skull and mandible subjects with CT volumes and their ground truth instead",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run_phantom)


def run_phantom(args):
    from conformation.phantom.fdp import with_mpeg4
    from conformation.phantom.head import phantom_package
    from runtime.package import save_package

    if args.skulls is not None:
        from .cmd_shapes import write_phantom_skulls

        return write_phantom_skulls(args.skulls, seed=args.seed, quiet=args.quiet)
    if args.session is not None:
        from .cmd_build import write_phantom_session

        print(write_phantom_session(args.session, args.seed))
        return
    if not 16 <= args.texture_size <= 8192:
        raise UserError(f"--texture-size: expected 16..8192 texels, found {args.texture_size}")
    package = with_mpeg4(phantom_package(args.seed, texture_size=args.texture_size))
    save_package(package, args.output)
    print(f"wrote {args.output}: {package.speaker}, {package.n_vertices} vertices, {len(package.faces)} faces")


def register_match(subparsers, formatter):
    from . import cmd_match

    cmd_match.add_parser(subparsers)


# ---------------------------------------------------------------------------------------------
# diff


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


def _lazy(module, function):
    """A register function that imports ``talkinghead.MODULE`` only when the parser is built."""

    def register(subparsers, formatter):
        getattr(importlib.import_module(f"talkinghead.{module}"), function)(subparsers, formatter)

    return register


REGISTRY = (
    register_demo, register_play, register_stream, _lazy("cmd_serve", "register_serve"), register_render,
    register_info, register_phantom,
    _lazy("cmd_build", "register_build"), _lazy("cmd_build", "register_track"),
    _lazy("cmd_mpeg4", "register_convert"), _lazy("cmd_mpeg4", "register_export"), register_match,
    _lazy("cmd_shapes", "register_ct"), _lazy("cmd_shapes", "register_shapes"), register_diff,
    _lazy("cmd_speech", "register_say"), _lazy("cmd_speech", "register_lipsync"),
    _lazy("batch.cli", "register_batch"),
)
