"""What the phantom's eyes cost a frame, blinking and looking about as ``say`` makes them.

Frame time of the phantom with its eyes (``phantom_package(eyes=True)``, the default) against the
same phantom without them (``eyes=False``), at 512x512, in one run: two renderers timed in
interleaved blocks so both share the machine's load; each block renders the same track (a new
alpha every frame, the eye channels of :func:`runtime.lipsync.blinks.eye_motion` at 25 fps).
The ratio is without / with per block (median of the blocks; 1.0: free).

Usage::

    python benchmarks/eyes.py [--frames 30] [--rounds 7]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import machine_line

from conformation.phantom.head import phantom_package
from runtime.lipsync.blinks import eye_motion
from runtime.pose import EYE_CHANNELS
from runtime.renderer import Renderer


def create_parser():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=30, help="frames per timed block (default 30)")
    parser.add_argument("--rounds", type=int, default=7, help="timed blocks per renderer, interleaved (default 7)")
    parser.add_argument("--size", type=int, default=512, help="square image size (default 512)")
    return parser


def main(argv=None):
    args = create_parser().parse_args(argv)
    packages = {flag: phantom_package(0, texture_size=512, eyes=flag) for flag in (True, False)}
    rng = np.random.default_rng(0)
    track = np.clip(rng.standard_normal((args.frames, 6)), -2.5, 2.5)
    # Blinks at a higher rate than speech has them (every frame counts): seconds scaled 10x.
    motion = eye_motion(np.arange(args.frames) / 2.5, seed=0)
    eyes = [{name: float(motion[name][k]) for name in EYE_CHANNELS} for k in range(args.frames)]
    out = np.empty((args.size, args.size, 3), np.uint8)
    times = {True: [], False: []}
    renderers = {flag: Renderer(packages[flag], size=(args.size, args.size)) for flag in (True, False)}
    try:
        for renderer in renderers.values():
            for alpha, eye in zip(track[:3], eyes[:3]):
                renderer.render(alpha, out=out, eyes=eye)
        for _ in range(args.rounds):
            for flag, renderer in renderers.items():
                start = time.perf_counter()
                for alpha, eye in zip(track, eyes):
                    renderer.render(alpha, out=out, eyes=eye)
                times[flag].append((time.perf_counter() - start) / args.frames * 1e3)
    finally:
        for renderer in renderers.values():
            renderer.release()
    with_ms, without_ms = np.array(times[True]), np.array(times[False])
    faces = sum(len(o.faces) for o in packages[True].organs) - sum(len(o.faces) for o in packages[False].organs)
    print(machine_line())
    print(f"eyes: {faces} triangles; frame {np.median(with_ms):.2f} ms with, {np.median(without_ms):.2f} ms without "
          f"({args.size}x{args.size}); ratio without / with {np.median(without_ms / with_ms):.3f} "
          f"(median of {args.rounds} interleaved blocks of {args.frames} frames)")


if __name__ == "__main__":
    main()
