"""MPEG-4 subcommands: ``convert`` (tracks <-> .fap, phonemes -> track, tracks -> an avatar's
weights) and ``export`` (glTF: our speaker, or the user's avatar animated).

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
        "and phoneme timing files (.txt as Crystal TTVS writes them, .tsv 'start end phoneme') as input;\n"
        "a Live Link Face CSV take is a track too (through a calibrated --package). --to writes an\n"
        "avatar's weights instead (a package calibrated against a rig: talkinghead calibrate).",
        formatter_class=formatter,
    )
    parser.add_argument("input", type=Path, help="track, Live Link Face take, .fap stream or phoneme file")
    parser.add_argument("output", type=Path, help="track (.csv, .json) or .fap stream; with --to a .csv")
    parser.add_argument("--to", choices=("arkit", "oculus", "vrm"),
                        help="write the avatar weights of the package's calibration: arkit as Live Link Face's CSV\n"
                        "(52 weights, head yaw/pitch/roll from the head pose), oculus (15 visemes) or vrm\n"
                        "(aa ih ou ee oh) as time,<names> CSV; values in [0, 1]")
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
    if args.to is not None:
        from runtime.rigs.capture import write_weights

        if package is None:
            raise ConvertError(f"{args.output}: --to {args.to} writes a calibrated package's weights: give --package PKG")
        if suffix != ".csv":
            raise ConvertError(f"{args.output}: --to {args.to} writes CSV: expected a .csv output, found {suffix!r}")
        track = clamp_to_package(track, package)[0]
        names = write_weights(track, package, args.output, args.to, where=str(args.package))
        what = f"{track.n_samples} frames of {len(names)} {args.to} weights"
    elif suffix in TRACK_SUFFIXES:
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
        "Units are metres (glTF's). With --avatar THEIR.glb, write *their* avatar instead (every mesh,\n"
        "material and skin kept) with the track as an animation of its own morph targets by name and\n"
        "its head node turned by the head pose, through the package's calibration. --arkit adds the\n"
        "calibration's shapes (ARKit's 52 for an ARKit rig) to our speaker as morph targets.",
        formatter_class=formatter,
    )
    parser.add_argument("package", type=Path, help="conformation package (.cpkg)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output .glb")
    parser.add_argument("--track", type=Path, help="track to animate: .csv, .json, .fap, a phoneme file or a Live Link Face take")
    parser.add_argument("--avatar", type=Path, help="the user's avatar (.glb) to animate (needs --track and a calibrated package)")
    parser.add_argument("--arkit", action="store_true",
                        help="our speaker with the calibration's blend shapes as more morph targets, by name")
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
    if (args.avatar or args.arkit) and package.calibration is None:
        raise ConvertError(f"{args.package}: calibration: expected a package calibrated against a rig "
                           f"(talkinghead calibrate) for {'--avatar' if args.avatar else '--arkit'}, found none")
    if args.avatar is not None:
        from render.avatar import export_avatar

        if track is None:
            raise ConvertError(f"{args.output}: --avatar animates the user's avatar: give --track TRACK")
        meshes = export_avatar(package, track, args.avatar, args.output, where=str(args.package))
        print(f"wrote {args.output}: {args.avatar.name} with an animation of {', '.join(meshes)} "
              f"({track.n_samples} samples, {track.duration:.2f} s)")
        return 0
    if args.arkit:
        from render.avatar import speaker_with_shapes
        from render.gltf import glb_bytes
        from runtime.atomic import atomic_path

        data = speaker_with_shapes(package, glb_bytes(package, track=track))
        with atomic_path(args.output, suffix=".tmp") as tmp:
            Path(tmp).write_bytes(data)
    else:
        with frames_of(args.track):
            write_glb(package, args.output, track=track)
    extra = f", animation {track.duration:.2f} s" if track is not None else ""
    shapes = f" + {len(package.calibration.names)} {package.calibration.scheme}" if args.arkit else ""
    print(f"wrote {args.output}: {package.n_vertices} vertices, {package.n_parameters}{shapes} morph targets{extra}")
    return 0
