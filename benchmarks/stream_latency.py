"""Streaming latency: a JSON line read -> its frame ready, StreamPlayer in paced mode.

A producer thread writes ``{"t": ..., "alpha": {...}}`` lines at 25 Hz (on an absolute
schedule, so it does not drift) into a queue that the player reads as its line source; the
player renders each frame into its preallocated image and hands it to a sink that keeps
nothing. Latency = frame ready - line read (``StreamStats.latencies``, the reader thread
stamps each line as it parses it). Each frame's render time (``Renderer.render``, timed
inside the same run) is printed beside it: it is the floor of the latency.

Targets at 512x512: median <= 15 ms, p99 <= 40 ms.

Usage::

    python benchmarks/stream_latency.py --size 512 --seconds 10
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import threading
import time

import numpy as np
from _common import load_package, machine_line


def create_parser():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=512, help="square image size (default 512)")
    parser.add_argument("--seconds", type=float, default=10.0, help="stream length (default 10)")
    parser.add_argument("--rate", type=float, default=25.0, help="producer lines/s and player fps (default 25)")
    parser.add_argument("--texture-size", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=0)
    return parser


class NullSink:
    """Accepts frames and keeps nothing (the frame is ready once rendered and read back)."""

    def write(self, image):
        pass


class TimedRenderer:
    """The renderer, with the wall time of every render call recorded (ms)."""

    def __init__(self, renderer):
        self.renderer = renderer
        self.size, self.components = renderer.size, renderer.components
        self.times = []

    def render(self, alpha, *, out=None):
        start = time.perf_counter()
        image = self.renderer.render(alpha, out=out)
        self.times.append(1000 * (time.perf_counter() - start))
        return image


def producer(lines, names, n_lines, rate, seed):
    """Put n_lines JSON lines on the queue at `rate` Hz, then None."""
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    for k in range(n_lines):
        delay = start + k / rate - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        alpha = {name: round(float(v), 3) for name, v in zip(names, rng.uniform(-1.5, 1.5, len(names)))}
        lines.put(json.dumps({"t": k / rate, "alpha": alpha}))
    lines.put(None)


def queue_lines(lines):
    while True:
        line = lines.get()
        if line is None:
            return
        yield line


def main(argv=None):
    args = create_parser().parse_args(argv)
    from runtime.live.player import LineParser, StreamPlayer
    from talkinghead.playback import View

    print(machine_line() + " (before the run)")
    package, source = load_package(args.seed, args.texture_size)
    names = package.parameter_names
    n_lines = int(round(args.seconds * args.rate))
    view = View(size=(args.size, args.size), backend="egl")
    with view.renderer(package) as renderer:
        renderer.render(np.zeros(len(names)))  # warm-up: shader compilation, first upload
        parser = LineParser(names, [p.min for p in package.parameters], [p.max for p in package.parameters])
        timed = TimedRenderer(renderer)
        player = StreamPlayer(timed, parser, fps=args.rate, paced=True)
        lines = queue.Queue()
        thread = threading.Thread(target=producer, args=(lines, names, n_lines, args.rate, args.seed), daemon=True)
        thread.start()
        stats = player.run(queue_lines(lines), NullSink())
        thread.join()
        render_ms = timed.times
    latency = 1000 * np.asarray(stats.latencies)
    print(machine_line() + " (after the run)")
    print(f"mesh: {source}; {args.size}x{args.size}, 4x MSAA; producer {args.rate:g} lines/s for {args.seconds:g} s; "
          f"player paced at {args.rate:g} fps")
    print(f"lines {stats.lines}, frames {stats.frames}, dropped {stats.dropped}, lines shown {len(latency)}")
    print(f"{'':>22} {'median':>7} {'p90':>7} {'p99':>7} {'max':>7}   (ms)")
    for name, values in (("latency line->frame", latency), ("render (in the run)", np.asarray(render_ms))):
        p50, p90, p99 = np.percentile(values, [50, 90, 99])
        print(f"{name:>22} {p50:>7.1f} {p90:>7.1f} {p99:>7.1f} {values.max():>7.1f}")
    p50, p99 = np.percentile(latency, [50, 99])
    print(f"median latency / render median = {p50 / np.median(render_ms):.2f}; "
          f"targets: median <= 15 ms ({'met' if p50 <= 15 else 'not met'}), p99 <= 40 ms ({'met' if p99 <= 40 else 'not met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
