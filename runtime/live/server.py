"""The live server: one package, publishers in, subscribers (browsers, apps, VMC) out.

HTTP and WebSocket share one port (asyncio, the ``websockets`` library):

- ``GET /`` the viewer page (three.js), ``GET /model.glb`` the package as glTF (bytes the
  caller made, e.g. with ``render.gltf.glb_bytes``), ``GET /three/...`` the three.js files of
  a local folder, ``GET /stats`` the :class:`ServerStats` as JSON.
- WebSocket at ``/`` with ``?role=subscribe`` (the default) or ``?role=publish``; the messages
  are in :mod:`runtime.live.protocol`.
- With a token, the WebSocket, ``/model.glb`` and ``/stats`` need ``?token=TOKEN`` (the page
  passes on its own ``?token=``); a missing or wrong one is refused at the handshake with HTTP
  401 (compared in constant time, :func:`hmac.compare_digest`). The page and three.js are
  public code and need none.
- Browsers may open WebSockets to any host, so a WebSocket handshake whose ``Origin`` header
  names another site is refused (HTTP 403) unless that origin is allowed; clients that send no
  ``Origin`` (scripts, apps) are not browsers and pass.

A client's mistake never stops the server: a bad message is answered with ``{"error": ...}``
on its connection, which stays open; a message over ``Limits.hard_max_bytes`` closes that
connection alone (code 1009). Slow subscribers hold up nobody (:mod:`runtime.live.fanout`).

Embedding in an application's own event loop::

    async with LiveServer(package, model=glb, port=0) as server:   # port 0: any free port
        print(server.url)
        server.publish({"jaw_open": 1.0}, t=0.0)                   # frames from the app itself
        await server.wait_closed()                                 # until server.stop()

or ``await server.start()`` ... ``await server.stop()``. ``stop()`` closes every connection
with code 1001 (going away) and returns when all of them are closed.
"""

from __future__ import annotations

import asyncio
import email.utils
import hmac
import http
import json
import socket
import time
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from websockets.asyncio.server import broadcast, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Response

from runtime import __version__
from runtime.errors import InputError

from .fanout import SubscriberQueue, TokenBucket
from .protocol import FrameCodec, FrameError, Limits, error_message

__all__ = ["LiveServer", "ServerStats"]

ROLES = ("subscribe", "publish")
#: Seconds a closing handshake may take before the TCP connection is aborted.
CLOSE_TIMEOUT = 2.0
_TYPES = {".js": "text/javascript; charset=utf-8", ".mjs": "text/javascript; charset=utf-8",
          ".json": "application/json", ".wasm": "application/wasm"}


@dataclass
class ServerStats:
    """Counters of a running server (a snapshot: :attr:`LiveServer.stats`).

    Attributes
    ----------
    frames : int
        Frames accepted and sent to the subscribers.
    errors : int
        Messages answered with ``{"error": ...}`` (over the size or rate limit, or malformed).
    rate_limited : int
        Of ``errors``, frames over a publisher's rate.
    clamped : int
        Parameter values clamped to their range.
    dropped : int
        Frames dropped from full subscriber queues (over every subscriber, closed ones too).
    publishers, subscribers : int
        Open connections now.
    connections : int
        WebSocket connections accepted since the start.
    refused : int
        Requests refused at the handshake (bad token, origin, role or path; too many clients).
    vmc_sent, vmc_errors : int
        VMC datagrams sent, and those the network refused.
    """

    frames: int = 0
    errors: int = 0
    rate_limited: int = 0
    clamped: int = 0
    dropped: int = 0
    publishers: int = 0
    subscribers: int = 0
    connections: int = 0
    refused: int = 0
    vmc_sent: int = 0
    vmc_errors: int = 0


