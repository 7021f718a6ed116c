"""The live server on localhost: fan-out, tokens, limits, fuzzing, memory, HTTP routes, VMC.

Each test runs its own event loop with a server on an ephemeral port; nothing is timed (the
guard below only bounds a hang).
"""

import asyncio
import json
import socket

import numpy as np
import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed, InvalidStatus

from runtime.live.protocol import FrameError, Limits
from runtime.live.server import LiveServer
from runtime.package import PARAMETER_NAMES, ConformationPackage, Parameter

#: Ranges that differ per parameter, so clamping and the weights' order are both visible.
RANGES = {"jaw_open": (-1.0, 2.5), "lip_round": (-2.0, 2.0), "lip_open": (-3.0, 3.0),
          "lip_raise": (-0.5, 0.5), "jaw_advance": (-3.0, 1.0), "larynx": (-3.0, 3.0)}
#: Guards each test's event loop against a hang (a bound on waiting, not a speed requirement).
GUARD_S = 120


def square_package():
    """Four vertices, two triangles; parameter k moves vertex k % 4 along an axis."""
    mean = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]], np.float32)
    basis = np.zeros((6, 4, 3), np.float32)
    for k in range(6):
        basis[k, k % 4, k % 3] = 1.0 + k
    return ConformationPackage(
        speaker="square", mean=mean, basis=basis, faces=np.array([[0, 1, 2], [0, 2, 3]], np.int32),
        uv=np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32),
        parameters=[Parameter(n, min=RANGES[n][0], max=RANGES[n][1]) for n in PARAMETER_NAMES])


def run(coro):
    """Run one test coroutine in a fresh event loop."""
    return asyncio.run(asyncio.wait_for(coro, GUARD_S))


def ws_url(server, role="subscribe", **query):
    extra = "".join(f"&{k}={v}" for k, v in query.items())
    return f"ws://127.0.0.1:{server.port}/?role={role}{extra}"


async def client(server, role="subscribe", **kwargs):
    """A connected client whose hello has been read."""
    connection = await connect(ws_url(server, role), **kwargs)
    hello = json.loads(await connection.recv())
    assert hello["hello"]["role"] == role
    return connection


