"""``talkinghead render``: one pose (``--param NAME=VALUE``, head-pose channels too) to an image."""

from __future__ import annotations

import math
from pathlib import Path

from . import options, playback
from .errors import UserError

__all__ = ["register_render"]


def register_render(subparsers, formatter):
    parser = subparsers.add_parser(
        "render",
        help="render one pose to an image",
        description="Render a package at one parameter vector, e.g.\n"
        "  talkinghead render speaker.cpkg --param jaw_open=2 --param lip_round=-1 -o frame.png\n"
        "Head-pose channels turn and move the head: --param head_yaw=20 (degrees; head_pitch, head_roll;\n"
        "head_x, head_y, head_z in mm). Eye channels move the eyes: --param blink=1 (0 open .. 1 closed),\n"
        "--param gaze_yaw=20, gaze_pitch (degrees; + toward the subject's left, + down).",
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
    from runtime.package import load_package
    from runtime.parameters import alpha_vector
    from runtime.pose import HEAD_CHANNELS, head_pose_centre, pose_matrix, split_eye_values, split_head_values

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
    values, head = split_head_values(values)
    values, eyes = split_eye_values(values)
    eyes = _eyes_on(package, eyes)
    alpha = alpha_vector(values, package.parameter_names, speaker=package.speaker, where="--param")
    alpha = _clamp_to_ranges(package, alpha)
    pose = None
    if head:
        pose = pose_matrix(*_clamp_head(alpha_vector(head, HEAD_CHANNELS, where="--param")),
                           centre=head_pose_centre(package))
    playback.render_still(package, alpha, args.output, view=options.view_of(args), head_pose=pose, eyes=eyes)
    if not args.quiet:
        print(f"wrote {args.output}: {args.size[0]}x{args.size[1]}, {args.camera} camera")


def _eyes_on(package, eyes):
    """The eye channels of ``--param`` this speaker follows, clamped to their ranges; the
    others are left out with one note (a speaker without eyes), as tracks do."""
    import warnings

    from runtime.parameters import ParameterWarning, ignored_note
    from runtime.pose import clamp_eyes, eye_channels

    followed = eye_channels(package)
    ignored = [name for name in eyes if name not in followed]
    if ignored:
        warnings.warn(ignored_note(ignored, package.speaker), ParameterWarning, stacklevel=2)
    eyes, moved = clamp_eyes({name: value for name, value in eyes.items() if name in followed})
    if moved:
        warnings.warn(f"clamped to the eye channels' range: {', '.join(moved)}", stacklevel=2)
    return eyes or None


def _clamp_to_ranges(package, alpha):
    """(P,) alpha clamped to the package's parameter ranges, with one warning naming what moved."""
    import warnings

    from runtime.tracks.timeline import clamp_values

    clamped, outside = clamp_values(alpha, [p.min for p in package.parameters], [p.max for p in package.parameters])
    moved = [f"{p.name}={a:g} to {c:g}" for p, a, c, out in zip(package.parameters, alpha, clamped, outside) if out]
    if moved:
        warnings.warn(f"clamped to the package's parameter range: {', '.join(moved)}", stacklevel=2)
    return clamped


def _clamp_head(pose):
    """(6,) head-pose values clamped to :data:`runtime.pose.HEAD_RANGES`, with one warning."""
    import warnings

    from runtime.pose import HEAD_CHANNELS, clamp_head_pose

    clamped, outside = clamp_head_pose(pose)
    moved = [f"{name}={a:g} to {c:g}" for name, a, c, out in zip(HEAD_CHANNELS, pose, clamped, outside) if out]
    if moved:
        warnings.warn(f"clamped to the head-pose range: {', '.join(moved)}", stacklevel=2)
    return clamped
