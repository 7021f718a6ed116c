"""The adapt report: one self-contained HTML page, the head before and after and at +-2 SD."""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

__all__ = ["render_figures", "write_report"]


def render_figures(adapted, head, *, size=(320, 320), sd=2.0, backend="auto"):
    """The report's pictures, front and profile, framed on the head's landmarks.

    - ``before``: the head as the file has it (its texture, landmarks in blue) and the adapted
      package at the speaker's neutral alpha (the same face, with the organs fitted in);
    - ``model``: the adapted package at -sd and +sd of each parameter (the others at 0).

    Returns
    -------
    dict section -> dict view -> list of (caption, (H, W, 3) uint8)
    """
    from conformation.speaker.figures import face_box, face_shots, static_package

    package = adapted.package
    names = sorted(head.landmarks)
    marks = np.array([head.landmarks[n] for n in names], dtype=np.int64)
    blue = np.tile(np.array([[40, 90, 255]], dtype=np.uint8), (len(marks), 1))
    box = face_box(head.vertices[marks], margin=0.25)
    neutral = np.asarray(adapted.summary["neutral_alpha"], dtype=np.float64)
    still = static_package(head.vertices, head.faces, package.uv, package.textures, landmarks=head.landmarks)
    before = face_shots(still, [("the head, as given", np.zeros(1), head.vertices[marks], blue)], box, size=size,
                        backend=backend)
    after = face_shots(package, [("adapted, neutral", neutral, None, None)], box, size=size, backend=backend)
    for view in before:
        before[view] += after[view]
    shots = []
    for k, name in enumerate(package.parameter_names):
        for s in (-sd, sd):
            a = np.zeros(package.n_parameters)
            a[k] = s
            shots.append((f"{name} {s:+g} SD", a, None, None))
    return {"before": before, "model": face_shots(package, shots, box, size=size, backend=backend)}


def write_report(adapted, head, path, *, figures=True, backend="auto"):
    """Write the adapt report (one HTML file, pictures embedded), atomically."""
    from conformation.speaker.report import png_data_uri
    from runtime.atomic import atomic_path

    s = adapted.summary
    t = s["transfer"]
    reg = t["registration"]
    scale = t["anatomy_scale"]
    lm = reg["landmark_errors"]
    parts = [
        ("<!doctype html><html><head><meta charset='utf-8'><title>talkinghead adapt: "
         f"{html.escape(adapted.package.speaker)}</title><style>body{{font-family:sans-serif;max-width:1100px;"
         "margin:2em auto}figure{display:inline-block;margin:4px;text-align:center;font-size:12px}</style></head><body>"),
        f"<h1>{html.escape(adapted.package.speaker)}</h1>",
        (f"<p>Speaker {html.escape(str(s['adapted_from']['speaker']))} ({html.escape(str(s['adapted_from']['package']))}) "
         f"adapted onto {html.escape(s['head']['file'])}, mesh {html.escape(str(s['head']['mesh']))} "
         f"({s['head']['vertices']} vertices, {s['head']['faces']} faces, {html.escape(s['head']['units'])} in the "
         f"file); {s['total_s']:.1f} s.</p><ul>"),
        (f"<li>Registration onto the speaker's neutral face: {len(reg['pairs'])} landmark pairs, scale "
         f"{reg['scale']:.4g}, landmarks after it mean {np.mean(list(lm.values())):.2f} mm, max "
         f"{max(lm.values()):.2f} mm; head vertices to the speaker's surface mean "
         f"{t['places_on_speaker_mm']['mean']:.2f} mm, 95th percentile {t['places_on_speaker_mm']['p95']:.2f} mm.</li>"),
        (f"<li>Anatomy scale of the motion (head / speaker): lateral {scale['lateral']:.3f} (mouth width), "
         f"vertical and forward {scale['vertical']:.3f} (mouth-nose separation).</li>"),
        f"<li>Mouth inside: {t['mouth_inside_vertices']} vertices follow the face around them.</li>",
        f"<li>Organs: {', '.join(o.name for o in adapted.package.organs) or 'none'}.</li></ul>",
        "".join(f"<p>{html.escape(n)}</p>" for n in s["notes"]),
    ]
    if figures:
        titles = {"before": "The head before (as given, landmarks in blue) and after (adapted, neutral)",
                  "model": "The adapted head at -2 and +2 SD of each parameter"}
        for section, views in render_figures(adapted, head, backend=backend).items():
            parts.append(f"<h2>{html.escape(titles[section])}</h2>")
            for view, shots in views.items():
                parts.append(f"<h3>{view}</h3><div>")
                for caption, image in shots:
                    parts.append(f"<figure><img src='{png_data_uri(image)}' width=240><figcaption>"
                                 f"{html.escape(caption)}</figcaption></figure>")
                parts.append("</div>")
    parts.append("<h2>Provenance</h2><pre>" + html.escape(json.dumps(s, indent=1)) + "</pre></body></html>")
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text("".join(parts), encoding="utf-8")
