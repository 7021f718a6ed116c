"""``talkinghead build``, ``talkinghead track`` and the phantom session writer.

Examples::

    talkinghead phantom --session sess --seed 3
    talkinghead build sess -o speaker.cpkg --report report.html --texture-model convex
    talkinghead build ../shared/data/facecap-session -o facecap.cpkg \\
        --generic ../shared/data/leeperrysmith/LeePerrySmith.glb \\
        --landmarks ../shared/data/leeperrysmith/landmarks.json \\
        --texture ../shared/data/leeperrysmith/Map-COL.jpg --flip-texture-v --report facecap.html
    talkinghead track speaker.cpkg sess/markers.c3d -o track.csv
"""

from __future__ import annotations

from pathlib import Path

from . import options
from .errors import UserError
from .outputs import file_arguments, outputs_together, refuse_clashes

__all__ = ["register_build", "register_track", "run_build", "run_track", "write_phantom_session"]


def register_build(subparsers, formatter):
    parser = subparsers.add_parser(
        "build",
        help="build a conformation package from a motion-capture session",
        description="Guided PCA of the session's fleshpoints (six articulation parameters), the generic\n"
        "mesh matched to the neutral frame and to every frame, then M and A by regression.\n"
        "SESSION is a folder with session.toml, or a folder with one .c3d/.trc/.csv and groups.json\n"
        "(then --generic and --landmarks are required).",
        formatter_class=formatter,
    )
    parser.add_argument("session", type=Path, help="session folder")
    parser.add_argument("-o", "--output", type=options.package_output, required=True, help="package to write (.cpkg)")
    parser.add_argument("--generic", type=Path, help="generic mesh (.npz, .glb, .obj, .ply ...)")
    parser.add_argument("--landmarks", type=Path, help="landmark JSON of the generic mesh")
    parser.add_argument("--texture", type=Path, help="colour image for the generic mesh's UVs (if not embedded)")
    parser.add_argument("--flip-texture-v", action="store_true",
                        help="the texture (given or embedded) is laid out with v flipped against the mesh\n"
                        "format's own convention (as the three.js Lee Perry-Smith head's maps are): flip\n"
                        "it. Default: the format's convention. The --report pictures show which is right")
    parser.add_argument("--report", type=Path, help="write an HTML report here")
    parser.add_argument("--levels", type=_levels, default=0,
                        help="lattice levels of a matching stage before the neutral fit (default 0: none, the\n"
                        "landmark similarity only; levels follow the coarse fleshpoint surface, and its\n"
                        "creases with it)")
    parser.add_argument("--max-gap", type=int, help="longest gap (frames) to interpolate")
    parser.add_argument("--texture-model", choices=("linear", "convex", "none"),
                        help="texture model fitted to the session's photos ([photos] in session.toml):\n"
                        "linear (T0 + sum alpha_k T_k, 7 float16 textures), convex (3 key textures:\n"
                        "[u], [S], [i] by frame label, else by the lip extremes) or none (the generic\n"
                        "mesh's own texture, static). Default: linear when the photo frames span the\n"
                        "six parameters (7 or more frames), else convex; without photos the generic's\n"
                        "texture is used whatever the choice")
    parser.add_argument("--texture-size", type=int,
                        help="texels (square) of the package's textures: the fitted ones, or the generic's own\n"
                        "texture resampled (default: the generic texture's size, else 1024)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run_build, side_outputs=("report",))


#: The most lattice levels ``build --levels`` takes: level l has 4 * 2**l cells along the head's
#: longest side, so level 6 (256 cells, under 1 mm on a head) is already far finer than the
#: fleshpoints a session has (centimetres apart); at 20 the cell indices no longer fit 64 bits.
MAX_BUILD_LEVELS = 6


def _levels(text):
    """``--levels``: lattice levels 0 to :data:`MAX_BUILD_LEVELS`, refused before any work."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not 0 <= value <= MAX_BUILD_LEVELS:
        raise argparse.ArgumentTypeError(f"expected lattice levels 0 to {MAX_BUILD_LEVELS}, found {text!r}")
    return value


def run_build(args):
    from conformation.speaker.generic import load_generic
    from conformation.speaker.pipeline import build_session
    from conformation.speaker.report import write_report
    from conformation.speaker.sessions import load_session
    from conformation.speaker.settings import BuildSettings
    from runtime.package import save_package

    _refuse_outputs_over_session(args, args.session)
    session = load_session(args.session, generic=args.generic, landmarks=args.landmarks, max_gap=args.max_gap)
    _refuse_outputs_over_session(args, args.session, session)
    if session.generic_mesh is None or session.generic_landmarks is None:
        raise UserError(f"{args.session}: no generic mesh: give --generic MESH --landmarks JSON")
    generic = load_generic(session.generic_mesh, session.generic_landmarks, texture=args.texture,
                           flip_texture_v=args.flip_texture_v)
    if args.texture_size is not None and not 16 <= args.texture_size <= 8192:
        raise UserError(f"--texture-size: expected 16 to 8192 texels, found {args.texture_size}")
    settings = BuildSettings(levels=args.levels, texture_model=args.texture_model, texture_size=args.texture_size)
    with outputs_together() as stage:
        # Reserved before the build, so a folder that cannot take an output fails in a second,
        # and committed together after it: a failed report leaves no package either.
        package_tmp = stage.reserve(args.output)
        report_tmp = stage.reserve(args.report) if args.report else None
        result = build_session(session, generic, settings=settings, quiet=args.quiet)
        save_package(result.package, package_tmp)
        if report_tmp is not None:
            write_report(result, report_tmp)
    s = result.summary
    look = s["appearance"]
    fit = f", fit PSNR mean {look['fit_psnr_db']['mean']:.1f} dB" if "fit_psnr_db" in look else ""
    print(f"wrote {args.output}: {', '.join(result.model.names)}; variance explained "
          f"{100 * result.model.explained:.1f} %; fleshpoint reconstruction mean "
          f"{s['fleshpoint_reconstruction_mm']['mean']:.2f} mm; textures: {look['model']} "
          f"({look['textures']}{fit}); {s['total_s']:.1f} s")


def _refuse_outputs_over_session(args, folder, session=None):
    """The session's files are inputs too (its capture, session.toml, and the generic mesh and
    landmarks it names, perhaps outside the folder): no output of ``build`` may be one of them."""
    if session is None:
        inputs = [path for path in Path(folder).rglob("*") if path.is_file()]
    else:
        inputs = [path for path in (session.generic_mesh, session.generic_landmarks) if path is not None]
    outputs = {name: Path(value) for name, value in (("output", args.output), ("report", args.report)) if value}
    for path in inputs:
        refuse_clashes(outputs, {"session": path}, getattr(args, "option_names", None))


def register_track(subparsers, formatter):
    parser = subparsers.add_parser(
        "track",
        help="estimate articulation parameters per frame from motion capture",
        description="Fit M + A alpha to each frame's markers (labelled as the package's fleshpoints,\n"
        "head motion removed with its skull markers) and write the track (CSV or JSON).",
        formatter_class=formatter,
    )
    parser.add_argument("package", type=Path, help="conformation package with fleshpoints (.cpkg)")
    parser.add_argument("mocap", type=Path, help="motion capture (.c3d, .trc, .csv)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="track to write (.csv or .json)")
    parser.add_argument("--no-head-pose", action="store_true",
                        help="leave out the head motion (head_pitch/yaw/roll in degrees, head_x/y/z in mm) that the\n"
                        "skull markers' rigid fit removes; by default the track carries it, so a replay moves the head")
    parser.add_argument("--fit-report", type=Path,
                        help="per-frame fit (CSV: frame, time, fit RMS in mm, flags) to write; default\n"
                        "beside the track, OUTPUT with .fit.csv for its suffix")
    parser.add_argument("--method", choices=("fit", "guided"), default="fit",
                        help="fit: regularised least squares of M + A alpha at the fleshpoints (weighted by\n"
                        "the model's residual, Gaussian prior in SD units); guided: the build's guided-PCA\n"
                        "steps (the training frames get their training alpha back)")
    parser.set_defaults(run=run_track, side_outputs=("fit_report",))


def run_track(args):
    from conformation.speaker.mocap import read_mocap
    from conformation.speaker.tracking import track_mocap
    from runtime.package import load_package
    from runtime.tracks import write_track

    from runtime.tracks import TRACK_SUFFIXES

    if args.output.suffix.lower() not in TRACK_SUFFIXES:
        raise UserError(f"{args.output}: expected a track output ({', '.join(TRACK_SUFFIXES)}), "
                        f"found {args.output.suffix or 'no extension'!r}")
    fit_path = args.fit_report or args.output.with_suffix(".fit.csv")
    if args.fit_report is None:          # the default name, derived here, is checked as one given would be
        refuse_clashes({"output": args.output, "fit_report": fit_path}, file_arguments(args)[1],
                       getattr(args, "option_names", None))
    package = load_package(args.package)
    with outputs_together() as stage:
        track_tmp, fit_tmp = stage.reserve(args.output), stage.reserve(fit_path)
        track, info = track_mocap(package, read_mocap(args.mocap), method=args.method,
                                  head_pose=not args.no_head_pose)
        write_track(track, track_tmp)
        _write_fit_report(fit_tmp, track, info)
    flagged = len(set(info["unexplained_frames"]) | set(info["outside_range_frames"]))
    print(f"wrote {args.output}: {info['frames']} frames from {info['points']} points; fit RMS "
          f"{info['fit_rms_mm']:.2f} mm ({flagged} frames flagged); per-frame fit in {fit_path}")


def _write_fit_report(path, track, info):
    """Per-frame fit CSV: frame, time, fit RMS (mm), unexplained and outside-range flags (0/1)."""
    from runtime.atomic import atomic_path

    unexplained, outside = set(info["unexplained_frames"]), set(info["outside_range_frames"])
    lines = ["frame,time,fit_rms_mm,unexplained,outside_range"]
    for f, (t, rms) in enumerate(zip(track.times.tolist(), info["frame_fit_rms_mm"].tolist())):
        lines.append(f"{f},{t!r},{rms:.4f},{int(f in unexplained)},{int(f in outside)}")
    with atomic_path(Path(path)) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_phantom_session(folder, seed=0, *, n_frames=120):
    """``talkinghead phantom --session DIR --seed N``: write a phantom session; returns a summary line."""
    from conformation.phantom.session import write_phantom_session as write
    from runtime.atomic import atomic_folder

    # Written beside its place and renamed at the end: an interrupted run leaves no half session.
    with atomic_folder(folder, marker="session.toml") as tmp:
        info = write(tmp, seed, n_frames=n_frames)
    photos = (f"; photos of {len(info['photo_frames'])} frames from {len(info['photos'].cameras)} cameras "
              f"(held-out photos in {Path(folder) / 'photos_held_out'})") if "photos" in info else ""
    return (f"wrote session {folder}: {len(info['beads'].labels)} points, {n_frames} frames, "
            f"{len(info['frame_labels'])} labelled{photos}; ground truth in {Path(folder) / 'truth.npz'}")
