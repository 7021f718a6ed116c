"""``talkinghead adapt``: a speaker's articulation carried onto a new head mesh.

Example::

    talkinghead adapt facecap.cpkg ../shared/data/facecap-rig/facecap-rig.glb --mesh head \\
        --landmarks ../shared/data/facecap-rig/landmarks.json -o rig.cpkg --report rig.html
"""

from __future__ import annotations

from pathlib import Path

from . import options

__all__ = ["register_adapt", "run_adapt"]


def register_adapt(subparsers, formatter):
    parser = subparsers.add_parser(
        "adapt",
        help="carry a speaker's articulation onto a new head mesh (no motion capture)",
        description="The new package's face is HEAD's mesh (its vertices in order, faces, UVs, texture;\n"
        "units from the file: glTF metres, OBJ/PLY mm unless --units; stored in mm). The speaker's\n"
        "neutral face is registered onto it from the landmarks both name, each articulation column\n"
        "is read at the head's places, turned into its frame and scaled by its mouth width and\n"
        "mouth-nose separation; teeth, tongue and mouth cavity are fitted to the new mouth, the\n"
        "file's other meshes (eyes, teeth) kept as organs. One track plays on both packages.",
        formatter_class=formatter,
    )
    parser.add_argument("speaker", type=Path, help="speaker package (.cpkg)")
    parser.add_argument("head", type=Path, help="head mesh (.glb, .gltf, .obj, .ply)")
    parser.add_argument("--landmarks", type=Path, required=True,
                        help="landmark JSON of the head: {\"landmarks\": {name: vertex index}} or {name: [x, y, z]}\n"
                        "(the speaker's names, e.g. those of ../shared/data/leeperrysmith/landmarks.json)")
    parser.add_argument("--mesh", help="the head's mesh in a file of several (default: the one with most vertices)")
    parser.add_argument("--units", choices=("mm", "cm", "m"), help="the file's unit (default: m for glTF, mm otherwise)")
    parser.add_argument("--texture", type=Path, help="colour image for the head's UVs (default: the glTF material's)")
    parser.add_argument("--flip-texture-v", action="store_true",
                        help="the texture is laid out with v flipped against the mesh format's convention: flip it")
    parser.add_argument("--report", type=Path, help="write an HTML report here (before and after, +-2 SD)")
    parser.add_argument("-o", "--output", type=options.package_output, required=True, help="package to write (.cpkg)")
    parser.set_defaults(run=run_adapt)


def run_adapt(args):
    from conformation.adapt.build import adapt_package
    from conformation.adapt.head import load_head
    from conformation.adapt.report import write_report
    from runtime.package import load_package, save_package

    speaker = load_package(args.speaker)
    head = load_head(args.head, args.landmarks, mesh=args.mesh, texture=args.texture,
                     flip_texture_v=args.flip_texture_v, units=args.units)
    adapted = adapt_package(speaker, head, speaker_path=args.speaker, where=str(args.head))
    save_package(adapted.package, args.output)
    if args.report:
        write_report(adapted, head, args.report)
    t = adapted.summary["transfer"]
    print(f"wrote {args.output}: {adapted.package.n_vertices} vertices of {head.source['mesh']}, "
          f"{', '.join(adapted.package.parameter_names)}; head to the speaker's face mean "
          f"{t['places_on_speaker_mm']['mean']:.2f} mm; motion scaled x{t['anatomy_scale']['lateral']:.2f} "
          f"lateral, x{t['anatomy_scale']['vertical']:.2f} vertical; organs: "
          f"{', '.join(o.name for o in adapted.package.organs) or 'none'}; {adapted.summary['total_s']:.1f} s")