async def stalled_subscriber(server):
    """A subscriber that never reads, on a socket with a tiny receive buffer (so it backs up fast)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
    sock.setblocking(False)
    await asyncio.get_running_loop().sock_connect(sock, ("127.0.0.1", server.port))
    return await connect(ws_url(server), sock=sock, max_queue=1)


async def frames(connection, count):
    """The next ``count`` frame messages (decoded), skipping nothing: anything else fails."""
    out = []
    for _ in range(count):
        message = json.loads(await connection.recv())
        assert "seq" in message, message
        out.append(message)
    return out


def frame(t, **alpha):
    return json.dumps({"t": t, "alpha": alpha})


def expected_alpha(**values):
    """The clamped pose in package order, as a subscriber should receive it."""
    return [float(np.clip(values.get(n, 0.0), *RANGES[n])) for n in PARAMETER_NAMES]


UNLIMITED = Limits(max_rate=None, queue_frames=4096)


# ---------------------------------------------------------------------------------------------
# Fan-out


def test_five_subscribers_receive_every_frame_of_a_burst_clamped_with_weights():
    sent = [{"jaw_open": -2.0 + 0.1 * i, "lip_raise": 0.05 * i} for i in range(50)]

    async def main():
        async with LiveServer(square_package(), port=0) as server:
            subscribers = [await client(server) for _ in range(5)]
            publisher = await client(server, "publish")
            for i, alpha in enumerate(sent):
                await publisher.send(frame(0.04 * i, **alpha))
            received = [await frames(s, 50) for s in subscribers]
            for c in (*subscribers, publisher):
                await c.close()
            return received, server.stats

    received, stats = run(main())
    assert stats.frames == 50 and stats.errors == 0 and stats.dropped == 0
    assert stats.clamped == sum(1 for a in sent for n, v in a.items() if not RANGES[n][0] <= v <= RANGES[n][1])
    for messages in received:
        assert [m["seq"] for m in messages] == list(range(1, 51))
        for i, m in enumerate(messages):
            want = expected_alpha(**sent[i])
            assert m["t"] == pytest.approx(0.04 * i)
            assert m["weights"] == pytest.approx(want, abs=1e-12)
            assert list(m["alpha"]) == list(PARAMETER_NAMES)
            assert list(m["alpha"].values()) == m["weights"]


def test_weights_are_the_morph_weights_of_the_exported_glb():
    from render.gltf import accessor_array, glb_bytes, read_glb

    package = square_package()
    alpha = {"jaw_open": 3.0, "lip_round": -1.5, "lip_raise": 0.25, "jaw_advance": 0.75}

    async def main():
        async with LiveServer(package, port=0, model=glb_bytes(package)) as server:
            subscriber = await client(server)
            publisher = await client(server, "publish")
            await publisher.send(frame(0.0, **alpha))
            (message,) = await frames(subscriber, 1)
            await subscriber.close(), await publisher.close()
            return message

    message = run(main())
    doc, blob = read_glb(glb_bytes(package))
    primitive = doc["meshes"][0]["primitives"][0]
    assert doc["meshes"][0]["extras"]["targetNames"] == list(message["alpha"])
    # glTF morphing: POSITION + sum_k w_k target_k must be the package articulated at the clamped alpha.
    position = accessor_array(doc, blob, primitive["attributes"]["POSITION"]).astype(np.float64)
    for w, target in zip(message["weights"], primitive["targets"]):
        position += w * accessor_array(doc, blob, target["POSITION"])
    clamped = np.array(expected_alpha(**alpha))
    np.testing.assert_allclose(position, package.articulate(clamped) * 1e-3, atol=1e-7)
    assert message["weights"][0] == 2.5  # jaw_open clamped to its maximum


def test_a_new_subscriber_gets_the_current_pose_at_once():
    async def main():
        async with LiveServer(square_package(), port=0) as server:
            publisher = await client(server, "publish")
            await publisher.send(frame(1.0, jaw_open=1.0))
            await publisher.send(frame(2.0, jaw_open=2.0))
            while server.stats.frames < 2:
                await asyncio.sleep(0.01)
            late = await client(server)
            (message,) = await frames(late, 1)
            await late.close(), await publisher.close()
            return message

    message = run(main())
    assert message["seq"] == 2 and message["alpha"]["jaw_open"] == 2.0


def test_a_stalled_subscriber_holds_up_nobody_and_memory_stays_bounded():
    import tracemalloc

    limits = Limits(max_rate=None, queue_frames=32)

    async def main():
        async with LiveServer(square_package(), port=0, limits=limits) as server:
            stalled = await stalled_subscriber(server)
            reader = await client(server)
            publisher = await client(server, "publish")

            async def burst(start, count, chunk=16):
                # In chunks the reader keeps up with (it shares this process with the publisher):
                # every frame reaches it while the stalled subscriber's queue overflows.
                for first in range(start, start + count, chunk):
                    for i in range(first, first + chunk):
                        await publisher.send(frame(i * 0.01, jaw_open=(i % 100) / 50 - 1))
                    got = await frames(reader, chunk)
                    assert [m["seq"] for m in got] == list(range(first + 1, first + chunk + 1))

            await burst(0, 992)  # warm up: every buffer on the way reaches its steady size
            tracemalloc.start()
            before = tracemalloc.get_traced_memory()[0]
            await burst(992, 9008)
            grown = tracemalloc.get_traced_memory()[0] - before
            tracemalloc.stop()
            queues = sorted(len(q) for q in server._subscribers)
            stats = server.stats
            # Reading again, the stalled one gets what its buffers held, a gap, then the newest.
            assert "hello" in json.loads(await stalled.recv())
            late = [json.loads(await stalled.recv())["seq"]]
            while late[-1] != 10_000:
                late.append(json.loads(await stalled.recv())["seq"])
            for c in (stalled, reader, publisher):
                await c.close()
            return grown, queues, stats, late

    grown, queues, stats, late = run(main())
    assert late == sorted(late) and late[-32:] == list(range(10_000 - 31, 10_001))
    assert len(late) + stats.dropped == 10_000
    assert stats.frames == 10_000
    assert queues[-1] <= 32
    # The stalled subscriber lost frames (counted); 9,000 retained frames would be > 1.5 MB.
    assert stats.dropped > 5000
    assert grown < 256 * 1024, grown


# ---------------------------------------------------------------------------------------------
# Tokens, origins, roles


def test_a_missing_or_wrong_token_is_refused_at_the_handshake():
    import urllib.error
    import urllib.request

    async def main():
        async with LiveServer(square_package(), port=0, token="s3cret", model=b"glb") as server:
            statuses = []
            for query in ({}, {"token": "wrong"}, {"token": "s3cre"}, {"token": ""}):
                with pytest.raises(InvalidStatus) as info:
                    await connect(ws_url(server, **query))
                statuses.append(info.value.response.status_code)
            good = await connect(ws_url(server, token="s3cret"))
            hello = json.loads(await good.recv())
            await good.close()

            def get(path):
                try:
                    return urllib.request.urlopen(f"{server.url}{path}").status
                except urllib.error.HTTPError as error:
                    return error.code

            paths = ("", "model.glb", "stats", "model.glb?token=wrong", "model.glb?token=s3cret")
            http = [await asyncio.to_thread(get, p) for p in paths]
            return statuses, hello, http, server.stats

    statuses, hello, http, stats = run(main())
    assert statuses == [401, 401, 401, 401]
    assert hello["hello"]["role"] == "subscribe"
    assert http == [200, 401, 401, 401, 200]  # the page is public, the model is not
    assert stats.refused == 7


def test_origins_roles_and_paths_are_checked_at_the_handshake():
    async def main():
        async with LiveServer(square_package(), port=0, origins=["http://app.example:3000"]) as server:
            own = f"http://127.0.0.1:{server.port}"
            results = {}
            for label, url, origin in (
                ("own origin", ws_url(server), own), ("allowed origin", ws_url(server), "http://app.example:3000"),
                ("other origin", ws_url(server), "http://evil.example"), ("bad role", ws_url(server, "admin"), None),
                ("bad path", f"ws://127.0.0.1:{server.port}/x", None),
            ):
                try:
                    c = await connect(url, origin=origin)
                    results[label] = 101
                    await c.close()
                except InvalidStatus as error:
                    results[label] = error.response.status_code
            return results

    assert run(main()) == {"own origin": 101, "allowed origin": 101, "other origin": 403, "bad role": 400,
                           "bad path": 404}


def test_too_many_clients_are_refused():
    async def main():
        async with LiveServer(square_package(), port=0, limits=Limits(max_clients=2)) as server:
            a, b = await client(server), await client(server)
            with pytest.raises(InvalidStatus) as info:
                await connect(ws_url(server))
            await a.close()
            await asyncio.sleep(0.05)
            c = await client(server)  # a slot is free again
            await b.close(), await c.close()
            return info.value.response.status_code

    assert run(main()) == 503


# ---------------------------------------------------------------------------------------------
# Client mistakes


def test_malformed_and_oversized_messages_are_answered_and_serving_goes_on():
    limits = Limits(max_message_bytes=1024, hard_max_bytes=4096)

    async def main():
        async with LiveServer(square_package(), port=0, limits=limits) as server:
            subscriber = await client(server)
            publisher = await client(server, "publish")
            replies = []
            for message in ("not json", '{"alpha": {"tongue": 1}}', '{"alpha": {"jaw_open": "wide"}}',
                            '{"t": -1}', "[" * 1000, '{"alpha": {"jaw_open": 1}, "x": ' + " " * 1100 + "1}",
                            b"\xff\xfe", '{"alpha": {"jaw_open": NaN}}'):
                await publisher.send(message)
                replies.append(json.loads(await publisher.recv())["error"])
            await publisher.send(frame(0.5, jaw_open=1.0))       # the same connection still works
            (ok,) = await frames(subscriber, 1)
            await subscriber.send("hello?")                       # subscribers do not publish
            subscriber_reply = json.loads(await subscriber.recv())["error"]
            await publisher.send("{" + " " * 5000 + "}")           # over the hard limit: closed
            with pytest.raises(ConnectionClosed) as closed:
                await publisher.recv()
            other = await client(server, "publish")                # the server serves on
            await other.send(frame(0.6, jaw_open=2.0))
            (after,) = await frames(subscriber, 1)
            await subscriber.close(), await other.close()
            return replies, ok, subscriber_reply, closed.value.rcvd.code, after, server.stats

    replies, ok, subscriber_reply, code, after, stats = run(main())
    assert replies[0].startswith("message 1: expected a JSON object")
    assert "message 2: unknown parameter 'tongue'" in replies[1]
    assert "jaw_open: expected a finite number, found 'wide'" in replies[2]
    assert "t: expected a finite time >= 0" in replies[3]
    assert "expected a JSON object" in replies[4]
    assert "over the limit of 1024" in replies[5]
    assert "not UTF-8" in replies[6]
    assert "invalid JSON" in replies[7] or "finite" in replies[7]
    assert ok["seq"] == 1 and ok["alpha"]["jaw_open"] == 1.0
    assert "subscribers only receive" in subscriber_reply
    assert code == 1009
    assert after["seq"] == 2 and after["alpha"]["jaw_open"] == 2.0
    assert stats.errors == 9 and stats.frames == 2


def fuzzed_messages(rng, count):
    """Messages a careless or hostile client might send: valid frames mixed with broken ones."""
    names = list(PARAMETER_NAMES) + ["tongue", "", "jaw_open\x00", "ü"]
    values = [0.5, -7, 1e308, 10 ** 400, "1", None, True, [1], {"a": 1}, float("nan")]
    out = []
    for _ in range(count):
        kind = rng.integers(8)
        if kind == 0:
            out.append(rng.bytes(int(rng.integers(1, 200))))
        elif kind == 1:
            out.append("".join(chr(int(c)) for c in rng.integers(32, 0x2FFF, size=int(rng.integers(1, 80)))))
        elif kind == 2:
            depth = int(rng.integers(1, 20000))
            out.append('{"alpha":' * depth + "1" + "}" * depth)
        else:
            alpha = {names[int(rng.integers(len(names)))]: values[int(rng.integers(len(values)))]
                     for _ in range(int(rng.integers(0, 4)))}
            record = {"t": [0.1, -1, "x", None, 1e400][int(rng.integers(5))], "alpha": alpha}
            if kind == 3:
                record["extra"] = 1
            if kind == 4:
                record = [record]
            text = json.dumps(record, allow_nan=True)
            cut = int(rng.integers(len(text) + 1)) if kind == 5 else len(text)
            out.append(text[:cut])
    return out


def test_a_hundred_fuzzed_messages_do_not_stop_the_server():
    messages = fuzzed_messages(np.random.default_rng(15), 100)
    limits = Limits(max_rate=None, max_message_bytes=200_000, hard_max_bytes=400_000)

    async def main():
        async with LiveServer(square_package(), port=0, limits=limits) as server:
            subscriber = await client(server)
            publisher = await client(server, "publish")
            for message in messages:
                await publisher.send(message)
            await publisher.send(frame(9.0, jaw_open=1.5))   # the marker: the last frame
            received = []
            while not received or received[-1]["t"] != 9.0:
                received.append(json.loads(await subscriber.recv()))
            errors = [json.loads(await publisher.recv()) for _ in range(server.stats.errors)]
            await subscriber.close(), await publisher.close()
            return received, errors, server.stats

    received, errors, stats = run(main())
    assert stats.frames + stats.errors == 101
    assert len(received) == stats.frames and all("error" in e for e in errors)
    assert [m["seq"] for m in received] == list(range(1, stats.frames + 1))
    assert 5 <= stats.errors <= 100  # the grammar makes mostly broken messages, and some valid ones
    for m in received:
        assert all(RANGES[n][0] <= v <= RANGES[n][1] for n, v in m["alpha"].items())


def test_a_publisher_over_its_rate_is_answered_and_dropped():
    limits = Limits(max_rate=1e-3, burst=5)  # five at once, then (almost) nothing

    async def main():
        async with LiveServer(square_package(), port=0, limits=limits) as server:
            subscriber = await client(server)
            publisher = await client(server, "publish")
            for i in range(20):
                await publisher.send(frame(i, jaw_open=0.1 * i))
            errors = [json.loads(await publisher.recv())["error"] for _ in range(15)]
            got = await frames(subscriber, 5)
            await subscriber.close(), await publisher.close()
            return errors, got, server.stats

    errors, got, stats = run(main())
    assert [m["t"] for m in got] == [0, 1, 2, 3, 4]
    assert all("rate limit" in e for e in errors) and errors[0].startswith("message 6:")
    assert stats.rate_limited == 15


def test_publish_from_the_application():
    async def main():
        async with LiveServer(square_package(), port=0) as server:
            subscriber = await client(server)
            server.publish({"jaw_open": 9.0}, t=0.25)
            with pytest.raises(FrameError, match="unknown parameter 'nose'"):
                server.publish({"nose": 1.0})
            with pytest.raises(FrameError, match="finite"):
                server.publish({"jaw_open": float("inf")})
            (message,) = await frames(subscriber, 1)
            await subscriber.close()
            return message

    message = run(main())
    assert message["t"] == 0.25 and message["alpha"]["jaw_open"] == 2.5


def test_stop_closes_every_connection_going_away():
    async def main():
        server = LiveServer(square_package(), port=0)
        await server.start()
        clients = [await client(server), await client(server, "publish")]
        await server.stop()
        codes = []
        for c in clients:
            with pytest.raises(ConnectionClosed):
                await c.recv()
            codes.append(c.close_code)
        await server.stop()  # idempotent
        return codes

    assert run(main()) == [1001, 1001]


# ---------------------------------------------------------------------------------------------
# HTTP


def test_http_serves_the_page_the_model_and_three_js_inside_its_folder(tmp_path):
    import urllib.error
    import urllib.request

    three = tmp_path / "three"
    (three / "build").mkdir(parents=True)
    (three / "build" / "three.module.js").write_text("export const REVISION = 'test';\n")
    (three / "build" / "notes.txt").write_text("not a script")
    (tmp_path / "secret.js").write_text("secret")
    model = b"glTF-bytes-for-the-test"

    def get(url):
        try:
            with urllib.request.urlopen(url) as response:
                return response.status, response.headers["Content-Type"], response.read()
        except urllib.error.HTTPError as error:
            return error.code, None, b""

    async def main():
        async with LiveServer(square_package(), port=0, model=model, three=three) as with_three, \
                LiveServer(square_package(), port=0) as bare:
            paths = ("", "model.glb", "three/build/three.module.js", "three/build/notes.txt",
                     "three/../secret.js", "three/%2e%2e/secret.js", "stats", "nothing")
            got = {p: await asyncio.to_thread(get, with_three.url + p) for p in paths}
            got["bare page"] = await asyncio.to_thread(get, bare.url)
            got["bare model"] = await asyncio.to_thread(get, bare.url + "model.glb")
            return got

    got = run(main())
    status, kind, page = got[""]
    assert status == 200 and kind.startswith("text/html")
    assert b'"three": "./three/build/three.module.js"' in page and b'"model": "model.glb"' in page
    assert got["model.glb"] == (200, "model/gltf-binary", model)
    assert got["three/build/three.module.js"][0] == 200
    assert got["three/build/three.module.js"][1].startswith("text/javascript")
    for refused in ("three/build/notes.txt", "three/../secret.js", "three/%2e%2e/secret.js", "nothing"):
        assert got[refused][0] == 404, refused
    assert json.loads(got["stats"][2])["frames"] == 0
    bare_page = got["bare page"][2]
    assert b'"three": null' in bare_page and b"importmap" not in bare_page.split(b"</head>")[0].split(b"-->")[-1]
    assert b"three.js is not available" in bare_page
    assert got["bare model"][0] == 404


# ---------------------------------------------------------------------------------------------
# VMC


def test_a_vmc_receiver_gets_the_blend_values_of_each_frame():
    from pythonosc.dispatcher import Dispatcher
    from pythonosc.osc_server import AsyncIOOSCUDPServer

    sent = [{"jaw_open": 0.5, "lip_round": -1.0}, {"jaw_open": 4.0, "larynx": 0.25}, {}]

    async def main():
        received = []
        dispatcher = Dispatcher()
        dispatcher.map("/VMC/Ext/Blend/Val", lambda address, name, value: received.append((name, value)))
        dispatcher.map("/VMC/Ext/Blend/Apply", lambda address: received.append("apply"))
        receiver = AsyncIOOSCUDPServer(("127.0.0.1", 0), dispatcher, asyncio.get_running_loop())
        transport, _ = await receiver.create_serve_endpoint()
        port = transport.get_extra_info("sockname")[1]
        try:
            async with LiveServer(square_package(), port=0, vmc=("127.0.0.1", port)) as server:
                publisher = await client(server, "publish")
                for i, alpha in enumerate(sent):
                    await publisher.send(frame(i, **alpha))
                while received.count("apply") < len(sent):
                    await asyncio.sleep(0.01)
                await publisher.close()
                return received, server.stats
        finally:
            transport.close()

    received, stats = run(main())
    assert stats.vmc_sent == 3 and stats.vmc_errors == 0
    per_frame = len(PARAMETER_NAMES) + 1
    assert len(received) == 3 * per_frame
    for i, alpha in enumerate(sent):
        chunk = received[i * per_frame:(i + 1) * per_frame]
        assert chunk[-1] == "apply"
        assert [name for name, _ in chunk[:-1]] == list(PARAMETER_NAMES)
        np.testing.assert_allclose([v for _, v in chunk[:-1]], expected_alpha(**alpha), rtol=1e-6)  # OSC floats are 32-bit


def test_a_very_long_request_path_is_answered_without_a_traceback(tmp_path, caplog):
    import logging
    import urllib.error
    import urllib.request

    three = tmp_path / "three"
    three.mkdir()

    def status(url):
        try:
            with urllib.request.urlopen(url) as response:
                return response.status
        except urllib.error.HTTPError as error:
            return error.code

    async def main():
        async with LiveServer(square_package(), port=0, three=three) as server:
            long_name = await asyncio.to_thread(status, server.url + "three/" + "a" * 300 + ".js")  # > NAME_MAX
            very_long = await asyncio.to_thread(status, server.url + "three/" + "a/" * 3000 + "x.js")
            page = await asyncio.to_thread(status, server.url)  # still serving
            return long_name, very_long, page

    with caplog.at_level(logging.ERROR):
        assert run(main()) == (404, 414, 200)
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR], caplog.text


@pytest.mark.parametrize("host", ["", "  ", None])
def test_an_empty_host_is_refused_rather_than_every_interface(host):
    from runtime.errors import InputError

    with pytest.raises(InputError, match=r"host: expected an address or name to listen on such as 127.0.0.1 "
                                         r"\(0.0.0.0 for every interface\), found"):
        LiveServer(square_package(), host=host, port=0)
