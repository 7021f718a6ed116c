"""``talkinghead match``: deform a source mesh onto a target mesh or point set.

Example::

    talkinghead match generic.ply speaker.ply --landmarks generic.json speaker.json \\
        --symmetric -o matched.ply --report report.json --histogram h.png --distance-map d.png
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["register_match", "run"]


def register_match(subparsers, formatter):
    """Register the ``match`` subcommand on an argparse ``subparsers`` object."""
    p = subparsers.add_parser(
        "match",
        help="match (deform) a source mesh onto a target mesh or point set",
        description="Rigid [+ similarity/affine] + hierarchical trilinear-lattice matching of SOURCE onto\n"
                    "TARGET (meshes through trimesh: OBJ, PLY, STL, GLB; a file without faces is a point\n"
                    "set). Writes the matched source mesh and a JSON report of distances both ways,\n"
                    "per-landmark errors and per-stage iterations and times.",
        formatter_class=formatter)
    p.add_argument("source", metavar="SOURCE", help="source mesh file")
    p.add_argument("target", metavar="TARGET", help="target mesh or point-set file")
    p.add_argument("--landmarks", nargs=2, metavar=("SRC.json", "TGT.json"),
                   help='landmark files: {"landmarks": {"name": vertex index}} or '
                        '{"name": [x, y, z]}; pairs are the names in both')
    p.add_argument("--symmetric", action="store_true",
                   help="add the target-to-matched-source term (covers the target better and "
                        "lowers the error further, at 2-19x the time)")
    p.add_argument("--rw", type=float, default=10.0,
                   help="weight of the landmark term against the surface term in the global "
                        "stages (default 10; the lattice levels use 3, less below 200 source "
                        "points per pair, then 0.3)")
    p.add_argument("--linear", choices=("rigid", "similarity", "affine"), default="rigid",
                   help="global stage(s): rigid, or rigid then similarity / affine")
    p.add_argument("--levels", type=int, default=3,
                   help="full lattice levels (default 3); normal-only levels follow while the "
                        "source is sparser than the target's detail and the fit is above the "
                        "target's noise")
    p.add_argument("--distance", choices=("exact", "field"), default="exact",
                   help="closest points: exact (default) or a precomputed distance field")
    p.add_argument("--units-scale", type=float, default=1.0, metavar="MM_PER_UNIT",
                   help="millimetres per input unit, for the report's mm figures and the "
                        "distance-map bands (default 1: inputs are in mm)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.ply",
                   help="matched source mesh (format from the extension)")
    p.add_argument("--report", required=True, metavar="report.json", help="JSON report")
    p.add_argument("--histogram", metavar="h.png", help="histogram of distances (PNG)")
    p.add_argument("--distance-map", metavar="d.png",
                   help="matched mesh coloured red <1 mm, orange <2 mm, yellow <5 mm (PNG)")
    p.set_defaults(run=run, side_outputs=("report", "histogram", "distance_map"))
    return p


def _mm(report_dict, scale):
    out = json.loads(json.dumps(report_dict))
    for key in ("source_to_target", "target_to_source"):
        for stat in ("mean", "max"):
            out[key][stat + "_mm"] = out[key][stat] * scale
    lm = out["landmarks"]
    lm["errors_mm"] = {k: v * scale for k, v in lm["errors"].items()}
    return out


def run(args):
    """Run ``match`` from parsed arguments; returns the exit code (0 ok, 2 bad input)."""
    import numpy as np

    from conformation.matching.matcher import match
    from conformation.matching.report import write_distance_map, write_histogram
    from conformation.meshio import atomic_write, load_geometry, load_landmarks, save_mesh

    try:
        if not (args.units_scale > 0 and np.isfinite(args.units_scale)):
            raise ValueError(f"--units-scale: expected a positive number, found "
                             f"{args.units_scale}")
        src_v, src_f = load_geometry(args.source)
        if src_f is None:
            raise ValueError(f"{args.source}: the source must be a mesh with faces")
        tgt_v, tgt_f = load_geometry(args.target)
        src_lm = tgt_lm = None
        if args.landmarks:
            src_lm = load_landmarks(args.landmarks[0])
            tgt_lm = load_landmarks(args.landmarks[1])
            if not set(src_lm) & set(tgt_lm):
                raise ValueError(f"{args.landmarks[0]}, {args.landmarks[1]}: no landmark "
                                 f"name in common")
        result = match((src_v, src_f), (tgt_v, tgt_f), source_landmarks=src_lm,
                       target_landmarks=tgt_lm, symmetric=args.symmetric, rw=args.rw,
                       linear=None if args.linear == "rigid" else args.linear,
                       levels=args.levels, distance=args.distance)
    except ValueError as exc:
        print(f"talkinghead match: error: {exc}", file=sys.stderr)
        return 2
    rep = result.report
    doc = _mm(rep.to_dict(), args.units_scale)
    doc.update({"source": str(args.source), "target": str(args.target),
                "units_scale_mm_per_unit": args.units_scale,
                "transform_matrix": result.transform.matrix.tolist(),
                "settings": {"symmetric": args.symmetric, "rw": args.rw, "linear": args.linear,
                             "levels": args.levels, "distance": args.distance}})
    save_mesh(args.output, result.vertices, result.faces)
    text = json.dumps(doc, indent=1)
    atomic_write(args.report, lambda tmp: Path(tmp).write_text(text))
    dist_mm = rep.source_distances * args.units_scale
    if args.histogram:
        write_histogram(args.histogram, dist_mm[rep.source_used])
    if args.distance_map:
        shown = np.where(rep.source_used, dist_mm, np.nan)
        write_distance_map(args.distance_map, result.vertices, result.faces, shown)
    print(f"matched {len(src_v)} vertices: source->target mean "
          f"{doc['source_to_target']['mean_mm']:.3f} mm, max "
          f"{doc['source_to_target']['max_mm']:.3f} mm; target->source mean "
          f"{doc['target_to_source']['mean_mm']:.3f} mm, max "
          f"{doc['target_to_source']['max_mm']:.3f} mm; {doc['seconds']:.1f} s")
    written = [args.output, args.report] + [p for p in (args.histogram, args.distance_map) if p]
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
