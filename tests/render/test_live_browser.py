"""Headless Chromium shows the live viewer: it loads the page and model from the server, a
publisher sends jaw_open 2, the page's mesh morph weight follows and the mouth opens on screen.

The page is driven through Chromium's DevTools protocol (a WebSocket, spoken here with the
``websockets`` client): ``Runtime.evaluate`` reads ``window.talkinghead`` (what the page drew)
and ``Page.captureScreenshot`` takes the pictures. Skips when chromium or node is absent.
"""

import asyncio
import base64
import json
import shutil
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.render

ROOT = Path(__file__).resolve().parents[2]
THREE = ROOT / "examples" / "threejs" / "node_modules" / "three"
BACKGROUND = np.array([0x20, 0x24, 0x28])
#: Bounds on waiting for the browser (not speed requirements: each ends as soon as the page is there).
START_S, FOLLOW_S = 90, 60


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    pytest.skip("chromium is not installed (CI: apt-get install -y chromium)")


class DevTools:
    """Just enough of the DevTools protocol: numbered calls on one page's WebSocket."""

    def __init__(self, connection):
        self.connection, self.number = connection, 0

    async def call(self, method, **params):
        self.number += 1
        await self.connection.send(json.dumps({"id": self.number, "method": method, "params": params}))
        while True:
            reply = json.loads(await self.connection.recv())
            if reply.get("id") == self.number:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    async def page_state(self):
        result = await self.call("Runtime.evaluate", expression="JSON.stringify(window.talkinghead || null)",
                                 returnByValue=True)
        return json.loads(result["result"].get("value") or "null")

    async def until(self, done, seconds):
        """The page state once ``done(state)`` holds; fails with the last state after ``seconds``."""
        state = None
        for _ in range(int(seconds / 0.1)):
            state = await self.page_state()
            if state is not None and done(state):
                return state
            await asyncio.sleep(0.1)
        pytest.fail(f"the page did not get there in {seconds} s; its state: {state}")

    async def screenshot(self, path):
        from render.images import read_image

        path.write_bytes(base64.b64decode((await self.call("Page.captureScreenshot", format="png"))["data"]))
        image = np.asarray(read_image(path))[..., :3].astype(float)
        return image * 255 if image.max() <= 1.0 else image


