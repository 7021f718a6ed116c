"""Frame time of this checkout against another commit's, measured in one run.

A refactoring that moves code (the runtime's regrouping, one pose module) must leave the time of
a frame unchanged. Two worker processes, one per source tree (the other commit is exported with
``git archive`` into a temporary folder; two ``runtime`` packages cannot share one process),
each build the phantom package and a :class:`runtime.renderer.Renderer` with the defaults a user
gets (512 x 512, 4x MSAA, the front camera). The driver then asks them in turn (old, new, old,
...) for a timed block of frames, each frame a new alpha and a new head pose
(``pose_matrix`` -> ``Renderer.render(alpha, out=..., head_pose=...)``, the per-frame path of
``talkinghead play``), so both trees share the machine's load. It prints the median frame time
of each and the ratio new / old.

Usage::

    python benchmarks/frame_time_trees.py                    # against 984efe5 (before the regrouping)
    python benchmarks/frame_time_trees.py --old-commit main --frames 60 --rounds 7
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

WORKER = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
from conformation.phantom.head import phantom_package
from runtime.renderer import Renderer
try:
    from runtime.pose import pose_matrix          # after the regrouping
except ImportError:
    from runtime.camera import pose_matrix        # before it
size, frames, warmup = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
package = phantom_package(0)
rng = np.random.default_rng(0)
alphas = rng.uniform(-2.0, 2.0, size=(frames + warmup, package.n_parameters))
angles = rng.uniform(-15.0, 15.0, size=(frames + warmup, 3))
with Renderer(package, size=(size, size)) as renderer:
    import runtime
    print(json.dumps({"runtime": runtime.__file__}), flush=True)
    centre = renderer.pose_centre
    out = np.empty((size, size, 3), dtype=np.uint8)
    for line in sys.stdin:
        times = []
        for k in range(frames + warmup):
            start = time.perf_counter()
            renderer.render(alphas[k], out=out, head_pose=pose_matrix(*angles[k], centre=centre))
            if k >= warmup:
                times.append(time.perf_counter() - start)
        print(json.dumps({"times": times}), flush=True)
"""


def create_parser():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--old-commit", default="984efe5", help="the commit to compare with (default 984efe5)")
    parser.add_argument("--size", type=int, default=512, help="square image size (default 512, the renderer's)")
    parser.add_argument("--frames", type=int, default=40, help="timed frames per block (default 40)")
    parser.add_argument("--warmup", type=int, default=3, help="untimed frames before each block (default 3)")
    parser.add_argument("--rounds", type=int, default=5, help="blocks per tree, interleaved (default 5)")
    return parser


def _worker(tree, args):
    env = dict(os.environ, PYTHONPATH=str(tree))
    process = subprocess.Popen(
        [sys.executable, "-c", WORKER, str(tree), str(args.size), str(args.frames), str(args.warmup)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd=tree)
    where = json.loads(process.stdout.readline())["runtime"]
    if not where.startswith(str(tree)):
        raise SystemExit(f"the worker for {tree} imported {where}")
    return process


def main(argv=None):
    args = create_parser().parse_args(argv)
    from _common import machine_line

    print(machine_line())
    with tempfile.TemporaryDirectory() as folder:
        old_tree = Path(folder)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.old_commit], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(old_tree)], input=archive.stdout, check=True)
        trees = {"old": old_tree, "new": ROOT}
        workers = {name: _worker(tree, args) for name, tree in trees.items()}
        times = {name: [] for name in trees}
        try:
            for _ in range(args.rounds):
                for name, process in workers.items():
                    process.stdin.write("go\n")
                    process.stdin.flush()
                    times[name] += json.loads(process.stdout.readline())["times"]
        finally:
            for process in workers.values():
                process.stdin.close()
                process.wait()
    median = {name: statistics.median(values) for name, values in times.items()}
    print(f"{args.size}x{args.size}, {args.rounds} x {args.frames} frames per tree, interleaved")
    for name in trees:
        label = args.old_commit if name == "old" else "this checkout"
        print(f"  {name} ({label}): median {1000 * median[name]:.2f} ms/frame")
    print(f"ratio new / old: {median['new'] / median['old']:.3f}")


if __name__ == "__main__":
    main()
