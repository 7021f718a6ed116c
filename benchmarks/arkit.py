"""ARKit weights out of a track, on the Face Cap rig, cross-validated (issue 25's figures).

    python benchmarks/arkit.py [--folds 5] [--out DIR]

For each fold of contiguous frames of ../shared/data/facecap-session (the neutral frame stays
in every build): build the speaker on the other frames (README defaults), calibrate it against
../shared/data/facecap-rig from the rig's geometry and landmarks alone (no weights seen), track
the fold's markers and turn its alpha into ARKit weights. The alternative a user would pick, a
least-squares affine regression from alpha to the recorded weights, is fitted on the build's own
frames (their tracked alpha) and predicts the fold. Both predictions, over every held-out frame,
are scored by ../shared/tools/arkit_eval.py against the recorded weights (which also prints the
still face at the mean weights). DIR (default a temporary folder) keeps the CSVs.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import DATA

from conformation.calibration import geometric_calibration, load_rig, load_rig_landmarks
from conformation.speaker.evaluation import mocap_frames, session_frames
from conformation.speaker.generic import load_generic
from conformation.speaker.mocap import read_mocap
from conformation.speaker.pipeline import build_session
from conformation.speaker.sessions import load_session
from conformation.speaker.tracking import track_mocap
from runtime.rigs.livelink import LiveLinkCapture, read_livelink_csv, write_livelink_csv
from runtime.rigs.names import ARKIT, arkit_name
from runtime.rigs.solve import weights_from_alpha


def _capture(weights, times):
    n = len(weights)
    return LiveLinkCapture(times=np.asarray(times), weights=np.clip(weights, 0, 1), head=np.zeros((n, 3)),
                           eyes=np.zeros((n, 6)), fps=30.0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    folder, lee, rig_dir = DATA / "facecap-session", DATA / "leeperrysmith", DATA / "facecap-rig"
    tool = DATA.parent / "tools" / "arkit_eval.py"
    if not (rig_dir / "weights.csv").is_file() or not tool.is_file():
        raise SystemExit(f"{rig_dir} or {tool} is absent: this benchmark needs ../shared")
    out = args.out or Path(tempfile.mkdtemp(prefix="arkit-"))
    out.mkdir(parents=True, exist_ok=True)
    mesh, marks = lee / "LeePerrySmith.glb", lee / "landmarks.json"
    mocap = read_mocap(folder / "markers.c3d")
    session = load_session(folder, generic=mesh, landmarks=marks)
    generic = load_generic(mesh, marks, texture=lee / "Map-COL.jpg", flip_texture_v=True)
    rig = load_rig(rig_dir / "facecap-rig.glb")
    landmarks = load_rig_landmarks(rig_dir / "landmarks.json", len(rig.vertices))
    recorded = read_livelink_csv(rig_dir / "weights.csv")
    n = session.n_frames
    ours, affine = np.zeros((n, 52)), np.zeros((n, 52))
    held_all = []
    edges = np.linspace(0, n, args.folds + 1).astype(int)
    for a, b in zip(edges[:-1], edges[1:]):
        held = np.array([f for f in range(a, b) if f != session.neutral])
        train = np.array(sorted(set(range(n)) - set(held.tolist())))
        t0 = time.perf_counter()
        package = build_session(session_frames(session, train), generic).package
        t1 = time.perf_counter()
        calibration = geometric_calibration(package, rig, landmarks)
        t2 = time.perf_counter()
        order = [calibration.names.index(next(m for m in calibration.names if arkit_name(m) == name)) for name in ARKIT]
        track, _ = track_mocap(package, mocap_frames(mocap, held), warn=False)
        ours[held] = weights_from_alpha(calibration, track.values[:, :package.n_parameters])[:, order]
        seen, _ = track_mocap(package, mocap_frames(mocap, train), warn=False)
        x = np.c_[np.ones(len(train)), seen.values[:, :package.n_parameters]]
        coef, *_ = np.linalg.lstsq(x, recorded.weights[train], rcond=None)
        affine[held] = np.c_[np.ones(len(held)), track.values[:, :package.n_parameters]] @ coef
        held_all.extend(held.tolist())
        print(f"fold {a}-{b - 1}: build {t1 - t0:.1f} s, calibration {t2 - t1:.1f} s (residual "
              f"{calibration.residual_mm:.2f} mm, {calibration.fit['points_fitted']} fleshpoints)", flush=True)
    rows = np.array(sorted(held_all))
    times = rows / 30.0
    write_livelink_csv(_capture(recorded.weights[rows], times), out / "recorded.csv")
    for name, weights in (("geometric calibration (ours)", ours), ("affine regression", affine)):
        path = out / f"{name.split()[0]}.csv"
        write_livelink_csv(_capture(weights[rows], times), path)
        print(f"{name}, {len(rows)} held-out frames:", flush=True)
        subprocess.run([sys.executable, str(tool), str(rig_dir / "facecap-rig.glb"), str(path), str(out / "recorded.csv")],
                       check=False)
    print(f"CSVs in {out}")


if __name__ == "__main__":
    main()
