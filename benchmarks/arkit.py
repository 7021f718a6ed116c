"""ARKit weights out of a track, on the Face Cap rig, cross-validated: head and mouth distance and
jawOpen correlation, against the still face and an affine regression.

    python benchmarks/arkit.py [--folds 5] [--out DIR]

For each fold of contiguous frames of ../shared/data/facecap-session (the neutral frame stays
in every build): build the speaker on the other frames (README defaults), calibrate it against
../shared/data/facecap-rig from the rig's geometry and landmarks alone (no weights seen), track
the fold's markers and turn its alpha into ARKit weights. The alternative a user would pick, a
least-squares affine regression from alpha to the recorded weights, is fitted on the build's own
frames (their tracked alpha) and predicts the fold
(:func:`conformation.calibration.evaluation.cross_validated_weights`). Both predictions, over
every held-out frame, are scored by ../shared/tools/arkit_eval.py against the recorded weights
(it also prints the still face at the mean weights); the ratio line compares them. DIR (default
a temporary folder) keeps the CSVs.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from _common import DATA

from conformation.calibration import load_rig, load_rig_landmarks
from conformation.calibration.evaluation import cross_validated_weights, rig_errors
from conformation.speaker.generic import load_generic
from conformation.speaker.mocap import read_mocap
from conformation.speaker.sessions import load_session
from runtime.rigs.livelink import LiveLinkCapture, read_livelink_csv, write_livelink_csv
from runtime.rigs.names import ARKIT, arkit_name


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
    session = load_session(folder, generic=mesh, landmarks=marks)
    generic = load_generic(mesh, marks, texture=lee / "Map-COL.jpg", flip_texture_v=True)
    rig = load_rig(rig_dir / "facecap-rig.glb")
    landmarks = load_rig_landmarks(rig_dir / "landmarks.json", len(rig.vertices))
    recorded = read_livelink_csv(rig_dir / "weights.csv")
    to_rig = [ARKIT.index(arkit_name(n)) for n in rig.names]
    to_arkit = [rig.names.index(next(m for m in rig.names if arkit_name(m) == a)) for a in ARKIT]
    frames, ours, affine = cross_validated_weights(
        session, generic, read_mocap(folder / "markers.c3d"), rig, landmarks, recorded.weights[:, to_rig],
        folds=args.folds, progress=lambda f: print(f"fold {f['frames'][0]}-{f['frames'][1]}: calibration residual "
                                                   f"{f['residual_mm']:.2f} mm over {f['points']} fleshpoints", flush=True))
    n = len(frames)

    def save(weights, path):
        write_livelink_csv(LiveLinkCapture(times=frames / 30.0, weights=weights, head=np.zeros((n, 3)),
                                           eyes=np.zeros((n, 6)), fps=30.0), path)

    save(recorded.weights[frames], out / "recorded.csv")
    scores = {}
    for name, weights in (("geometric", ours), ("affine", affine)):
        save(weights[:, to_arkit], out / f"{name}.csv")
        print(f"{name} ({'ours, no weights seen' if name == 'geometric' else 'regression on the build frames'}), "
              f"{n} held-out frames:", flush=True)
        subprocess.run([sys.executable, str(tool), str(rig_dir / "facecap-rig.glb"), str(out / f"{name}.csv"),
                        str(out / "recorded.csv")], check=False)
        scores[name] = rig_errors(rig.deltas, rig.names, weights, recorded.weights[frames][:, to_rig])
    g, a = scores["geometric"], scores["affine"]
    print(f"ratio ours / affine regression: head {g['head_mm'] / a['head_mm']:.2f}, mouth {g['mouth_mm'] / a['mouth_mm']:.2f}; "
          f"ours / still face: head {g['head_mm'] / g['still_head_mm']:.2f}, mouth {g['mouth_mm'] / g['still_mouth_mm']:.2f}")
    print(f"CSVs in {out}")


if __name__ == "__main__":
    main()
