"""Rig weights over the network: VMC "perfect sync" / VRM / visemes and Live Link Face packets,
received on loopback and decoded from the wire format, independently of the senders' code."""

import asyncio
import socket
import struct

import numpy as np
import pytest

from runtime.package import Calibration
from runtime.rigs.names import ARKIT, facecap_name, livelink_name
from runtime.rigs.output import BlendShapes, CalibrationMissing

from .test_package import make_package


def arkit_package():
    """A package whose calibration gives jawOpen = 0.2 + 0.1 alpha_0 and mouthFunnel = 0.5 alpha_1 (normal = I)."""
    package = make_package()
    p, k = package.n_parameters, 52
    rhs = np.zeros((k, p + 1))
    names = [facecap_name(n) for n in ARKIT][::-1]          # the rig's own order and spelling
    jaw, funnel = names.index("jawOpen"), names.index("mouthFunnel")
    rhs[jaw, 0], rhs[jaw, 1], rhs[funnel, 2] = 0.2, 0.1, 0.5
    rng = np.random.default_rng(0)
    package.calibration = Calibration(scheme="arkit", names=names, rig={}, method="performance",
                                      shapes=rng.normal(size=(k, package.n_vertices, 3)).astype(np.float32),
                                      normal=np.eye(k), rhs=rhs, inverse=np.zeros((p, k + 1)))
    return package


def test_arkit_weights_named_as_perfect_sync():
    shapes = BlendShapes(arkit_package(), "arkit")
    assert shapes.names[0] == "EyeBlinkLeft" and shapes.names[17] == "JawOpen" and len(shapes.names) == 52
    w = shapes(np.array([3.0, 0.4, 0, 0, 0, 0]))
    assert w[17] == pytest.approx(0.5) and w[ARKIT.index("mouthFunnel")] == pytest.approx(0.2)
    assert w.min() >= 0 and np.count_nonzero(w) == 2
    assert shapes(np.array([20.0, -1, 0, 0, 0, 0]))[17] == 1.0          # clipped to ARKit's range


def test_visemes_and_vrm_from_arkit():
    package = arkit_package()
    oculus, vrm = BlendShapes(package, "oculus"), BlendShapes(package, "vrm")
    assert oculus.names[:3] == ("sil", "PP", "FF") and vrm.names == ("aa", "ih", "ou", "ee", "oh")
    rest = oculus(np.array([-2.0, 0, 0, 0, 0, 0]))                        # jawOpen 0: the rest pose
    assert rest[0] == 1.0 and rest[1:].max() < 1e-9
    open_mouth = vrm(np.array([3.0, 0, 0, 0, 0, 0]))
    assert open_mouth.argmax() == 0 and 0 <= open_mouth.min() and open_mouth.max() <= 1


def test_rig_weights_need_a_calibration():
    with pytest.raises(CalibrationMissing, match=r"p\.cpkg: calibration: expected a package calibrated against a rig"):
        BlendShapes(make_package(), "arkit", where="p.cpkg")
    assert BlendShapes(make_package(), "parameters").names[0] == "jaw_open"


def _receive(send):
    """Run ``send(port)`` (a coroutine function) against a UDP socket on 127.0.0.1; the datagram."""
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(5)
    try:
        asyncio.run(send(receiver.getsockname()[1]))
        return receiver.recv(65536)
    finally:
        receiver.close()


