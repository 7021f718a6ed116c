"""The GPU benchmark (benchmarks/gpu) end to end on this machine's EGL device.

``make_packages.py`` writes the two packages (small textures, to keep the test short) and
``run.py --quick`` measures them; the report must have every field filled, one case per
package x size x sample count the driver supports, and figures that agree with each other.
The benchmark creates its contexts through EGL, so these tests run on the EGL context only.
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from runtime.geometry import model
from runtime.package import load_package

# EGL only: the shared context fixture is asked for its EGL variant alone.
pytestmark = [pytest.mark.gl, pytest.mark.parametrize("gl_context", ["egl"], indirect=True)]

ROOT = Path(__file__).resolve().parents[2]
GPU = ROOT / "benchmarks" / "gpu"
SIZES = (512, 1024, 2048)
SAMPLES = (0, 4, 8)
TEXTURE_SIZE = 256


def _run(args, timeout):
    result = subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True, timeout=timeout,
                            cwd=ROOT, check=False)
    if result.returncode != 0:
        pytest.fail(f"{args[0]} exited {result.returncode}:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    return result.stdout


@pytest.fixture(scope="module")
def run(tmp_path_factory, gl_context):
    """(report dict, table text, packages folder) of one quick run."""
    packages = tmp_path_factory.mktemp("gpu_packages")
    _run([GPU / "make_packages.py", packages, "--texture-size", TEXTURE_SIZE], timeout=300)
    out = tmp_path_factory.mktemp("gpu_out")
    _run([GPU / "run.py", "--out", out, "--quick", "--packages", packages], timeout=900)
    return json.loads((out / "gpu.json").read_text()), (out / "gpu.txt").read_text(), packages


def _unfilled(value, where="report"):
    """Paths of every None, NaN/inf, empty string or empty container in a JSON value."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return [where]
    if isinstance(value, (str, list, dict)) and len(value) == 0:
        return [where]
    if isinstance(value, dict):
        return [p for key, item in value.items() for p in _unfilled(item, f"{where}.{key}")]
    if isinstance(value, list):
        return [p for i, item in enumerate(value) for p in _unfilled(item, f"{where}[{i}]")]
    return []


def test_every_field_of_the_report_is_filled(run):
    report, _, _ = run
    assert _unfilled(report) == []
    for key in ("settings", "device", "host", "packages", "frames", "batch", "stream"):
        assert report[key], key
    for key in ("gl_vendor", "gl_renderer", "gl_version", "egl_vendor", "egl_version", "nvidia_smi", "nvidia_driver"):
        assert isinstance(report["device"][key], str) and report["device"][key].strip(), key


def test_the_device_is_the_one_egl_gives(run, gl_context):
    report, _, _ = run
    device = report["device"]
    assert device["gl_renderer"] == gl_context.info["GL_RENDERER"]
    assert device["gl_max_samples"] == gl_context.max_samples
    assert device["software_renderer"] == ("llvmpipe" in device["gl_renderer"].lower())


def test_one_case_per_package_size_and_supported_sample_count(run):
    report, table, _ = run
    max_samples = report["device"]["gl_max_samples"]
    supported = [s for s in SAMPLES if s <= max_samples]
    assert report["settings"]["samples"] == supported
    if len(supported) < len(SAMPLES):
        assert f"GL_MAX_SAMPLES is {max_samples}" in report["settings"]["samples_note"]
    cases = [(c["package"], c["size"], c["samples"]) for c in report["frames"]]
    assert sorted(cases) == sorted(itertools.product(("linear7", "phantom"), SIZES, supported))
    table_rows = [line.split()[:3] for line in table.splitlines() if line.split()[:1] in (["phantom"], ["linear7"])]
    assert sorted((p, int(s), int(m)) for p, s, m in table_rows) == sorted(cases)


def test_frame_rates_and_ratios_agree(run):
    report, _, _ = run
    minimum = report["settings"]["min_frames_per_loop"]
    for case in report["frames"]:
        for key in ("render_fps", "bare_render_fps", "draw_fps", "bare_draw_fps", "draw_gpu_ms", "bare_draw_gpu_ms"):
            assert case[key] > 0, (case["package"], case["size"], case["samples"], key)
        assert case["ratio_render"] == pytest.approx(case["render_fps"] / case["bare_render_fps"])
        assert case["ratio_draw"] == pytest.approx(case["draw_fps"] / case["bare_draw_fps"])
        loops = {"ours_render", "ours_draw", "bare_render", "bare_draw"}
        assert set(case["frames_timed"]) == set(case["cpu_ms"]) == loops
        assert min(case["frames_timed"].values()) >= minimum
        assert min(case["cpu_ms"].values()) > 0
        assert case["texture_blending"] in ("per_texel", "per_fragment")


def test_the_packages_are_the_phantom_and_a_seven_texture_linear_model(run):
    report, _, packages = run
    phantom, linear7 = report["packages"]["phantom"], report["packages"]["linear7"]
    assert (phantom["textures"], phantom["texture_mode"], phantom["texture_dtype"]) == (3, "convex", "uint8")
    assert (linear7["textures"], linear7["texture_mode"], linear7["texture_dtype"]) == (7, "linear", "float16")
    assert phantom["texture_size"] == linear7["texture_size"] == f"{TEXTURE_SIZE}x{TEXTURE_SIZE}"
    assert phantom["vertices"] == linear7["vertices"] and phantom["faces"] == linear7["faces"]
    for name, described in report["packages"].items():
        assert described["bytes"] == (packages / described["file"]).stat().st_size, name


def test_the_linear_model_fits_the_phantom_and_varies_over_the_skin(run):
    _, _, packages = run
    phantom = load_package(packages / "phantom.cpkg")
    linear = load_package(packages / "linear7.cpkg")
    np.testing.assert_array_equal(linear.textures.weights, np.eye(7))
    images = linear.textures.images.astype(np.float64)
    # At alpha = 0 every shading field is 1: T0 is the least-squares fit of the key blend there.
    rest = model.blend_textures(phantom.textures.images,
                                model.texture_weights(phantom.textures.weights, np.zeros(6), "convex"))
    assert np.abs(images[0] - rest).mean() < 0.005
    skin = images[0].mean(axis=2) > 0.05
    for k in range(1, 7):
        # Every delta varies over most of the skin: all seven layers matter at most texels.
        assert (np.abs(images[k]).max(axis=2)[skin] > 1e-3).mean() > 0.7, k


def test_batch_and_stream_sections(run):
    report, _, _ = run
    counts = [b["renderers"] for b in report["batch"]]
    assert counts == [1, 2, 4, 8]
    assert report["batch"][0]["vs_one"] == pytest.approx(1.0)
    for b in report["batch"]:
        assert b["fps_per_renderer"] == pytest.approx(b["fps_total"] / b["renderers"])
        assert b["frames"] >= b["renderers"] * report["settings"]["min_frames_per_loop"]
    streams = {s["mode"]: s for s in report["stream"]}
    assert set(streams) == {"fast", "paced"}
    fast = streams["fast"]
    # As fast as possible, one line in flight: every line gets its own frame, none dropped,
    # and a frame's latency is at least its render time.
    assert fast["frames"] == fast["lines"] and fast["dropped"] == 0
    assert fast["latency"]["median_ms"] >= fast["render"]["median_ms"]
    for s in streams.values():
        lat = s["latency"]
        assert 0 < lat["median_ms"] <= lat["p90_ms"] <= lat["p99_ms"] <= lat["max_ms"]