async def _open_page(chromium, profile):
    """Start chromium with a DevTools port; returns (process, DevTools endpoint of its page)."""
    process = await asyncio.create_subprocess_exec(
        chromium, "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}", "--window-size=512,512",
        "--remote-debugging-port=0", "about:blank",
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
    port_file = profile / "DevToolsActivePort"  # chromium writes its port here once listening
    for _ in range(START_S * 10):
        if port_file.is_file() and port_file.read_text().strip():
            break
        await asyncio.sleep(0.1)
    else:
        process.kill()
        pytest.fail(f"chromium wrote no {port_file} in {START_S} s")
    port = int(port_file.read_text().split()[0])
    listing = await asyncio.to_thread(lambda: urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list").read())
    page = next(p for p in json.loads(listing) if p["type"] == "page")
    return process, page["webSocketDebuggerUrl"]


def test_viewer_follows_a_publisher_and_opens_the_mouth(tmp_path):
    chromium = _chromium()
    if not (THREE / "build" / "three.module.js").is_file():
        if shutil.which("node") is None:
            pytest.skip("node is not installed (CI installs Node.js 20)")
        pytest.fail(f"three.js is not installed: run `npm ci --prefix {THREE.parents[1].relative_to(ROOT)}`")
    from websockets.asyncio.client import connect

    from conformation.phantom.head import phantom_package
    from render.gltf import glb_bytes
    from runtime.live import LiveServer

    package = phantom_package(0, texture_size=128, n_samples=40)

    async def main():
        async with LiveServer(package, model=glb_bytes(package), port=0, three=THREE, token="t0k") as server:
            process, page_url = await _open_page(chromium, tmp_path / "profile")
            try:
                async with connect(page_url, max_size=None) as cdp_connection, \
                        connect(f"ws://127.0.0.1:{server.port}/?role=publish&token=t0k") as publisher:
                    cdp = DevTools(cdp_connection)
                    await publisher.recv()  # hello
                    await cdp.call("Emulation.setDeviceMetricsOverride", width=512, height=512,
                                   deviceScaleFactor=1, mobile=False)
                    await publisher.send(json.dumps({"t": 0.0, "alpha": {"jaw_open": 0.0}}))
                    await cdp.call("Page.navigate", url=f"{server.url}?token=t0k")
                    closed = await cdp.until(lambda s: s["loaded"] and s.get("drawn") == 1, START_S)
                    # The status line changes with every frame: keep it out of the pictures.
                    await cdp.call("Runtime.evaluate", expression="document.getElementById('status').remove()")
                    shots = {"closed": await cdp.screenshot(tmp_path / "closed.png")}
                    await publisher.send(json.dumps({"t": 0.04, "alpha": {"jaw_open": 2.0}}))
                    opened = await cdp.until(lambda s: s.get("drawn") == 2, FOLLOW_S)
                    await asyncio.sleep(0.3)  # let the drawn frame reach the compositor
                    shots["open"] = await cdp.screenshot(tmp_path / "open.png")
            finally:
                process.terminate()
                await process.wait()
            return closed, opened, shots

    closed, opened, shots = asyncio.run(main())
    assert {"upper_teeth", "lower_teeth"} <= set(closed["organs"])
    assert closed["influences"] == [0.0] * 6 and closed["state"] == "live"
    # The mesh's morph weight read back from the page follows the publisher.
    assert opened["influences"][0] == 2.0 and opened["influences"][1:] == [0.0] * 5
    assert opened["weights"] == opened["influences"] and opened["missed"] == 0
    # The lower teeth ride the jaw as the numpy reference moves them; the upper teeth stay.
    from render.gltf_organs import MM_TO_M, matrix_quaternion
    from runtime.organs import rigid_transform

    for state, jaw in ((closed, 0.0), (opened, 2.0)):
        for organ in (o for o in package.organs if o.name in ("upper_teeth", "lower_teeth")):
            alpha = np.zeros(len(package.parameter_names))
            alpha[package.parameter_names.index("jaw_open")] = jaw
            m = rigid_transform(organ.motion, alpha, package.parameter_names)
            pose = np.asarray(state["organs"][organ.name])
            np.testing.assert_allclose(pose[:3], m[:3, 3] * MM_TO_M, atol=1e-6)
            q = matrix_quaternion(m[:3, :3])
            assert min(np.abs(pose[3:] - q).max(), np.abs(pose[3:] + q).max()) < 1e-6
    assert np.abs(np.asarray(opened["organs"]["lower_teeth"]) - closed["organs"]["lower_teeth"]).max() > 1e-3

    a, b = shots["closed"], shots["open"]
    head = np.abs(a - BACKGROUND).max(axis=-1) > 24
    rows, cols = np.nonzero(head)
    assert head.mean() > 0.05  # a head is on screen (the check below could otherwise pass on nothing)
    top, height = rows.min(), rows.max() - rows.min()
    changed = np.abs(a - b).max(axis=-1) > 24
    # Only the lower face moves: nothing in the upper 40 % of the head (hair, forehead, eyes) ...
    assert changed[: top + int(0.4 * height)].sum() == 0
    # ... and the mouth opens: skin-coloured pixels turn to the mouth's inside (dark, or the
    # teeth's near-white), around the head's centre line.
    inside = (b.max(axis=-1) < 70) | ((b.min(axis=-1) >= 150) & (np.ptp(b, axis=-1) <= 45))
    opening = inside & (a.max(axis=-1) >= 70) & (np.abs(a - b).max(axis=-1) > 24) & head
    assert opening.sum() > 200, opening.sum()
    o_rows, o_cols = np.nonzero(opening)
    assert abs(o_cols.mean() - cols.mean()) < 0.1 * (cols.max() - cols.min())
    assert top + 0.4 * height < o_rows.mean() < top + 0.8 * height