def _osc_strings_and_floats(data):
    """(address, args) of each message of an OSC bundle, parsed by hand from the OSC 1.0 layout."""
    assert data.startswith(b"#bundle\0")
    at, out = 16, []
    while at < len(data):
        (size,) = struct.unpack(">i", data[at:at + 4])
        msg, at = data[at + 4:at + 4 + size], at + 4 + size
        end = msg.index(b"\0")
        address, i = msg[:end].decode(), ((end // 4) + 1) * 4
        tend = msg.index(b"\0", i)
        tags, i = msg[i + 1:tend].decode(), i + ((tend - i) // 4 + 1) * 4
        args = []
        for tag in tags:
            if tag == "s":
                e = msg.index(b"\0", i)
                args.append(msg[i:e].decode())
                i += ((e - i) // 4 + 1) * 4
            elif tag == "f":
                args.append(struct.unpack(">f", msg[i:i + 4])[0])
                i += 4
        out.append((address, args))
    return out


def test_vmc_receiver_gets_perfect_sync_names_and_values():
    from runtime.live.vmc import VmcSender

    shapes = BlendShapes(arkit_package(), "arkit")

    async def send(port):
        sender = VmcSender("127.0.0.1", port, shapes.names, weights=shapes)
        await sender.start()
        sender.send(np.array([1.0, 0.6, 0, 0, 0, 0]))
        await asyncio.sleep(0.05)
        sender.close()

    messages = _osc_strings_and_floats(_receive(send))
    assert messages[-1] == ("/VMC/Ext/Blend/Apply", [])
    values = {args[0]: args[1] for address, args in messages[:-1] if address == "/VMC/Ext/Blend/Val"}
    assert list(values) == [livelink_name(n) for n in ARKIT]
    assert values["JawOpen"] == pytest.approx(0.3) and values["MouthFunnel"] == pytest.approx(0.3)
    assert values["EyeBlinkLeft"] == 0.0


def test_live_link_receiver_gets_61_values_and_the_head():
    from runtime.live.livelink import LiveLinkSender

    shapes = BlendShapes(arkit_package(), "arkit")

    async def send(port):
        sender = LiveLinkSender("127.0.0.1", port, shapes, subject="spk", fps=60)
        await sender.start()
        sender.send(np.array([1.0, 0.0, 0, 0, 0, 0]), head=(10.0, -20.0, 5.0), t=1.5)
        await asyncio.sleep(0.05)
        sender.close()

    data = _receive(send)
    # Unreal's Live Link Face packet: uint8 version, FString-like device id and subject (int32
    # length + bytes), frame time (int32, float32, int32, int32), uint8 count, floats; big-endian.
    assert data[0] == 6
    (n,) = struct.unpack(">i", data[1:5])
    device, at = data[5:5 + n].decode(), 5 + n
    (n,) = struct.unpack(">i", data[at:at + 4])
    subject, at = data[at + 4:at + 4 + n].decode(), at + 4 + n
    frame, sub, num, den = struct.unpack(">ifii", data[at:at + 16])
    count = data[at + 16]
    values = struct.unpack(">61f", data[at + 17:])
    assert (device, subject, frame, sub, num, den, count) == ("$talkinghead", "spk", 90, 0.0, 60, 1, 61)
    assert values[17] == pytest.approx(0.3)                                  # JawOpen
    np.testing.assert_allclose(values[52:55], np.radians([-20.0, 10.0, 5.0]), rtol=1e-6)   # yaw, pitch, roll
    assert values[55:] == (0.0,) * 6


def test_serve_sends_perfect_sync_and_live_link(tmp_path):
    """``serve --vmc --blendshapes arkit --livelink`` as a user runs it: one published frame reaches
    both UDP receivers on loopback, each in its own wire format; no calibration, one line."""
    import json
    import re
    import subprocess
    import sys

    from websockets.asyncio.client import connect

    from runtime.package import save_package
    from talkinghead.cli import main

    path = tmp_path / "arkit.cpkg"
    save_package(arkit_package(), path)
    receivers = []
    for _ in range(2):
        r = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        r.bind(("127.0.0.1", 0))
        r.settimeout(10)
        receivers.append(r)
    vmc_port, llf_port = (r.getsockname()[1] for r in receivers)
    process = subprocess.Popen([sys.executable, "-m", "talkinghead", "serve", str(path), "--port", "0",
                                "--vmc", f"127.0.0.1:{vmc_port}", "--blendshapes", "arkit",
                                "--livelink", f"127.0.0.1:{llf_port}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        first = process.stdout.readline()
        match = re.search(r"at http://127\.0\.0\.1:(\d+)/", first)
        assert match, (first, process.stderr.read() if process.poll() is not None else "")
        assert f"VMC to 127.0.0.1:{vmc_port}, Live Link to 127.0.0.1:{llf_port}" in first

        async def publish():
            async with connect(f"ws://127.0.0.1:{match.group(1)}/?role=publish") as publisher:
                await publisher.recv()
                await publisher.send(json.dumps({"t": 0.5, "alpha": {"jaw_open": 1.0, "lip_round": 0.6}}))
                await asyncio.sleep(0.2)

        asyncio.run(asyncio.wait_for(publish(), 60))
        vmc, llf = (r.recv(65536) for r in receivers)
    finally:
        process.terminate()
        process.communicate(timeout=60)
        for r in receivers:
            r.close()
    values = {args[0]: args[1] for address, args in _osc_strings_and_floats(vmc) if address == "/VMC/Ext/Blend/Val"}
    assert values["JawOpen"] == pytest.approx(0.3) and values["MouthFunnel"] == pytest.approx(0.3) and len(values) == 52
    assert llf[0] == 6 and struct.unpack(">61f", llf[-244:])[17] == pytest.approx(0.3)
    plain = tmp_path / "plain.cpkg"
    save_package(make_package(), plain)
    assert main(["serve", str(plain), "--port", "0", "--vmc", "127.0.0.1:9", "--blendshapes", "vrm"]) == 2
