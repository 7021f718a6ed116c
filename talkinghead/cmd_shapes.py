"""``talkinghead ct`` and ``talkinghead shapes {build,fit,normalise}``, and the
phantom skull set behind ``talkinghead phantom --skulls DIR``.

Examples::

    talkinghead ct ../shared/data/ct-headsq/headsq/quarter.nhdr --axes LPI -o bone.ply
    talkinghead ct S01/ct.nrrd -o S01/bone.ply --skull S01/skull.ply --mandible S01/jaw.ply
    talkinghead shapes normalise generic/skull.ply S01/skull.ply --fov S01/ct.nrrd -o S01/n.ply
    talkinghead shapes build S*/n.ply -o skull-model.npz --figures figs --report model.json
    talkinghead shapes fit skull-model.npz S13/n.ply
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from runtime.errors import InputError

__all__ = ["ShapesCommandError", "register_ct", "register_shapes", "run_ct", "run_build",
           "run_fit", "run_normalise", "write_phantom_skulls"]


class ShapesCommandError(InputError):
    """A bad argument or input file of ``ct`` / ``shapes``: one line, exit status 2."""


def _plane(values, option):
    import numpy as np

    v = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(v)) or np.linalg.norm(v[3:]) == 0:
        raise ShapesCommandError(f"{option}: expected PX PY PZ NX NY NZ with a non-zero normal, "
                                 f"found {list(values)}")
    return v[:3], v[3:] / np.linalg.norm(v[3:])


def _load(path, what):
    from conformation.meshio import load_geometry

    try:
        v, f = load_geometry(path)
    except ValueError as exc:
        raise ShapesCommandError(str(exc)) from None
    if f is None:
        raise ShapesCommandError(f"{path}: {what} must be a mesh with faces")
    return v, f


def _save(path, v, f):
    from conformation.meshio import save_mesh

    try:
        save_mesh(path, v, f)
    except ValueError as exc:
        raise ShapesCommandError(str(exc)) from None


# ----------------------------------------------------------------------------- ct


def register_ct(subparsers, formatter):
    """Add the ``ct`` subcommand."""
    p = subparsers.add_parser(
        "ct", help="extract the bone surface of a CT volume (marching cubes)",
        description="Read a CT volume (a DICOM folder, .nrrd/.nhdr - including slice stacks such "
                    "as headsq's quarter.nhdr - or .mhd/.mha), extract the bone isosurface by "
                    "marching cubes, keep the main connected components and write it in "
                    "millimetres: in the head frame (x left, y up, z front) when the volume's "
                    "orientation is known (DICOM, MetaImage, NRRD with an anatomical space) or "
                    "given by --axes, else in the volume's own space. Optionally separate the "
                    "mandible (connected components, or --cut-plane).",
        formatter_class=formatter)
    p.add_argument("volume", type=Path, metavar="VOLUME", help="DICOM folder or volume file")
    p.add_argument("--iso", type=float, help="bone level in the volume's units; None: the "
                   "upper three-class Otsu threshold (CT in HU: bone is about 300-500)")
    p.add_argument("--axes", metavar="CODE", help="anatomical direction in which each index "
                   "axis i, j, k grows, e.g. LPI for headsq (L/R, A/P, S/I)")
    p.add_argument("--keep", type=int, metavar="N", help="keep the N largest components; "
                   "None: those with at least 2%% of the largest one's faces")
    p.add_argument("--decimate", type=int, metavar="V", help="simplify to about V vertices")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="surface.ply",
                   help="bone surface (format from the extension: .ply, .obj, .stl, ...)")
    p.add_argument("--skull", type=Path, metavar="skull.ply",
                   help="also write the skull without the mandible")
    p.add_argument("--mandible", type=Path, metavar="mandible.ply",
                   help="also write the mandible alone")
    p.add_argument("--cut-plane", type=float, nargs=6, metavar=("PX", "PY", "PZ", "NX", "NY", "NZ"),
                   help="separate the mandible by this plane (a point and a normal toward the "
                        "mandible, output frame, mm) instead of by connected components")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(run=run_ct)
    return p


def run_ct(args):
    """Handler of ``ct``; returns the exit status."""
    from conformation.bones.ct import isosurface, read_volume, split_mandible
    from conformation.bones.normalise import decimate

    if args.keep is not None and args.keep < 1:
        raise ShapesCommandError(f"--keep: expected a positive count, found {args.keep}")
    if args.decimate is not None and args.decimate < 100:
        raise ShapesCommandError(f"--decimate: expected at least 100 vertices, found "
                                 f"{args.decimate}")
    volume = read_volume(args.volume, quiet=args.quiet)
    surf = isosurface(volume, iso=args.iso, axes=args.axes, keep=args.keep, quiet=args.quiet)
    v, f = surf.vertices, surf.faces
    if args.decimate:
        v, f = decimate(v, f, args.decimate)
    bones = None
    if args.skull or args.mandible:
        # Split before writing anything, so a failed split leaves no output behind.
        plane = _plane(args.cut_plane, "--cut-plane") if args.cut_plane else None
        bones = split_mandible(v, f, plane=plane)
    _save(args.output, v, f)
    if not args.quiet:
        print(f"{volume.source}: {'x'.join(map(str, volume.shape))} voxels of "
              f"{' x '.join(f'{s:g}' for s in volume.spacing)} mm; iso {surf.iso:g}; "
              f"{len(surf.components)} component(s) kept")
        print(f"wrote {args.output}: {len(v)} vertices, {len(f)} faces, {surf.frame} frame, mm")
        if surf.frame == "volume":
            print("note: the volume's anatomical orientation is unknown; give --axes for the "
                  "head frame", file=sys.stderr)
    if bones is not None:
        for path, (a, b), what in ((args.skull, bones[0], "skull"),
                                   (args.mandible, bones[1], "mandible")):
            if path:
                _save(path, a, b)
                if not args.quiet:
                    print(f"wrote {path}: {what}, {len(a)} vertices")
    return 0


# ----------------------------------------------------------------------------- shapes


def register_shapes(subparsers, formatter):
    """Add ``shapes`` with its ``build``, ``fit`` and ``normalise`` subcommands."""
    p = subparsers.add_parser(
        "shapes", help="bone shape models: normalise, build (Procrustes + PCA), fit",
        description="Shape models of bones from meshes in correspondence (normalised meshes: "
                    "the generic matched onto each subject).", formatter_class=formatter)
    sub = p.add_subparsers(dest="shapes_command", metavar="ACTION", required=True)

    b = sub.add_parser(
        "build", help="generalised Procrustes + PCA of meshes in correspondence",
        description="Build a PCA shape model from SUBJECTS (meshes with one topology). Prints "
                    "the cumulative variance per mode (Table 2) and the modes for 95 %.",
        formatter_class=formatter)
    b.add_argument("subjects", nargs="+", type=Path, metavar="SUBJECT", help="mesh files")
    b.add_argument("-o", "--output", type=Path, required=True, metavar="model.npz")
    b.add_argument("--no-procrustes", action="store_true",
                   help="PCA of the meshes as given (no similarity alignment)")
    b.add_argument("--heldout", nargs="+", type=Path, default=[], metavar="MESH",
                   help="held-out meshes: their mode values (Table 3) and reconstruction error")
    b.add_argument("--report", type=Path, metavar="report.json", help="tables and curves as JSON")
    b.add_argument("--figures", type=Path, metavar="DIR", help="write modes.png (-3/+3 SD), "
                   "variance.png and errors.png (Figure 10) here")
    b.add_argument("-q", "--quiet", action="store_true")
    b.set_defaults(run=run_build, side_outputs=("report", "figures"))

    f = sub.add_parser(
        "fit", help="mode values (SD units) and reconstruction error of a mesh",
        description="Fit MODEL to MESH (same topology): mode values in SD units, and the mean "
                    "and max reconstruction error in mm.", formatter_class=formatter)
    f.add_argument("model", type=Path, metavar="MODEL", help="model .npz from shapes build")
    f.add_argument("mesh", type=Path, metavar="MESH")
    f.add_argument("--modes", type=int, help="modes to use (default: those for 95 %%)")
    f.add_argument("--json", action="store_true", help="print JSON instead of text")
    f.set_defaults(run=run_fit)

    n = sub.add_parser(
        "normalise", help="match a generic bone onto a subject's surface",
        description="Match GENERIC onto TARGET with symmetric matching (rigid, similarity, "
                    "lattice levels). For a partial scan (--fov VOLUME or --cut-plane) the "
                    "method's two stages: the generic cut by the field of view onto the "
                    "surface, then the whole generic onto its matched part.",
        formatter_class=formatter)
    n.add_argument("generic", type=Path, metavar="GENERIC")
    n.add_argument("target", type=Path, metavar="TARGET")
    n.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.ply")
    n.add_argument("--fov", type=Path, metavar="VOLUME",
                   help="the CT the target came from: its field-of-view planes that cut the "
                        "target make this a partial scan")
    n.add_argument("--axes", metavar="CODE", help="as for ct --axes, with --fov")
    n.add_argument("--cut-plane", type=float, nargs=6, action="append", default=[],
                   metavar=("PX", "PY", "PZ", "NX", "NY", "NZ"),
                   help="a plane past which the scan is missing (normal toward the missing "
                        "part); repeatable")
    n.add_argument("--levels", type=int, default=2, help="lattice levels")
    n.add_argument("--decimate", type=int, default=15000, metavar="V",
                   help="simplify the target to about V vertices first")
    n.add_argument("--report", type=Path, metavar="report.json")
    n.set_defaults(run=run_normalise, side_outputs=("report",))


def _meshes(paths):
    import numpy as np

    shapes, faces = [], None
    for p in paths:
        v, f = _load(p, "a subject")
        if faces is None:
            faces = f
        elif v.shape[0] != shapes[0].shape[0] or f.shape != faces.shape or \
                not np.array_equal(f, faces):
            raise ShapesCommandError(f"{p}: expected the topology of {paths[0]} "
                                     f"({shapes[0].shape[0]} vertices, {len(faces)} faces), "
                                     f"found {v.shape[0]} vertices, {len(f)} faces")
        shapes.append(v)
    return np.stack(shapes), faces


def _write_json(path, data):
    from runtime.atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1))


def run_build(args):
    """Handler of ``shapes build``; returns the exit status."""
    from conformation.bones.shapes import (build_model, reconstruction_curve, save_model, tables,
                                           write_error_figure, write_mode_figure, write_variance_figure)

    if len(args.subjects) < 3:
        raise ShapesCommandError(f"SUBJECT: expected at least 3 meshes, found "
                                 f"{len(args.subjects)}")
    seen = {}
    for path in args.subjects:
        key = path.resolve()
        if key in seen:
            raise ShapesCommandError(f"SUBJECT: {path} is given twice ({seen[key]}): each subject once")
        seen[key] = path
    x, faces = _meshes(args.subjects)
    model = build_model(x, faces=faces, procrustes=not args.no_procrustes,
                        names=[str(p) for p in args.subjects])
    held = None
    if args.heldout:
        held, hf = _meshes(list(args.heldout))
        if held.shape[1] != x.shape[1] or hf.shape != faces.shape:
            raise ShapesCommandError(f"{args.heldout[0]}: expected the subjects' topology "
                                     f"({x.shape[1]} vertices), found {held.shape[1]}")
    out = tables(model, heldout=held, heldout_names=[str(p) for p in args.heldout])
    save_model(model, args.output)
    if args.report or args.figures:
        raw = build_model(x, faces=faces, procrustes=False)
        curves = {"with Procrustes, training": reconstruction_curve(model, x),
                  "without Procrustes, training": reconstruction_curve(raw, x)}
        if held is not None:
            curves["with Procrustes, held-out"] = reconstruction_curve(model, held)
            curves["without Procrustes, held-out"] = reconstruction_curve(raw, held)
        out["figure10"] = curves
    if args.report:
        _write_json(args.report, out)
    if args.figures:
        args.figures.mkdir(parents=True, exist_ok=True)
        write_mode_figure(args.figures / "modes.png", model)
        write_variance_figure(args.figures / "variance.png", [model], labels=["model"])
        write_error_figure(args.figures / "errors.png", out["figure10"])
    if not args.quiet:
        t2 = out["table2"]
        print(f"wrote {args.output}: {len(x)} shapes, {x.shape[1]} vertices, "
              f"{len(model.sd)} modes; {t2['modes_for_95']} for 95 %")
        print("mode  variance %  cumulative %")
        for m, v, c in zip(t2["mode"], t2["variance_percent"], t2["cumulative_percent"]):
            print(f"{m:4d}  {v:10.2f}  {c:12.2f}")
        for row in out.get("table3", []):
            print(f"{row['name']}: " + " ".join(f"{b:+.2f}" for b in row["scores_sd"])
                  + f" SD; error mean {row['error_mean_mm']:.3f} mm, max "
                    f"{row['error_max_mm']:.3f} mm")
    return 0


def run_fit(args):
    """Handler of ``shapes fit``; returns the exit status."""
    from conformation.bones.shapes import load_model

    model = load_model(args.model)
    v, _ = _load(args.mesh, "MESH")
    if v.shape != model.mean.shape:
        raise ShapesCommandError(f"{args.mesh}: expected {len(model.mean)} vertices (the "
                                 f"model's topology), found {len(v)}")
    k = model.n_modes_for(0.95) if args.modes is None else args.modes
    if not 1 <= k <= len(model.sd):
        raise ShapesCommandError(f"--modes: expected 1..{len(model.sd)}, found {k}")
    fit = model.fit(v, n_modes=k)
    result = {"mesh": str(args.mesh), "modes": k, "scores_sd": [float(b) for b in fit.scores[:k]],
              "error_mean_mm": fit.mean_error, "error_max_mm": fit.max_error}
    if args.json:
        print(json.dumps(result))
    else:
        print(" ".join(f"mode{i + 1} {b:+.3f}" for i, b in enumerate(result["scores_sd"]))
              + " (SD)")
        print(f"reconstruction error: mean {fit.mean_error:.3f} mm, max {fit.max_error:.3f} mm "
              f"({k} modes)")
    return 0


def run_normalise(args):
    """Handler of ``shapes normalise``; returns the exit status."""
    from conformation.bones.normalise import decimate, fov_planes, normalise

    gv, gf = _load(args.generic, "GENERIC")
    tv, tf = _load(args.target, "TARGET")
    planes = [_plane(p, "--cut-plane") for p in args.cut_plane]
    if args.fov:
        from conformation.bones.ct import read_volume

        planes += fov_planes(read_volume(args.fov), tv, axes=args.axes)
    tv, tf = decimate(tv, tf, args.decimate)
    result = normalise((gv, gf), (tv, tf), planes=planes, levels=args.levels)
    _save(args.output, result.vertices, result.faces)
    if args.report:
        _write_json(args.report, result.report)
    print(f"wrote {args.output}: {'two-stage (partial scan)' if planes else 'one stage'}; "
          f"distance to target mean {result.report['source_to_target_mean']:.3f} mm, max "
          f"{result.report['source_to_target_max']:.3f} mm")
    return 0


# ----------------------------------------------------------------------------- phantom


def write_phantom_skulls(folder, *, seed=0, quiet=False, **options):
    """Write the phantom skull set (generic bones, 14 subjects' CTs and ground truth) into
    ``folder``: the body of ``talkinghead phantom --skulls DIR``.

    ``options`` go to :func:`conformation.phantom.skull.write_skull_set` (sizes, voxel), for
    tests; the command uses the defaults.

    Returns
    -------
    int
        Exit status 0.
    """
    from conformation.phantom.skull import write_skull_set
    from runtime.atomic import atomic_folder

    # Written beside its place and renamed at the end: an interrupted run leaves no half set.
    with atomic_folder(folder, marker="truth.json") as tmp:
        subjects = write_skull_set(tmp, seed=seed, quiet=quiet, **options)
    if not quiet:
        partial = sum(s.fov_top is not None for s in subjects)
        print(f"wrote {folder}: generic skull and mandible, {len(subjects)} subjects "
              f"({sum(s.role == 'train' for s in subjects)} training, "
              f"{sum(s.role == 'test' for s in subjects)} held out; {partial} partial scans), "
              f"ct.nrrd and truth per subject")
    return 0
