"""Resident memory over a long stream: 20,000 frames as fast as possible, RSS every 1,000.

StreamPlayer in as-fast-as-possible mode reads JSON lines (one per frame, ``t = k / 25``)
from a generator, renders each frame and writes it to an H.264 MP4 through VideoWriter (its
encoder thread and buffer pool included). The sink samples the process's resident set size
from ``/proc/self/statm`` every 1,000 frames. Growth = (RSS at the end - RSS after warm-up)
/ RSS after warm-up, warm-up = the first 2,000 frames (target <= 5 %). The ratio compares two
moments of one run.

512x512 frames would take longer than 10 minutes on a 2-core llvmpipe machine, so the
default size is 256x256 (the per-frame path is the same code at any size).

Usage::

    python benchmarks/stream_memory.py --frames 20000 --size 256
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import load_package, machine_line

PAGE = os.sysconf("SC_PAGE_SIZE")


def create_parser():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=20000)
    parser.add_argument("--size", type=int, default=256, help="square image size (default 256)")
    parser.add_argument("--every", type=int, default=1000, help="frames between RSS samples (default 1000)")
    parser.add_argument("--warmup", type=int, default=2000, help="frames before the reference sample (default 2000)")
    parser.add_argument("--texture-size", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=0)
    return parser


def rss_mib():
    """Resident set size of this process, MiB (second field of /proc/self/statm, in pages)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE / 2**20


class SamplingSink:
    """Writes to an inner sink and records (frame, seconds, RSS MiB) every `every` frames."""

    constant_rate = True

    def __init__(self, inner, every):
        self.inner, self.every = inner, every
        self.frames = 0
        self.samples = []
        self.start = time.perf_counter()

    def write(self, image):
        self.inner.write(image)
        self.frames += 1
        if self.frames % self.every == 0:
            self.samples.append((self.frames, time.perf_counter() - self.start, rss_mib()))
            if self.frames == self.every:
                print(f"{'frame':>7} {'seconds':>8} {'RSS MiB':>8}")
            print(f"{self.samples[-1][0]:>7} {self.samples[-1][1]:>8.1f} {self.samples[-1][2]:>8.1f}", flush=True)


def lines(n, names, seed):
    rng = np.random.default_rng(seed)
    for k in range(n):
        alpha = {name: round(float(v), 3) for name, v in zip(names, rng.uniform(-1.5, 1.5, len(names)))}
        yield json.dumps({"t": k / 25, "alpha": alpha})


def main(argv=None):
    args = create_parser().parse_args(argv)
    from render.video import VideoWriter
    from runtime.live.player import LineParser, StreamPlayer
    from talkinghead.playback import View

    print(machine_line() + " (before the run)")
    package, source = load_package(args.seed, args.texture_size)
    names = package.parameter_names
    view = View(size=(args.size, args.size), backend="egl")
    with tempfile.TemporaryDirectory() as folder, view.renderer(package) as renderer:
        parser = LineParser(names, [p.min for p in package.parameters], [p.max for p in package.parameters])
        player = StreamPlayer(renderer, parser, fps=25, paced=False)
        with VideoWriter(Path(folder) / "stream.mp4", fps=25, size=view.size, quiet=True) as video:
            sink = SamplingSink(video, args.every)
            stats = player.run(lines(args.frames, names, args.seed), sink)
        size_mib = (Path(folder) / "stream.mp4").stat().st_size / 2**20
    print(machine_line() + " (after the run)")
    print(f"mesh: {source}; {args.size}x{args.size}, 4x MSAA, as fast as possible, H.264 to a temporary MP4 "
          f"({size_mib:.1f} MiB); {stats.frames} frames")
    reference = [rss for frame, _, rss in sink.samples if frame >= args.warmup]
    if len(reference) >= 2:
        growth = (reference[-1] - reference[0]) / reference[0]
        peak = (max(reference) - reference[0]) / reference[0]
        print(f"RSS growth after warm-up ({args.warmup} frames): end {100 * growth:+.2f} %, peak {100 * peak:+.2f} % "
              f"(target <= 5 %: {'met' if max(growth, peak) <= 0.05 else 'not met'}); "
              f"{1000 * sink.samples[-1][1] / sink.samples[-1][0]:.1f} ms/frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
