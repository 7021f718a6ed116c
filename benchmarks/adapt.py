"""`talkinghead adapt`: a speaker's articulation on a new head, against heads whose motion is known.

    python benchmarks/adapt.py [--folds 5] [--no-facecap]

Prints, with the defaults a user gets:
- phantoms: one seed's speaker adapted onto another seed's neutral head, against that seed's own
  articulation over a +-2 SD sweep per parameter (mean and p95 mm, over the vertices the truth
  moves by more than 0.5 mm and over the whole head), beside the copied-columns baseline (the
  speaker's columns at the head's places, untransferred), the still head, and the transfer
  without its anatomy scale;
- Face Cap (../shared/data): the README's speaker (facecap-session on the Lee Perry-Smith scan)
  adapted onto the Face Cap rig's head and driven by alpha tracked from the session's markers,
  against the rig driven by its recorded ARKit weights (../shared/tools/adapt_eval.py: per-frame
  similarity fit, head and mouth region), in sample and cross-validated (built on all frames but
  a fold of 50, the fold tracked and compared), with the still adapted face as the baseline.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import DATA

from conformation.adapt.build import adapt_package
from conformation.adapt.evaluation import phantom_onto_phantom
from conformation.adapt.head import load_head
from conformation.phantom.head import make_phantom, phantom_package

PAIRS = ((0, 3), (2, 5), (4, 1))
TOOL = DATA.parent / "tools" / "adapt_eval.py"
RIG = DATA / "facecap-rig"


def _row(name, r):
    return (f"{name}: adapted {r['adapted']['mean_mm']:.3f} / {r['adapted']['p95_mm']:.3f}, copied columns "
            f"{r['copied']['mean_mm']:.3f} / {r['copied']['p95_mm']:.3f}, still {r['still']['mean_mm']:.3f} / "
            f"{r['still']['p95_mm']:.3f}")


def phantoms():
    print("phantoms, +-2 SD per parameter, mean / p95 mm (moving region: truth moves > 0.5 mm)")
    totals = []
    for source, target in PAIRS:
        t0 = time.perf_counter()
        speaker, head = phantom_package(source, texture_size=64, organs=False), make_phantom(target, texture_size=64)
        r = phantom_onto_phantom(speaker, head)
        plain = phantom_onto_phantom(speaker, head, scale=False)
        totals.append((r["moving"]["adapted"]["mean_mm"], r["moving"]["copied"]["mean_mm"]))
        print(f"seed {source} onto seed {target} ({time.perf_counter() - t0:.1f} s):")
        print("  " + _row("moving region", r["moving"]))
        print("  " + _row("whole head", r))
        print(f"  without the anatomy scale: moving {plain['moving']['adapted']['mean_mm']:.3f} / "
              f"{plain['moving']['adapted']['p95_mm']:.3f}; per parameter (moving, mean): "
              + ", ".join(f"{k} {v:.3f}" for k, v in r["moving"]["per_parameter"].items()))
    a, c = np.mean(totals, axis=0)
    print(f"phantoms, moving region mean over {len(PAIRS)} pairs: adapted {a:.3f} mm, copied columns {c:.3f} mm, "
          f"ratio {a / c:.2f}")


def _adapt_eval(package, track, weights, folder):
    from runtime.package import save_package

    path = Path(folder) / "adapted.cpkg"
    save_package(package, path)
    out = subprocess.run([sys.executable, str(TOOL), str(path), str(RIG / "facecap-rig.glb"), str(track), str(weights),
                          str(weights)], capture_output=True, text=True)
    line = (out.stdout.strip().splitlines() or [out.stderr.strip()])[-1]
    nums = [float(x) for x in line.replace("(", " ").replace(")", " ").replace("/", " ").replace(",", " ").split()
            if x.replace(".", "", 1).isdigit()]
    return line, nums


def _weights_rows(frames, path):
    from runtime.atomic import atomic_path

    rows = list(csv.reader(open(RIG / "weights.csv")))
    with atomic_path(Path(path)) as tmp, open(tmp, "w", newline="") as fh:
        csv.writer(fh).writerows([rows[0]] + [rows[1 + f] for f in frames])


def facecap(folds):
    from conformation.speaker.evaluation import mocap_frames, session_frames
    from conformation.speaker.generic import load_generic
    from conformation.speaker.mocap import read_mocap
    from conformation.speaker.pipeline import build_session
    from conformation.speaker.sessions import load_session
    from conformation.speaker.tracking import track_mocap
    from runtime.tracks import write_track

    folder, lee = DATA / "facecap-session", DATA / "leeperrysmith"
    if not (folder / "markers.c3d").is_file() or not (RIG / "facecap-rig.glb").is_file() or not TOOL.is_file():
        print(f"Face Cap: {folder}, {RIG} or {TOOL} is absent: skipped")
        return
    mesh, marks = lee / "LeePerrySmith.glb", lee / "landmarks.json"
    session = load_session(folder, generic=mesh, landmarks=marks)
    generic = load_generic(mesh, marks, texture=lee / "Map-COL.jpg", flip_texture_v=True)
    mocap = read_mocap(folder / "markers.c3d")
    head = load_head(RIG / "facecap-rig.glb", RIG / "landmarks.json", mesh="head")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        speaker = build_session(session, generic).package
        adapted = adapt_package(speaker, head)
        t_adapt = adapted.summary["total_s"]
        track, _ = track_mocap(speaker, mocap, warn=False)
        write_track(track, Path(tmp) / "track.csv")
        line, _ = _adapt_eval(adapted.package, Path(tmp) / "track.csv", RIG / "weights.csv", tmp)
        print(f"Face Cap, in sample (all {session.n_frames} frames; build + adapt {time.perf_counter() - t0:.0f} s, "
              f"adapt {t_adapt:.1f} s): {line}")
        if folds < 2:
            return
        edges = np.linspace(0, session.n_frames, folds + 1).astype(int)
        per = []
        for a, b in zip(edges[:-1], edges[1:]):
            held = [f for f in range(a, b) if f != session.neutral]
            train = np.array(sorted(set(range(session.n_frames)) - set(held)))
            built = build_session(session_frames(session, train), generic).package
            fold_track, _ = track_mocap(built, mocap_frames(mocap, np.array(held)), warn=False)
            write_track(fold_track, Path(tmp) / "fold.csv")
            _weights_rows(held, Path(tmp) / "fold_weights.csv")
            line, nums = _adapt_eval(adapt_package(built, head).package, Path(tmp) / "fold.csv",
                                     Path(tmp) / "fold_weights.csv", tmp)
            per.append(nums[:2] + nums[-2:])
            print(f"fold {a}-{b - 1}: {line}")
        m = np.mean(per, axis=0)
        print(f"Face Cap cross-validated mean over {folds} folds: head {m[0]:.2f} mm, mouth region {m[1]:.2f} mm "
              f"(goal 1.2 / 2.0); the still adapted face {m[2]:.2f} / {m[3]:.2f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--no-facecap", action="store_true")
    args = ap.parse_args(argv)
    phantoms()
    if not args.no_facecap:
        facecap(args.folds)


if __name__ == "__main__":
    main()
