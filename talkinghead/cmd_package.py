"""Package subcommands: ``info`` (a readable summary) and ``phantom`` (a synthetic speaker, its
motion-capture session or its skull subjects, with known ground truth)."""

from __future__ import annotations

from pathlib import Path

from . import options, playback
from .errors import UserError

__all__ = ["register_info", "register_phantom"]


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
