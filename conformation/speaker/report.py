"""The build's report: one self-contained HTML page with tables, distances and pictures."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np

__all__ = ["fleshpoint_errors", "png_data_uri", "render_figures", "write_report"]


def png_data_uri(image):
    """A PNG data URI of an image (through render.images, which writes files only)."""
    import tempfile

    from render.images import write_image

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "figure.png"
        write_image(path, image)
        data = path.read_bytes()
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _credit(mesh_path):
    """The licence text beside a generic mesh (``*icense*.txt`` in its folder), if any."""
    folder = Path(mesh_path).parent
    texts = [p.read_text(encoding="utf-8", errors="replace").strip() for p in sorted(folder.glob("*icense*.txt"))
             if p.stat().st_size < 4000] if folder.is_dir() else []
    return "\n".join(texts)


def fleshpoint_errors(result):
    """Mean distance (N,) per session point between the package's placed fleshpoint at each
    training frame's alpha and the measured one, mm (the build's own frames)."""
    from conformation.registration import place

    package, session = result.package, result.session
    loc = np.array([package.fleshpoints[s] for s in session.labels], dtype=np.float64)
    placed = place(package.articulate(result.model.scores).astype(np.float64), package.faces,
                   loc[:, 0].astype(np.int64), loc[:, 1:])
    return np.linalg.norm(placed - session.points, axis=-1).mean(axis=0)


def render_figures(result, *, size=(320, 320), sd=2.0, backend="auto"):
    """The report's pictures, front and profile, framed on the face.

    - ``texture``: the textured generic (placed on the session by the landmark similarity) and
      the built package at the neutral frame, the landmarks drawn in blue: a texture upside
      down or off the geometry shows at once;
    - ``model``: the package at the neutral frame's alpha, at alpha = 0 and at -sd and +sd of
      each DOF, the fleshpoints drawn where M + A alpha puts them, coloured by their mean error
      over the build's frames (:func:`fleshpoint_errors`; green 0, yellow 1, red 2 mm and more).

    Returns
    -------
    dict section -> dict view -> list of (caption, (H, W, 3) uint8)
    """
    from conformation.speaker.figures import error_colours, face_box, face_shots, static_package
    from conformation.registration import place

    package, session = result.package, result.session
    skull = set(session.skull)
    box = face_box(session.neutral_points[[i for i, s in enumerate(session.labels) if s not in skull]], margin=0.25)
    names = sorted(package.landmarks)
    marks = np.array([package.landmarks[n] for n in names], dtype=np.int64)
    blue = np.tile(np.array([[40, 90, 255]], dtype=np.uint8), (len(marks), 1))
    neutral_alpha = np.asarray(result.summary["neutral_alpha"], dtype=np.float64)
    generic = static_package(result.placed_generic, package.faces, package.uv, package.textures,
                             landmarks=package.landmarks)
    texture = face_shots(generic, [("generic, textured", np.zeros(1), result.placed_generic[marks], blue)], box,
                         size=size, backend=backend)
    built = face_shots(package, [("built, neutral frame", neutral_alpha, package.articulate(neutral_alpha)[marks],
                                  blue)], box, size=size, backend=backend)
    for view in texture:
        texture[view] += built[view]
    loc = np.array([package.fleshpoints[s] for s in session.labels], dtype=np.float64)
    tri, bary = loc[:, 0].astype(np.int64), loc[:, 1:]
    colours = error_colours(fleshpoint_errors(result))
    alphas = [("neutral frame", neutral_alpha), ("mean (alpha = 0)", np.zeros(package.n_parameters))]
    for k, name in enumerate(package.parameter_names):
        for s in (-sd, sd):
            a = np.zeros(package.n_parameters)
            a[k] = s
            alphas.append((f"{name} {s:+g} SD", a))
    shots = [(caption, a, place(package.articulate(a), package.faces, tri, bary), colours) for caption, a in alphas]
    return {"texture": texture, "model": face_shots(package, shots, box, size=size, backend=backend)}


def _appearance_html(a):
    if not a:
        return ""
    text = f"Texture model {html.escape(str(a['model']))}: {html.escape(str(a['textures']))}"
    if "fit_psnr_db" in a:
        text += (f"; {len(a['photo_frames'])} photo frames from {len(a['cameras'])} cameras, atlas "
                 f"{a['texture_size'][0]} x {a['texture_size'][1]}, coverage mean {100 * a['coverage']['mean']:.1f} % "
                 f"of the atlas; fit to the training frames' unwrapped textures: PSNR mean "
                 f"{a['fit_psnr_db']['mean']:.2f} dB, min {a['fit_psnr_db']['min']:.2f} dB")
    elif "reason" in a:
        text += f" ({html.escape(a['reason'])})"
    return f"<h2>Appearance</h2><p>{text}.</p>"


def write_report(result, path, *, figures=True, backend="auto"):
    """Write the build's HTML report (one file, pictures embedded), atomically."""
    from runtime.atomic import atomic_path

    s = result.summary
    rows = "".join(f"<tr><td>{html.escape(v['name'])}</td><td>{v['points']}</td><td>{100 * v['explained']:.2f} %</td>"
                   f"<td>{100 * v['cumulative']:.2f} %</td></tr>" for v in s["variance"])
    nf = s["neutral_fit"]

    def mm(d):
        return f"mean {d['mean']:.2f} mm, max {d['max']:.2f} mm"

    parts = [
        ("<!doctype html><html><head><meta charset='utf-8'><title>talkinghead build: "
        f"{html.escape(result.package.speaker)}</title><style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
        "figure{display:inline-block;margin:4px;text-align:center;font-size:12px}</style></head><body>"),
        f"<h1>Speaker {html.escape(result.package.speaker)}</h1>",
        (f"<p>{s['session']['frames']} frames, {s['session']['points']} points ({s['session']['model_points']} modelled, "
        f"{len(s['session']['skull_markers'])} skull markers), neutral frame {s['session']['neutral_frame']}; "
        f"generic mesh {html.escape(s['generic']['mesh'])} ({s['generic']['vertices']} vertices, "
        f"scale {s['generic']['scale_to_mm']:.4g} mm per unit). Built in {s.get('total_s', 0):.1f} s.</p>"),
        ("<h2>Articulatory model (guided PCA)</h2><table><tr><th>DOF</th><th>points</th><th>variance explained</th>"
        f"<th>cumulated</th></tr>{rows}</table>"),
        "".join(f"<p>{html.escape(n)}</p>" for n in s["notes"]),
        "<h2>Distances</h2><ul>",
        (f"<li>Head-motion removal (skull markers after the rigid fit): RMS {s['head_motion']['residual_rms_mm']:.2f} mm, "
        f"max {s['head_motion']['residual_max_mm']:.2f} mm; head rotation up to {s['head_motion']['rotation_max_deg']:.1f} deg.</li>"),
        f"<li>Gaps filled: {len(s['session']['gaps'])}.</li>",
        (f"<li>Neutral fit: {', '.join(f'{n} {k}' for k, n in nf['places'].items())} places; the fitted mesh "
        f"moved from the landmark similarity by mean {nf['displacement_mm']['mean']:.2f} mm, "
        f"max {nf['displacement_mm']['max']:.2f} mm.</li>"),
        f"<li>Fleshpoints to their places on the fitted neutral: {mm(s['fleshpoints_on_mesh_mm'])}.</li>",
        f"<li>Frames followed by the mesh: {mm(s['frame_following_mm'])}.</li>",
        (f"<li>Tracking (regularised least squares) of the build's own frames: fit RMS median "
         f"{s['tracking']['fit_rms_mm']['median']:.2f} mm, 99th percentile {s['tracking']['fit_rms_mm']['p99']:.2f} mm "
         "(track flags new frames that fit worse than twice that).</li>"),
        (f"<li>MPEG-4: {len(result.package.fdp)} feature points ("
         + "; ".join(f"{html.escape(src)}: {', '.join(names)}" for src, names in s["mpeg4"]["fdp_sources"].items())
         + "), FAPUs " + ", ".join(f"{k} {v * 1024:.1f} mm" for k, v in s["mpeg4"]["fapu"].items() if k != "AU")
         + " (X0, on the neutral face).</li>"),
        (f"<li>Fleshpoint reconstruction from M + A alpha (all frames): mean {s['fleshpoint_reconstruction_mm']['mean']:.2f} mm, "
        f"RMS {s['fleshpoint_reconstruction_mm']['rms']:.2f} mm, max {s['fleshpoint_reconstruction_mm']['max']:.2f} mm.</li></ul>"),
        _appearance_html(s.get("appearance", {})),
    ]
    if figures:
        credit = _credit(s["generic"]["mesh"])
        if credit:
            parts.append(f"<p>Generic mesh licence (credit): </p><pre>{html.escape(credit)}</pre>")
        titles = {"texture": "Texture on the geometry (landmarks in blue)",
                  "model": ("The model at -2 and +2 SD (fleshpoints coloured by their mean error over the build's "
                            "frames: green 0, yellow 1 mm, red 2 mm and more)")}
        for section, views in render_figures(result, backend=backend).items():
            parts.append(f"<h2>{html.escape(titles[section])}</h2>")
            for view, shots in views.items():
                parts.append(f"<h3>{view}</h3><div>")
                for caption, image in shots:
                    parts.append(f"<figure><img src='{png_data_uri(image)}' width=240><figcaption>"
                                 f"{html.escape(caption)}</figcaption></figure>")
                parts.append("</div>")
    shown = s
    parts.append("<h2>Provenance</h2><pre>" + html.escape(json.dumps(shown, indent=1)) + "</pre></body></html>")
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text("".join(parts), encoding="utf-8")
