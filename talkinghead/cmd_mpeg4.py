"""MPEG-4 subcommands: ``convert`` (tracks <-> .fap, phonemes -> track) and ``export`` (glTF).

Tracks are read by :func:`talkinghead.inputs.read_any_track`, as ``play`` reads them. Heavy
imports happen inside the handlers (see :mod:`talkinghead.commands`).
"""

from __future__ import annotations

from pathlib import Path

from .inputs import ConvertError, frames_of, mpeg4_package, read_any_track  # noqa: F401  (mpeg4_package: public here too)
from .options import add_max_frames, add_strict, frame_rate


def register_convert(subparsers, formatter):
    parser = subparsers.add_parser(
        "convert",
        help="convert between parameter tracks (CSV, JSON) and MPEG-4 FAP streams (.fap)",
        description="Convert IN to OUT, formats by extension: .csv and .json parameter tracks, .fap\n"
        "MPEG-4 FAP streams (through --package: FAPs are feature-point displacements of that face),\n"
        "and phoneme timing files (.txt as Crystal TTVS writes them, .tsv 'start end phoneme') as input.",
        formatter_class=formatter,
    )
    parser.add_argument("input", type=Path, help="track, .fap stream or phoneme file")
    parser.add_argument("output", type=Path, help="track (.csv, .json) or .fap stream")
    parser.add_argument("--package", type=Path, help="conformation package (.cpkg); needed for .fap")
    parser.add_argument("--fps", type=frame_rate, default=25.0, help="frame rate of a .fap output or a phoneme track")
    parser.add_argument(
        "--fap-form", choices=("mpeg4", "greta"), default="mpeg4",
        help=".fap output: 68-flag masks (mpeg4, as Xface reads them) or Greta's 69-flag masks",
    )
    add_strict(parser)
    add_max_frames(parser)
    parser.set_defaults(run=run_convert)


def run_convert(args):
    from runtime.package import load_package
    from runtime.tracks import TRACK_SUFFIXES, clamp_to_package, write_track

    package = load_package(args.package) if args.package else None
    track = read_any_track(args.input, package=package, fps=args.fps, strict=args.strict, max_frames=args.max_frames)
    suffix = args.output.suffix.lower()
    if suffix in TRACK_SUFFIXES:
        write_track(track, args.output)
        what = f"{track.n_samples} samples, {track.duration:.2f} s"
    elif suffix == ".fap":
        from runtime.mpeg4.basis import track_to_faps, write_fap

        if package is None:
            raise ConvertError(f"{args.output}: a .fap stream is made through a package: give --package PKG")
        track = clamp_to_package(track, package)[0]        # read onto the package already
        with frames_of(args.input):
            stream = track_to_faps(track, mpeg4_package(package), fps=args.fps, max_frames=args.max_frames)
        write_fap(stream, args.output, form=args.fap_form)
        what = f"{stream.n_frames} frames at {stream.fps:g} fps, {int(stream.mask[0].sum())} FAPs"
    else:
        raise ConvertError(f"{args.output}: unsupported output {suffix!r}: expected .csv, .json or .fap")
    print(f"wrote {args.output}: {what}")
    return 0


def register_export(subparsers, formatter):
    parser = subparsers.add_parser(
        "export",
        help="export a package as glTF 2.0 (.glb) for avatar applications",
        description="Write the package as one binary glTF: mesh, UVs, base texture, one morph target per\n"
        "parameter (weight 1 = +1 SD) and, with --track, the track as a morph-weight animation.\n"
        "Units are metres (glTF's).",
        formatter_class=formatter,
    )
    parser.add_argument("package", type=Path, help="conformation package (.cpkg)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output .glb")
    parser.add_argument("--track", type=Path, help="track to animate: .csv, .json, .fap or a phoneme file")
    add_strict(parser)
    add_max_frames(parser)
    parser.set_defaults(run=run_export)


def run_export(args):
    from render.gltf import write_glb
    from runtime.package import load_package
    from runtime.tracks import clamp_to_package

    if args.output.suffix.lower() != ".glb":
        raise ConvertError(f"{args.output}: expected a .glb output (binary glTF)")
    package = load_package(args.package)
    track = read_any_track(args.track, package=package, strict=args.strict, max_frames=args.max_frames) \
        if args.track else None
    if track is not None:
        # An animation plays what the package can show: a glTF viewer would extrapolate 1e300.
        track = clamp_to_package(track, package)[0]        # read onto the package already
    with frames_of(args.track):
        write_glb(package, args.output, track=track)
    extra = f", animation {track.duration:.2f} s" if track is not None else ""
    print(f"wrote {args.output}: {package.n_vertices} vertices, {package.n_parameters} morph targets{extra}")
    return 0
