"""The GPU measurement: one command that writes ``OUT/gpu.json`` and ``OUT/gpu.txt``.

Usage::

    python benchmarks/gpu/run.py --out OUT [--quick] [--packages DIR]

Needs numpy, moderngl and glcontext (and an EGL driver) only, so it runs from the bundle that
``benchmarks/gpu/bundle.sh`` makes. It measures, on the first hardware EGL device (see
``probe.choose_device``):

1. frames per second for 512², 1024², 2048² at MSAA 0 / 4 / 8, for the phantom (three uint8
   key textures, ``convex``) and a 7-texture ``linear`` package: ``Renderer.render`` with
   read-back, ``Renderer.draw`` into a host framebuffer without read-back, and a bare moderngl
   loop drawing the same mesh each way (``loops.py``); ours / bare per pair, and the GPU time
   of a drawn frame;
2. batch throughput of 1, 2, 4, 8 renderers (own contexts) in one process (``throughput.py``);
3. the latency of one streamed frame through ``runtime.live.player.StreamPlayer``, as fast as
   possible and paced at 25 fps (``throughput.py``).

Sample counts above the driver's GL_MAX_SAMPLES (llvmpipe: 4) are left out and said so in
``settings.samples_note``. ``--quick`` times a few frames of every case (the tests run it on
llvmpipe); the full run (about 3 minutes on a GPU, well inside 8) times each case for
``--seconds``. Without ``--packages`` the two packages are read from (or, with the builder's
dependencies installed, built into) ``OUT/packages``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
import time
from pathlib import Path

import loops
import probe
import throughput
from runtime.atomic import atomic_path
from runtime.package import load_package

SCHEMA = "talkinghead-gpu-benchmark"
SCHEMA_VERSION = 1
PACKAGE_FILES = {"phantom": "phantom.cpkg", "linear7": "linear7.cpkg"}


def create_parser():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for gpu.json and gpu.txt")
    parser.add_argument("--quick", action="store_true", help="a few frames of every case (for tests, llvmpipe)")
    parser.add_argument("--packages", type=Path, help="folder with phantom.cpkg and linear7.cpkg (default OUT/packages)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[512, 1024, 2048], help="square sizes (default 512 1024 2048)")
    parser.add_argument("--samples", type=int, nargs="+", default=[0, 4, 8], help="MSAA sample counts (default 0 4 8)")
    parser.add_argument("--seconds", type=float, help="timed seconds per loop and case (default 1.5; --quick 0)")
    parser.add_argument("--batch", type=int, nargs="+", default=[2, 4, 8], help="renderer counts (default 2 4 8)")
    parser.add_argument("--device-index", type=int, help="EGL device (default: the first that is not llvmpipe)")
    parser.add_argument("--seed", type=int, default=0)
    return parser


def settings_of(args, max_samples):
    """Counts and durations of this run (quick or full), as the JSON's ``settings``."""
    quick = args.quick
    samples = sorted(set(args.samples))
    run_samples = [s for s in samples if s <= max_samples]
    left_out = [s for s in samples if s > max_samples]
    note = (f"MSAA {', '.join(map(str, left_out))} left out: GL_MAX_SAMPLES is {max_samples}" if left_out
            else f"every requested sample count runs (GL_MAX_SAMPLES {max_samples})")
    return {
        "mode": "quick" if quick else "full",
        "sizes": sorted(set(args.sizes)),
        "samples_requested": samples,
        "samples": run_samples,
        "samples_note": note,
        "seconds_per_loop": args.seconds if args.seconds is not None else (0.0 if quick else 1.5),
        "min_frames_per_loop": 2 if quick else 4,
        "rounds": 2 if quick else 3,
        "warmup_frames": 1 if quick else 3,
        "frames_in_flight": loops.FRAMES_IN_FLIGHT,
        "batch_renderers": sorted(set(args.batch) | {1}),
        "batch_seconds": 0.0 if quick else 2.0,
        "batch_size": 512,
        "batch_samples": min(4, max_samples),
        "stream_seconds": 1.0 if quick else 6.0,
        "stream_size": 512,
        "stream_samples": min(4, max_samples),
        "seed": args.seed,
    }


