"""``talkinghead calibrate``: a package calibrated against an avatar rig's blend shapes.

Examples::

    talkinghead calibrate facecap.cpkg --avatar ../shared/data/facecap-rig/facecap-rig.glb \\
        --landmarks ../shared/data/facecap-rig/landmarks.json -o facecap-arkit.cpkg
    talkinghead calibrate facecap.cpkg --avatar rig.glb --landmarks rig-landmarks.json -o out.cpkg \\
        --performance weights.csv --markers session/markers.c3d
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from . import options

__all__ = ["calibrate_package", "register_calibrate", "run_calibrate"]


def register_calibrate(subparsers, formatter):
    parser = subparsers.add_parser(
        "calibrate",
        help="calibrate a package against an avatar rig's blend shapes (ARKit, visemes, any)",
        description="Place the rig's neutral head on the speaker (its landmarks, then the speaker's still\n"
        "fleshpoints), and store in the package the map between the speaker's parameters and the rig's\n"
        "blend shapes: for a frame's alpha the rig weights in [0, 1] that reproduce the speaker's\n"
        "displacement on the rig's face (bounded least squares over the rig's deltas), for a frame of\n"
        "rig weights the alpha that reproduces theirs. From the rig's geometry alone by default;\n"
        "--performance and --markers fit it from both sides of one performance instead.",
        formatter_class=formatter,
    )
    parser.add_argument("package", type=Path, help="conformation package (.cpkg) with fleshpoints")
    parser.add_argument("--avatar", type=Path, required=True, help="the rig (.glb) with morph targets")
    parser.add_argument("--landmarks", type=Path, required=True,
                        help="JSON {\"landmarks\": {name: vertex index of the rig's mesh}} (the package's landmark names)")
    parser.add_argument("--mesh", help="the rig's mesh to use (default: the one with the most morph targets)")
    parser.add_argument("--performance", type=Path, help="the rig weights of a performance (Live Link Face CSV)")
    parser.add_argument("--markers", type=Path, help="the same performance's markers (.c3d, .trc, .csv)")
    parser.add_argument("-o", "--output", type=options.package_output, required=True, help="package to write (.cpkg)")
    parser.set_defaults(run=run_calibrate)


def calibrate_package(package, avatar, landmarks, *, mesh=None, performance=None, markers=None):
    """The package with its calibration against the rig at ``avatar`` (see the command's help)."""
    from conformation.calibration import geometric_calibration, load_rig, load_rig_landmarks

    rig = load_rig(avatar, mesh=mesh)
    marks = load_rig_landmarks(landmarks, len(rig.vertices))
    calibration = geometric_calibration(package, rig, marks, where=str(landmarks),
                                        rig_info={"file": Path(avatar).name, "mesh": rig.name,
                                                  "vertices": int(len(rig.vertices))})
    if performance is not None:
        from conformation.calibration.performance import performance_calibration
        from conformation.speaker.mocap import read_mocap
        from conformation.speaker.tracking import track_mocap
        from runtime.rigs.livelink import read_livelink_csv

        track, _ = track_mocap(package, read_mocap(markers), warn=False)
        calibration = performance_calibration(calibration, track.values[:, :package.n_parameters],
                                              read_livelink_csv(performance), where=str(performance))
    return replace(package, calibration=calibration)


def run_calibrate(args):
    from runtime.package import load_package, save_package

    from .errors import UserError

    if (args.performance is None) != (args.markers is None):
        raise UserError("--performance and --markers go together (both sides of one performance)")
    package = calibrate_package(load_package(args.package), args.avatar, args.landmarks, mesh=args.mesh,
                                performance=args.performance, markers=args.markers)
    save_package(package, args.output)
    c = package.calibration
    print(f"wrote {args.output}: {c.method} calibration against {c.rig.get('file')} mesh {c.rig.get('mesh')!r} "
          f"({c.scheme}, {len(c.names)} shapes); fit residual {c.residual_mm:.2f} mm")

