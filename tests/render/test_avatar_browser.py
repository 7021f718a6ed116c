"""``export --avatar``: the user's GLB with an animation of its own morph targets passes the
Khronos validator, and three.js reads the influences back by name (and the head's turn) at two
frames. Needs node with examples/threejs's npm packages and chromium; skips when absent."""

import functools
import http.server
import json
import re
import subprocess
import threading

import numpy as np
import pytest

from runtime.package import Calibration
from runtime.rigs.solve import weights_from_alpha
from runtime.tracks.timeline import Track

from .test_gltf_browser import EXAMPLE, _chromium, _node_modules
from ..unit.test_avatar import small_rig
from ..unit.test_package import make_package

pytestmark = pytest.mark.render


def calibrated():
    """A package calibrated (normal = I) so that jawOpen = 0.1 + 0.2 jaw_open, mouthSmileLeft = 0.3 lip_round."""
    package = make_package()
    p = package.n_parameters
    rhs = np.zeros((2, p + 1))
    rhs[0, 0], rhs[0, 1], rhs[1, 2] = 0.1, 0.2, 0.3
    package.calibration = Calibration(scheme="arkit", names=["jawOpen", "mouthSmileLeft"], rig={}, method="performance",
                                      shapes=np.zeros((2, package.n_vertices, 3), np.float32), normal=np.eye(2), rhs=rhs,
                                      inverse=np.zeros((p, 3)), fit={"rotation": np.eye(3).tolist()})
    return package


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from render.avatar import export_avatar

    folder = tmp_path_factory.mktemp("avatar")
    rig, _ = small_rig(folder)                   # targets jawOpen, mouthSmile_L (Face Cap's spelling)
    t = np.array([0.0, 0.5, 1.0, 1.5])
    track = Track(t, np.stack([[0.0, 1.0, 2.0, 4.5], [0.0, 1.0, 3.0, 2.0], [0, 0, 0, 0], [0.0, 10.0, 20.0, 0.0]], axis=1),
                  ("jaw_open", "lip_round", "lip_open", "head_yaw"))
    package = calibrated()
    out = folder / "out.glb"
    export_avatar(package, track, rig, out)
    expected = weights_from_alpha(package.calibration, np.c_[track.values[:, :3], np.zeros((4, 3))])
    return out, expected


def test_validator_accepts_the_avatar(exported):
    _node_modules("gltf-validator")
    out, _ = exported
    run = subprocess.run(["node", str(EXAMPLE / "validate.mjs"), str(out)], capture_output=True, text=True, timeout=120)
    report = json.loads(run.stdout)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert run.returncode == 0 and report["info"]["animationCount"] == 1 and report["info"]["hasMorphTargets"]


class _Handler(http.server.SimpleHTTPRequestHandler):
    glb = None

    def translate_path(self, path):
        return str(self.glb) if path.split("?")[0] == "/test.glb" else super().translate_path(path)

    def log_message(self, *args):
        pass


def test_threejs_reads_the_influences_by_name(exported, tmp_path):
    chromium = _chromium()
    _node_modules("three")
    out, expected = exported
    handler = type("H", (_Handler,), {"glb": out})
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(handler, directory=str(EXAMPLE)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/avatar.html?src=test.glb&t=0.5,1.5"
        run = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                              "--disable-background-networking", "--disable-component-update", "--disable-sync",
                              f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=15000", "--dump-dom", url],
                             capture_output=True, text=True, timeout=180)
    finally:
        server.shutdown()
        server.server_close()
    found = re.search(r'<pre id="out">(\{.*?\})</pre>', run.stdout)
    assert found, run.stdout[-2000:] + run.stderr[-2000:]
    result = json.loads(found.group(1))
    assert result["clip"] == "talkinghead"
    for frame, row in zip(result["frames"], (1, 3)):
        morphs = frame["morphs"]["face"]
        assert morphs["jawOpen"] == pytest.approx(expected[row, 0], abs=1e-6)
        assert morphs["mouthSmile_L"] == pytest.approx(expected[row, 1], abs=1e-6)
    # head_yaw 10 degrees at t = 0.5 turns the mesh's parent (the root node) about +y; 0 at 1.5
    q = np.array(result["frames"][0]["nodes"]["root"])
    np.testing.assert_allclose(q, [0, np.sin(np.radians(5)), 0, np.cos(np.radians(5))], atol=1e-6)
    np.testing.assert_allclose(result["frames"][1]["nodes"]["root"], [0, 0, 0, 1], atol=1e-6)


def test_our_speaker_with_the_arkit_shapes_passes_the_validator(tmp_path):
    _node_modules("gltf-validator")
    from render.avatar import morph_mesh, read_avatar, speaker_with_shapes
    from render.gltf import glb_bytes

    package = calibrated()
    rng = np.random.default_rng(0)
    package.calibration.shapes = rng.normal(size=package.calibration.shapes.shape).astype(np.float32)
    path = tmp_path / "speaker.glb"
    path.write_bytes(speaker_with_shapes(package, glb_bytes(package)))
    run = subprocess.run(["node", str(EXAMPLE / "validate.mjs"), str(path)], capture_output=True, text=True, timeout=120)
    report = json.loads(run.stdout)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    mesh = morph_mesh(read_avatar(path))
    assert mesh.names == list(package.parameter_names) + ["jawOpen", "mouthSmileLeft"]
    np.testing.assert_allclose(mesh.deltas[-1], package.calibration.shapes[1] * 1e-3, atol=1e-7)