def find_packages(args):
    """Paths of the two packages, building them when they are absent and ``--packages`` was not given."""
    folder = args.packages or args.out / "packages"
    paths = {name: folder / file for name, file in PACKAGE_FILES.items()}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing and args.packages is not None:
        raise SystemExit(f"run.py: --packages {folder}: missing {', '.join(missing)} (make them with "
                         f"python benchmarks/gpu/make_packages.py {folder})")
    if missing:
        try:
            import make_packages
        except ImportError as error:
            raise SystemExit(f"run.py: no packages in {folder} and they cannot be built here ({error}); "
                             "pass --packages with the bundle's packages folder") from None
        print(f"building the packages into {folder} ...", flush=True)
        make_packages.build_packages(folder, seed=args.seed)
    return paths


def describe_package(path, package):
    textures = package.textures
    return {
        "file": path.name,
        "bytes": path.stat().st_size,
        "speaker": package.speaker,
        "vertices": package.n_vertices,
        "faces": int(len(package.faces)),
        "parameters": package.n_parameters,
        "textures": 0 if textures is None else int(textures.images.shape[0]),
        "texture_mode": "none" if textures is None else textures.mode,
        "texture_size": "none" if textures is None else f"{textures.images.shape[2]}x{textures.images.shape[1]}",
        "texture_dtype": "none" if textures is None else str(textures.images.dtype),
    }


def frame_case(name, package, size, samples, settings, track):
    """One (package, size, samples) case: the four loops timed together."""
    case_loops = loops.make_loops(package, size, samples)
    try:
        blending = case_loops[0].renderer.texture_blending
        results = loops.measure(case_loops, track, warmup=settings["warmup_frames"], rounds=settings["rounds"],
                                seconds=settings["seconds_per_loop"], min_frames=settings["min_frames_per_loop"])
    finally:
        for loop in case_loops:
            loop.release()
    return {
        "package": name, "size": size, "samples": samples, "texture_blending": blending,
        "render_fps": results["ours_render"]["fps"], "bare_render_fps": results["bare_render"]["fps"],
        "ratio_render": results["ours_render"]["fps"] / results["bare_render"]["fps"],
        "draw_fps": results["ours_draw"]["fps"], "bare_draw_fps": results["bare_draw"]["fps"],
        "ratio_draw": results["ours_draw"]["fps"] / results["bare_draw"]["fps"],
        "draw_gpu_ms": results["ours_draw"]["gpu_ms"], "bare_draw_gpu_ms": results["bare_draw"]["gpu_ms"],
        "cpu_ms": {loop: results[loop]["cpu_ms"] for loop in results},
        "frames_timed": {loop: results[loop]["frames"] for loop in results},
    }


def table(report):
    """The short text table of a report."""
    device, settings = report["device"], report["settings"]
    lines = [
        f"device: {device['gl_renderer']} | GL {device['gl_version']} | EGL {device['egl_vendor']} {device['egl_version']}",
        f"nvidia-smi: {device['nvidia_smi']}",
        f"host: Python {report['host']['python']}, numpy {report['host']['numpy']}, moderngl "
        f"{report['host']['moderngl']}; {report['host']['cpu_count']} CPUs; {settings['mode']} run, "
        f"{report['wall_s']:.0f} s; {settings['samples_note']}",
        "",
        "frames/s: render = Renderer.render with read-back, draw = Renderer.draw into a host framebuffer;",
        "bare = a moderngl loop drawing the same mesh (static buffer, one texture); per drawn frame:",
        "gpu = GPU ms (timer query), cpu = the process's CPU ms (all threads)",
        f"{'package':<8} {'size':>5} {'msaa':>4} {'blend':<12} {'render':>8} {'bare':>8} {'ours/bare':>9} |"
        f" {'draw':>8} {'bare':>8} {'ours/bare':>9} | {'gpu ours':>8} {'bare':>6} | {'cpu ours':>8} {'bare':>6}",
    ]
    for c in report["frames"]:
        lines.append(
            f"{c['package']:<8} {c['size']:>5} {c['samples']:>4} {c['texture_blending']:<12} {c['render_fps']:>8.1f}"
            f" {c['bare_render_fps']:>8.1f} {c['ratio_render']:>9.2f} | {c['draw_fps']:>8.1f} {c['bare_draw_fps']:>8.1f}"
            f" {c['ratio_draw']:>9.2f} | {c['draw_gpu_ms']:>8.2f} {c['bare_draw_gpu_ms']:>6.2f} |"
            f" {c['cpu_ms']['ours_draw']:>8.2f} {c['cpu_ms']['bare_draw']:>6.2f}")
    lines += ["", f"batch: N renderers (own contexts) rendering in turn, phantom {settings['batch_size']}², "
                  f"MSAA {settings['batch_samples']}, read-back",
              f"{'N':>3} {'total fps':>10} {'per renderer':>13} {'vs one':>7}"]
    for b in report["batch"]:
        lines.append(f"{b['renderers']:>3} {b['fps_total']:>10.1f} {b['fps_per_renderer']:>13.1f} {b['vs_one']:>7.2f}")
    lines += ["", f"stream: StreamPlayer, phantom {settings['stream_size']}², MSAA {settings['stream_samples']}, "
                  "lines at 25 Hz; latency = line read -> frame ready (ms)",
              f"{'mode':<6} {'median':>7} {'p90':>7} {'p99':>7} {'max':>7} | render {'median':>7} {'p99':>7} | frames dropped"]
    for s in report["stream"]:
        lat, ren = s["latency"], s["render"]
        lines.append(f"{s['mode']:<6} {lat['median_ms']:>7.1f} {lat['p90_ms']:>7.1f} {lat['p99_ms']:>7.1f}"
                     f" {lat['max_ms']:>7.1f} | render {ren['median_ms']:>7.1f} {ren['p99_ms']:>7.1f} |"
                     f" {s['frames']:>6} {s['dropped']:>7}")
    return "\n".join(lines) + "\n"


