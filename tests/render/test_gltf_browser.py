"""The exported GLB passes the Khronos validator and three.js draws it in headless Chromium.

Needs node (the validator, ``npm install --prefix examples/threejs``) and chromium; each test
skips with the reason when its program is absent.
"""

import functools
import http.server
import json
import shutil
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.render

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "threejs"
BACKGROUND = np.array([0x20, 0x24, 0x28])


@pytest.fixture(scope="module")
def speaker(tmp_path_factory):
    from conformation.phantom.head import phantom_package
    from render.gltf import write_glb
    from runtime.lipsync.coarticulation import sentence_track

    path = tmp_path_factory.mktemp("glb") / "speaker.glb"
    write_glb(phantom_package(0, texture_size=128, n_samples=40), path, track=sentence_track("demo"))
    return path


def _node_modules(name):
    if shutil.which("node") is None:
        pytest.skip("node is not installed (CI installs Node.js 20)")
    if not (EXAMPLE / "node_modules" / name).is_dir():
        pytest.fail(f"{name} is not installed: run `npm install --prefix {EXAMPLE.relative_to(ROOT)}`")


def test_khronos_validator_finds_no_errors(speaker):
    _node_modules("gltf-validator")
    run = subprocess.run(["node", str(EXAMPLE / "validate.mjs"), str(speaker)], capture_output=True,
                         text=True, timeout=120)
    report = json.loads(run.stdout)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert run.returncode == 0
    info = report["info"]
    assert info["hasMorphTargets"] and info["hasTextures"] and info["animationCount"] == 1


def test_khronos_validator_accepts_the_head_pose_animation(tmp_path):
    _node_modules("gltf-validator")
    from conformation.phantom.head import phantom_package
    from render.gltf import write_glb
    from runtime.tracks import Track

    t = np.linspace(0, 2, 11)
    head = np.stack([10 * np.sin(3 * t), 20 * np.sin(2 * t), 5 * t, 3 * t, 0 * t, -2 * t], axis=1)
    track = Track(t, np.concatenate([np.sin(4 * t)[:, None], head], axis=1),
                  ("jaw_open", "head_pitch", "head_yaw", "head_roll", "head_x", "head_y", "head_z"))
    path = tmp_path / "head.glb"
    write_glb(phantom_package(0, texture_size=32, n_samples=40), path, track=track)
    run = subprocess.run(["node", str(EXAMPLE / "validate.mjs"), str(path)], capture_output=True, text=True,
                         timeout=120)
    report = json.loads(run.stdout)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"]
    assert run.returncode == 0 and report["info"]["animationCount"] == 1


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    pytest.skip("chromium is not installed (CI: apt-get install -y chromium)")


class _Handler(http.server.SimpleHTTPRequestHandler):
    glb = None

    def translate_path(self, path):
        if path.split("?")[0] == "/test.glb":
            return str(self.glb)
        return super().translate_path(path)

    def log_message(self, *args):
        pass


def _screenshot(chromium, url, out, profile):
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
             "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={profile}", f"--screenshot={out}", "--window-size=512,512",
             "--virtual-time-budget=15000", url]
    return subprocess.run([chromium, *flags], capture_output=True, text=True, timeout=180)


def test_threejs_page_draws_the_head(speaker, tmp_path):
    chromium = _chromium()
    _node_modules("three")
    from render.images import read_image

    handler = type("H", (_Handler,), {"glb": speaker})
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(handler, directory=str(EXAMPLE)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        port = server.server_address[1]
        shots = {}
        for label, src in (("head", "test.glb"), ("missing", "absent.glb")):
            out = tmp_path / f"{label}.png"
            run = _screenshot(chromium, f"http://127.0.0.1:{port}/index.html?src={src}&t=1.0", out,
                              tmp_path / f"profile-{label}")
            assert out.is_file(), run.stderr[-2000:]
            shots[label] = np.asarray(read_image(out))[..., :3].astype(float)
            if shots[label].max() <= 1.0:
                shots[label] = shots[label] * 255
    finally:
        server.shutdown()
        server.server_close()
    # Without a head the page is background only: the check below can fail.
    differs = {k: np.mean(np.abs(v - BACKGROUND).max(axis=-1) > 24) for k, v in shots.items()}
    assert differs["missing"] < 0.01
    assert differs["head"] > 0.05, differs
    # a textured, lit head: many distinct colours, not one flat silhouette
    head = shots["head"][np.abs(shots["head"] - BACKGROUND).max(axis=-1) > 24]
    assert head.std(axis=0).max() > 10