class LiveServer:
    """Serves one package live; see the module docstring for the routes and the protocol.

    Parameters
    ----------
    package : runtime.package.ConformationPackage
        Names, order and ranges of the parameters.
    model : bytes, optional
        The GLB served at ``/model.glb`` (morph targets in package order); None: 404 there.
    host : str
        Address to bind; 127.0.0.1 (this machine only) unless told otherwise.
    port : int
        TCP port; 0 picks a free one (read :attr:`port` after :meth:`start`).
    token : str, optional
        Required as ``?token=`` by the WebSocket, the model and the counters.
    three : Path or str, optional
        three.js for the viewer: a folder holding the npm package ``three`` (served under
        ``/three/``), or a base URL of those files; None: the page says it cannot show the head.
    vmc : (host, port), optional
        Also send every frame to this VMC receiver over UDP.
    sinks : sequence, optional
        More frame senders (``await start()``, ``send(alpha)``, ``close()``: a
        :class:`runtime.live.vmc.VmcSender` with mapped weights, a
        :class:`runtime.live.livelink.LiveLinkSender`), started after the port binds.
    limits : Limits
    origins : sequence of str, optional
        Browser origins (``http://host:port``) allowed besides the page's own; ``"*"``: any.
    """

    def __init__(self, package, *, model=None, host="127.0.0.1", port=8765, token=None, three=None, vmc=None,
                 limits=Limits(), origins=(), sinks=()):
        if token is not None and not str(token):
            raise InputError("token: expected a non-empty string, found ''")
        self.package = package
        self.model = None if model is None else bytes(model)
        self.host, self.requested_port = host, int(port)
        self.token = None if token is None else str(token).encode("utf-8")
        self.three = three
        self.limits = limits
        self.origins = tuple(origins)
        self._started = time.perf_counter()
        self.codec = FrameCodec(package, clock=lambda: time.perf_counter() - self._started)
        self._vmc_endpoint = vmc
        self._vmc = None
        self._sinks = list(sinks)
        self._server = None
        self._subscribers = set()
        self._counts = ServerStats()
        self._dropped_closed = 0
        self._seq = 0
        self._latest = None
        self._page = _viewer_page(three, has_model=self.model is not None)

    # ---------------------------------------------------------------------------------------
    # Life cycle

    async def start(self):
        """Bind and start serving (OSError if the port is taken); returns once listening."""
        if self._server is not None:
            return
        self._server = await serve(
            self._handler, self.host, self.requested_port, process_request=self._process_request,
            max_size=self.limits.hard_max_bytes, write_limit=self.limits.send_buffer_bytes,
            compression=None, close_timeout=CLOSE_TIMEOUT,
            server_header=f"talkinghead/{__version__}",
        )
        if self._vmc_endpoint is not None:
            from .vmc import VmcSender

            # After the port is bound, so a taken port leaves no socket behind; a VMC address
            # that cannot be used stops the server again.
            self._vmc = VmcSender(*self._vmc_endpoint, self.codec.names)
            try:
                await self._vmc.start()
            except BaseException:
                self._vmc = None
                await self.stop()
                raise
        for k, sink in enumerate(self._sinks):
            try:
                await sink.start()
            except BaseException:
                self._sinks = self._sinks[:k]
                await self.stop()
                raise

    async def stop(self):
        """Close every connection (code 1001, going away) and stop listening; idempotent."""
        server, self._server = self._server, None
        if server is not None:
            server.close()
            await server.wait_closed()
        if self._vmc is not None:
            self._vmc.close()
        for sink in self._sinks:
            sink.close()

    async def wait_closed(self):
        """Return when the server has been stopped (by :meth:`stop` from another task)."""
        if self._server is not None:
            await self._server.wait_closed()

    async def __aenter__(self):
        await self.start()
        return self

    async def __aexit__(self, *exc):
        await self.stop()

    @property
    def port(self):
        """The bound TCP port (the first socket's), or None before :meth:`start`."""
        if self._server is None or not self._server.sockets:
            return None
        return self._server.sockets[0].getsockname()[1]

    @property
    def url(self):
        """``http://HOST:PORT/`` of the viewer page."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    @property
    def stats(self):
        """A :class:`ServerStats` snapshot."""
        s = ServerStats(**asdict(self._counts))
        s.clamped = self.codec.clamped
        s.dropped = self._dropped_closed + sum(q.dropped for q in self._subscribers)
        s.subscribers = len(self._subscribers)
        if self._vmc is not None:
            s.vmc_sent, s.vmc_errors = self._vmc.sent, self._vmc.errors
        return s

    # ---------------------------------------------------------------------------------------
    # Frames

    def publish(self, alpha, *, t=None):
        """Send one frame from the application itself, as a publisher would.

        Parameters
        ----------
        alpha : mapping str -> float
            SD units; absent parameters are 0, values are clamped to the ranges.
        t : float, optional
            Seconds; default the server clock.

        Raises
        ------
        FrameError
            An unknown parameter or a value that is not a finite number.
        """
        record = {"alpha": dict(alpha)} if t is None else {"t": t, "alpha": dict(alpha)}
        try:
            text = json.dumps(record, allow_nan=False)
        except (TypeError, ValueError) as error:
            raise FrameError(f"publish: expected finite numbers, found {error}") from None
        self._fan_out(*self.codec.decode(text, 0))

    def _fan_out(self, t, alpha):
        self._seq += 1
        text = self.codec.encode(self._seq, t, alpha)
        self._latest = text
        # Subscribers that keep up get the frame now, in one write each; the others queue it.
        broadcast([q.connection for q in self._subscribers if q.offer(text)], text)
        if self._vmc is not None:
            self._vmc.send(alpha)
        for sink in self._sinks:
            sink.send(alpha)
        self._counts.frames += 1

    # ---------------------------------------------------------------------------------------
    # Connections

    async def _handler(self, connection):
        role = _query(connection.request.path).get("role", "subscribe")
        self._counts.connections += 1
        hello = self.codec.hello(role, self.limits, model="model.glb" if self.model is not None else None)
        try:
            await connection.send(hello)
            if role == "publish":
                await self._publisher(connection)
            else:
                await self._subscriber(connection)
        except ConnectionClosed:
            pass

    async def _publisher(self, connection):
        limits = self.limits
        bucket = TokenBucket(limits.max_rate, limits.burst, clock=time.perf_counter)
        self._counts.publishers += 1
        try:
            number = 0
            async for message in connection:
                number += 1
                size = len(message) if not isinstance(message, str) or message.isascii() else len(message.encode())
                if size > limits.max_message_bytes:
                    error = f"message {number}: {size} bytes, over the limit of {limits.max_message_bytes}; skipped"
                elif not bucket.take():
                    self._counts.rate_limited += 1
                    error = (f"message {number}: over the rate limit of {limits.max_rate:g} frames/s "
                             f"(burst {limits.burst}); frame dropped")
                else:
                    try:
                        t, alpha = self.codec.decode(message, number)
                    except FrameError as exc:
                        error = f"message {number}: {exc}"
                    else:
                        self._fan_out(t, alpha)
                        continue
                self._counts.errors += 1
                await connection.send(error_message(error))
        finally:
            self._counts.publishers -= 1

    async def _subscriber(self, connection):
        sock = connection.transport.get_extra_info("socket")
        if sock is not None and sock.family in (socket.AF_INET, socket.AF_INET6):
            # Set after the handshake, so only frames, not the page or the model, see the small buffer.
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.limits.send_buffer_bytes)
        queue = SubscriberQueue(connection, self.limits.queue_frames, write_limit=self.limits.send_buffer_bytes)
        if self._latest is not None:
            queue.push(self._latest)  # a viewer that joins shows the current pose at once
        self._subscribers.add(queue)
        pump = asyncio.create_task(queue.pump((ConnectionClosed,)))
        try:
            number = 0
            async for _ in connection:
                number += 1
                self._counts.errors += 1
                await connection.send(error_message(
                    f"message {number}: subscribers only receive frames; connect with ?role=publish to send them"))
        finally:
            self._subscribers.discard(queue)
            self._dropped_closed += queue.dropped
            pump.cancel()
            try:
                await pump
            except asyncio.CancelledError:
                pass

    # ---------------------------------------------------------------------------------------
    # HTTP and the handshake

    def _process_request(self, connection, request):
        """A Response for plain HTTP and refused handshakes; None accepts the WebSocket."""
        split = urlsplit(request.path)
        query = _query(request.path)
        upgrade = request.headers.get("Upgrade", "").lower() == "websocket"
        # The page and three.js are the same public code for everyone; the frames, the model (a
        # person's face) and the counters need the token.
        public = not upgrade and (split.path in ("/", "/index.html") or split.path.startswith("/three/"))
        if self.token is not None and not public and not hmac.compare_digest(
                query.get("token", "").encode("utf-8"), self.token):
            return self._refuse(401, "missing or wrong token (add ?token=TOKEN)\n")
        if not upgrade:
            return self._http(split.path)
        if split.path != "/":
            return self._refuse(404, f"no WebSocket at {split.path}; connect to /\n")
        origin = request.headers.get("Origin")
        if origin is not None and not self._origin_allowed(origin, request.headers.get("Host", "")):
            return self._refuse(403, f"origin {origin} is not allowed\n")
        role = query.get("role", "subscribe")
        if role not in ROLES:
            return self._refuse(400, f"role: expected publish or subscribe, found {role!r}\n")
        if self._server is not None and len(self._server.connections) >= self.limits.max_clients:
            return self._refuse(503, f"too many clients (limit {self.limits.max_clients})\n")
        return None

    def _origin_allowed(self, origin, host):
        if "*" in self.origins or origin in self.origins:
            return True
        return urlsplit(origin).netloc.lower() == host.lower()

    def _refuse(self, status, text):
        self._counts.refused += 1
        return _response(status, text.encode("utf-8"), "text/plain; charset=utf-8")

    def _http(self, path):
        if path in ("/", "/index.html"):
            return _response(200, self._page, "text/html; charset=utf-8")
        if path == "/model.glb" and self.model is not None:
            return _response(200, self.model, "model/gltf-binary")
        if path == "/stats":
            return _response(200, json.dumps(asdict(self.stats)).encode(), "application/json")
        if path.startswith("/three/") and isinstance(self.three, Path):
            body = _static_file(self.three, path[len("/three/"):])
            if body is not None:
                return _response(200, body, _TYPES[Path(path).suffix], cache="max-age=3600")
        return self._refuse(404, f"not found: {path}\n")


def _query(path):
    """The query of a request target as a dict of first values."""
    return {k: v[0] for k, v in parse_qs(urlsplit(path).query, keep_blank_values=True).items()}


def _response(status, body, content_type, *, cache="no-store"):
    status = http.HTTPStatus(status)
    headers = Headers([
        ("Date", email.utils.formatdate(usegmt=True)), ("Connection", "close"),
        ("Content-Length", str(len(body))), ("Content-Type", content_type), ("Cache-Control", cache),
        ("X-Content-Type-Options", "nosniff"),
    ])
    return Response(status.value, status.phrase, headers, body)


def _static_file(root, relative):
    """Bytes of ``root/relative`` if it is a script file inside ``root``, else None."""
    root = Path(root).resolve()
    try:
        path = (root / relative).resolve()
    except (OSError, RuntimeError, ValueError):
        return None
    if not path.is_relative_to(root) or path.suffix not in _TYPES or not path.is_file():
        return None
    return path.read_bytes()


def _script_json(value):
    """JSON safe inside an HTML script element: no "<" that could end it (\\u003c is the same JSON)."""
    return json.dumps(value).replace("<", "\\u003c")


def _viewer_page(three, *, has_model):
    """The viewer page with its import map and settings filled in, as bytes."""
    if isinstance(three, Path):
        base = "./three/"
    elif three is not None:
        base = str(three).rstrip("/") + "/"
    else:
        base = None
    settings = {"three": base, "model": "model.glb" if has_model else None}
    head = f'<script id="settings" type="application/json">{_script_json(settings)}</script>'
    if base is not None:
        imports = {"imports": {"three": base + "build/three.module.js", "three/addons/": base + "examples/jsm/"}}
        head = f'<script type="importmap">{_script_json(imports)}</script>\n  ' + head
    template = resources.files("runtime.live").joinpath("viewer", "index.html").read_text("utf-8")
    return template.replace("<!-- talkinghead:settings -->", head).encode("utf-8")
