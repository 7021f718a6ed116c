"""Playing subcommands: ``demo`` (the example speaker says a sentence), ``play`` (a track, a ``.fap``
stream or phoneme timings to video) and ``stream`` (parameter lines from stdin, live).

The tracks ``play`` reads come from :mod:`talkinghead.inputs` already on the package, so
:func:`talkinghead.playback.play` plays them as they are. Heavy imports happen inside the
handlers (see :mod:`talkinghead.commands`).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from . import options, playback
from .errors import UserError

__all__ = ["register_demo", "register_play", "register_stream"]


#: What ``demo`` says unless ``--text`` says otherwise (about 4 s at eSpeak NG's 175 wpm).
DEMO_TEXT = "Hello! I am a talking head. Bob's mother fed me a warm bowl of soup."


def register_demo(subparsers, formatter):
    parser = subparsers.add_parser(
        "demo",
        help="write demo.mp4: the example speaker saying a sentence, with its voice",
        description="Make the example speaker (the Face Cap performance on the scanned Lee Perry-Smith head,\n"
        "shipped with talkinghead) say a sentence with eSpeak NG, as `say` does: an MP4 with the speech\n"
        "as its audio, framed on the face. Needs no data files and no GPU.",
        formatter_class=formatter,
    )
    parser.add_argument("-o", "--output", type=Path, default=Path("demo.mp4"), help="output video (.mp4)")
    parser.add_argument("--speaker", default="example", metavar="PKG",
                        help="conformation package (.cpkg) to speak with; 'example' is the shipped speaker")
    parser.add_argument("--text", default=DEMO_TEXT, help="what to say")
    parser.add_argument("--voice", default="en-us", help="eSpeak NG voice (en-us, en-gb, de, fr, ...)")
    parser.add_argument("--fps", type=options.frame_rate, default=25.0, help="frames per second")
    options.add_view_options(parser, view="head")
    options.add_quiet(parser)
    parser.set_defaults(run=run_demo)


def run_demo(args):
    import tempfile

    from runtime.package import load_package
    from speech.audio import write_wav
    from speech.espeak import synthesise

    from .inputs import mouth_package, phones_track, playable_on

    if args.output.suffix.lower() not in (".mp4", ".m4v", ".mov"):
        raise UserError(f"{args.output}: expected a video (.mp4), found {args.output.suffix or 'no suffix'!r}")
    started = time.perf_counter()
    # say's path: eSpeak NG's phone timings, the coarticulated track with the lip contacts, the
    # speech as the video's audio.
    package = load_package(args.speaker)
    synthesis = synthesise(args.text, voice=args.voice)
    track_package = mouth_package(package, where=args.speaker, report=(lambda _: None) if args.quiet else print)
    track = phones_track(synthesis.phones, package, track_package, args.fps)
    with tempfile.TemporaryDirectory(prefix="talkinghead-demo-") as tmp:
        wav = Path(tmp) / "speech.wav"
        write_wav(wav, synthesis.samples, synthesis.sample_rate)
        result = playback.play(package, playable_on(track, package), args.output, fps=args.fps,
                               view=options.view_of(args), audio=wav,
                               duration=synthesis.duration, quiet=args.quiet)
    if not args.quiet:
        spoken = sum(1 for p in synthesis.phones if p.phone != "sil")
        print(f"speaker {package.speaker!r} ({args.speaker}) said {args.text!r}: {spoken} phones, eSpeak NG "
              f"{args.voice} ({time.perf_counter() - started:.1f} s)")
        print(f"wrote {result.output}: {result.frames} frames, {result.duration:.2f} s at {result.fps:g} fps, "
              f"{args.size[0]}x{args.size[1]}, {args.view} view, with the speech as audio")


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
    options.add_max_frames(parser)
    options.add_strict(parser)
    options.add_view_options(parser)
    options.add_quiet(parser)
    parser.set_defaults(run=run_play)


def run_play(args):
    from runtime.package import load_package

    from .inputs import frames_of, read_play_input

    if (args.track is None) == (args.phonemes is None):
        raise UserError("give either a TRACK or --phonemes FILE")
    package = load_package(args.package)
    track, duration = read_play_input(
        args.track or args.phonemes, package=package, fps=args.fps, phonemes=args.phonemes is not None, audio=args.audio,
        strict=args.strict, max_frames=args.max_frames,
    )
    with frames_of(args.track or args.phonemes):
        result = playback.play(
            package, track, args.output, fps=args.fps, view=options.view_of(args), audio=args.audio,
            interpolation=args.interpolation, duration=duration, quiet=args.quiet, max_frames=args.max_frames,
        )
    _report(result, args.quiet)


def _report(result, quiet):
    if not quiet:
        print(f"wrote {result.output}: {result.frames} frames, {result.duration:.2f} s at {result.fps:g} fps"
              f" ({result.seconds:.1f} s, {result.frames / max(result.seconds, 1e-9):.0f} frames/s)")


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
    options.add_max_frames(parser)
    options.add_strict(parser)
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
