"""Alpha -> rig weights per frame: the bounded least squares warm-started from the frame before
against a cold start, on a package calibrated against the Face Cap rig (same answers).

    python benchmarks/rig_solve.py PACKAGE.cpkg TRACK.csv

PACKAGE: a calibrated package (talkinghead calibrate); TRACK: a track on it (talkinghead track).
Prints milliseconds per frame each way and their ratio, measured in one run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from runtime.package import load_package
from runtime.rigs.solve import weights_from_alpha
from runtime.tracks import read_any_track


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("package")
    ap.add_argument("track")
    args = ap.parse_args(argv)
    package = load_package(args.package)
    track = read_any_track(args.track, package=package)
    alpha = np.stack([track.column(n) for n in package.parameter_names], axis=1)
    best = {}
    for _ in range(3):
        t0 = time.perf_counter()
        warm = weights_from_alpha(package.calibration, alpha)
        t1 = time.perf_counter()
        cold = np.stack([weights_from_alpha(package.calibration, a) for a in alpha])
        t2 = time.perf_counter()
        best["warm"] = min(best.get("warm", np.inf), (t1 - t0) / len(alpha))
        best["cold"] = min(best.get("cold", np.inf), (t2 - t1) / len(alpha))
    print(f"{len(alpha)} frames, {len(package.calibration.names)} shapes: warm {best['warm'] * 1e3:.2f} ms/frame, "
          f"cold {best['cold'] * 1e3:.2f} ms/frame, ratio warm/cold {best['warm'] / best['cold']:.2f}; "
          f"largest difference {np.abs(warm - cold).max():.1e}")


if __name__ == "__main__":
    main()
