"""Batch throughput of several renderers in one process, and the latency of a streamed frame.

- :func:`batch`: N renderers, each on its own EGL context, rendering in turn on one thread
  (``Renderer.render`` with read-back, a new alpha each frame): total frames per second, per
  renderer, and against one renderer timed in the same run. moderngl holds the GIL in every
  GL call, so threads would not overlap anything: one thread issuing for all is the batch a
  Python process can run.
- :func:`stream_latency`: ``runtime.live.player.StreamPlayer`` fed JSON lines at up to 25 Hz by a
  producer thread. ``fast`` mode (as fast as possible) renders each frame as soon as its line
  is parsed, and the producer sends a line only once the previous line's frame is out, so no
  line waits behind another: latency = parse + queue hand-over + render + read-back, the
  latency of one streamed frame. ``paced`` mode is the live player fed at 25 Hz whatever it
  does: frame k is shown at its due time on the wall clock, so a line also waits for the next
  due time (up to one frame period), and a renderer slower than the period drops frames.
"""

from __future__ import annotations

import json
import queue
import threading
import time

import numpy as np

from runtime.live.player import LineParser, StreamPlayer
from runtime.renderer import Renderer


def batch(package, counts, track, *, size, samples, seconds, warmup, min_rounds):
    """Total frames per second of N renderers rendering in turn, for each N of ``counts``.

    Parameters
    ----------
    package : runtime.package.ConformationPackage
    counts : sequence of int
        Renderer counts; 1 is always measured too (the reference of ``vs_one``).
    track : loops.Track
    size, samples : int
    seconds : float
        Timed seconds per count.
    warmup : int
        Untimed frames per renderer.
    min_rounds : int
        Timed rounds (one frame from every renderer each) at least.

    Returns
    -------
    list of dict
        ``{"renderers", "fps_total", "fps_per_renderer", "vs_one", "frames"}`` per count, in
        increasing order; ``vs_one`` = fps_total / fps_total of one renderer.
    """
    counts = sorted(set(counts) | {1})
    results = []
    reference = None
    renderers = []
    try:
        # The largest count's renderers, made once; each count times the first N of them.
        for _ in range(counts[-1]):
            renderers.append(Renderer(package, size=(size, size), samples=samples, backend="egl"))
        outs = [np.empty((size, size, r.components), np.uint8) for r in renderers]
        for _ in range(warmup):
            for renderer, out in zip(renderers, outs):
                renderer.render(track.next(), out=out)
        for count in counts:
            group = list(zip(renderers[:count], outs[:count]))
            rounds = 0
            start = time.perf_counter()
            while rounds < min_rounds or time.perf_counter() - start < seconds:
                for renderer, out in group:
                    renderer.render(track.next(), out=out)
                rounds += 1
            fps = rounds * count / (time.perf_counter() - start)
            reference = fps if count == 1 else reference
            results.append({"renderers": count, "fps_total": fps, "fps_per_renderer": fps / count,
                            "vs_one": fps / reference, "frames": rounds * count})
    finally:
        for renderer in renderers:
            renderer.release()
    return results


class _NullSink:
    """Takes frames and keeps nothing (a frame is ready once rendered and read back); sets
    ``written`` after each frame, for a producer that waits for it."""

    def __init__(self):
        self.written = threading.Event()

    def write(self, image):
        self.written.set()


class _TimedRenderer:
    """A renderer whose render calls are timed (ms); StreamPlayer needs size, components, render."""

    def __init__(self, renderer):
        self.renderer = renderer
        self.size, self.components = renderer.size, renderer.components
        self.times = []

    def render(self, alpha, *, out=None):
        start = time.perf_counter()
        image = self.renderer.render(alpha, out=out)
        self.times.append(1000.0 * (time.perf_counter() - start))
        return image


def _produce(lines, names, n_lines, rate, seed, written=None):
    """Put n_lines JSON lines on the queue at ``rate`` Hz at most, then None.

    Line k is due at ``start + k / rate`` (an absolute schedule, so it does not drift). With
    ``written`` (an Event the sink sets), each line after the first also waits until the frame
    of the line before is out, and the schedule restarts from then.
    """
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    for k in range(n_lines):
        if written is not None and k > 0:
            written.wait(timeout=10.0)
            written.clear()
            start = max(start, time.perf_counter() - k / rate)
        delay = start + k / rate - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        alpha = {name: round(float(v), 3) for name, v in zip(names, rng.uniform(-1.5, 1.5, len(names)))}
        lines.put(json.dumps({"t": k / rate, "alpha": alpha}))
    lines.put(None)


def _lines_from(lines):
    while True:
        line = lines.get()
        if line is None:
            return
        yield line


def _percentiles(values_ms):
    values = np.asarray(values_ms, dtype=np.float64)
    p50, p90, p99 = np.percentile(values, [50, 90, 99])
    return {"median_ms": float(p50), "p90_ms": float(p90), "p99_ms": float(p99), "max_ms": float(values.max())}


def stream_latency(package, *, mode, size, samples, seconds, rate=25.0, seed=0):
    """Latency of streamed frames through StreamPlayer (see the module docstring).

    Parameters
    ----------
    package : runtime.package.ConformationPackage
    mode : {'fast', 'paced'}
    size, samples : int
    seconds : float
        Stream length.
    rate : float
        Producer lines per second and player frames per second.
    seed : int

    Returns
    -------
    dict
        ``mode``, ``lines``, ``frames``, ``dropped``, ``latency`` and ``render`` (each
        ``median_ms``, ``p90_ms``, ``p99_ms``, ``max_ms``).
    """
    names = package.parameter_names
    n_lines = max(2, int(round(seconds * rate)))
    with Renderer(package, size=(size, size), samples=samples, backend="egl") as renderer:
        renderer.render(np.zeros(len(names)))  # shaders compiled, first upload done
        parser = LineParser(names, [p.min for p in package.parameters], [p.max for p in package.parameters])
        timed = _TimedRenderer(renderer)
        player = StreamPlayer(timed, parser, fps=rate, paced=(mode == "paced"))
        lines = queue.Queue()
        sink = _NullSink()
        closed_loop = sink.written if mode == "fast" else None
        producer = threading.Thread(target=_produce, args=(lines, names, n_lines, rate, seed, closed_loop),
                                    daemon=True)
        producer.start()
        stats = player.run(_lines_from(lines), sink)
        producer.join()
    return {"mode": mode, "rate_hz": rate, "lines": stats.lines, "frames": stats.frames,
            "dropped": stats.dropped, "latency": _percentiles(1000.0 * np.asarray(stats.latencies)),
            "render": _percentiles(timed.times)}