def _check_filled(value, where="report"):
    """Raise if any field is None, NaN/inf, an empty string or an empty container."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        raise RuntimeError(f"{where} is not filled: {value!r}")
    if isinstance(value, (str, list, dict)) and len(value) == 0:
        raise RuntimeError(f"{where} is empty")
    if isinstance(value, dict):
        for key, item in value.items():
            _check_filled(item, f"{where}.{key}")
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _check_filled(item, f"{where}[{i}]")


def main(argv=None):
    args = create_parser().parse_args(argv)
    started = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    index, devices = probe.choose_device(args.device_index)
    device = probe.device_strings(index, devices)
    print(f"device {index}: {device['gl_renderer']} ({device['gl_version']})", flush=True)
    if device["software_renderer"] and not device["nvidia_smi"].startswith("not available"):
        print("warning: nvidia-smi sees a GPU but EGL gives a software renderer: see the README's GPU section",
              file=sys.stderr, flush=True)
    settings = settings_of(args, device["gl_max_samples"])
    paths = find_packages(args)
    packages = {name: load_package(path) for name, path in paths.items()}
    report = {
        "schema": SCHEMA, "schema_version": SCHEMA_VERSION,
        "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": " ".join(sys.argv), "wall_s": 0.0, "settings": settings, "device": device,
        "host": probe.host_strings(),
        "packages": {name: describe_package(paths[name], package) for name, package in packages.items()},
        "frames": [], "batch": [], "stream": [],
    }
    track = loops.Track(packages["phantom"].n_parameters, args.seed)
    for name, package in packages.items():
        for size in settings["sizes"]:
            for samples in settings["samples"]:
                case = frame_case(name, package, size, samples, settings, track)
                report["frames"].append(case)
                print(f"{name} {size} msaa {samples}: render {case['render_fps']:.1f} fps (ours/bare "
                      f"{case['ratio_render']:.2f}), draw {case['draw_fps']:.1f} fps (ours/bare {case['ratio_draw']:.2f})",
                      flush=True)
    report["batch"] = throughput.batch(
        packages["phantom"], settings["batch_renderers"], track, size=settings["batch_size"],
        samples=settings["batch_samples"], seconds=settings["batch_seconds"], warmup=settings["warmup_frames"],
        min_rounds=settings["min_frames_per_loop"])
    for mode in ("fast", "paced"):
        report["stream"].append(throughput.stream_latency(
            packages["phantom"], mode=mode, size=settings["stream_size"], samples=settings["stream_samples"],
            seconds=settings["stream_seconds"], seed=args.seed))
    report["wall_s"] = time.perf_counter() - started
    _check_filled(report)
    text = table(report)
    with atomic_path(args.out / "gpu.json") as tmp:
        tmp.write_text(json.dumps(report, indent=1) + "\n")
    with atomic_path(args.out / "gpu.txt") as tmp:
        tmp.write_text(text)
    print(text, end="")
    print(f"wrote {args.out / 'gpu.json'} and {args.out / 'gpu.txt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
