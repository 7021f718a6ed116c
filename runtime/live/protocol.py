"""The live protocol: what publishers send, what subscribers receive, and the limits.

Every message is one JSON object in a WebSocket text message (UTF-8).

Publisher -> server, one frame per message, exactly the JSON lines ``talkinghead stream`` reads::

    {"t": 0.04, "alpha": {"jaw_open": 1.2, "lip_round": -0.5}}

``t`` in seconds (optional: the server stamps seconds since it started), ``alpha`` in the
package's SD units; a frame is a whole pose, so absent parameters are 0. Values are clamped to
the package's ranges. A message that cannot be used is answered on that connection with
``{"error": "message N: ..."}``; the connection stays open.

Server -> every subscriber, one message per accepted frame::

    {"seq": 17, "t": 0.04, "alpha": {"jaw_open": 1.2, ...}, "weights": [1.2, -0.5, 0, 0, 0, 0]}

``seq`` counts accepted frames from 1 (a gap means frames were dropped for this subscriber),
``alpha`` has every parameter of the package (clamped), and ``weights`` are the glTF morph
weights of ``GET /model.glb`` in its morph-target order (:func:`morph_weights`). Clients ignore
fields they do not know: a later version adds ``pose`` (head and jaw transforms) beside
``alpha``, which carries articulation parameters only.

On connecting, every client first receives ``{"hello": {...}}``: its role, the speaker, the
parameters with their ranges (the order of ``weights``) and the limits in force.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

from runtime.errors import InputError
from runtime.live.player import LineParser

__all__ = ["FrameError", "FrameCodec", "Limits", "error_message", "morph_weights"]


class FrameError(InputError):
    """A client message that cannot be used (answered with ``{"error": ...}``)."""


@dataclass(frozen=True)
class Limits:
    """What one client may do; every field is checked on every message.

    Attributes
    ----------
    max_message_bytes : int
        A longer message is answered with an error and skipped (the connection stays open).
    hard_max_bytes : int
        A longer message closes its connection (WebSocket close code 1009) before it is read
        whole, so no client can make the server buffer more than this.
    max_rate : float or None
        Frames per second one publisher may send on average (token bucket); None: no limit.
    burst : int
        Frames a publisher may send at once above the average rate (the bucket's size).
    queue_frames : int
        Frames waiting per subscriber; when it is full the oldest is dropped and counted.
    send_buffer_bytes : int
        Bytes a subscriber's connection may hold unsent, in the server's write buffer and in
        the kernel's socket buffer (``SO_SNDBUF``) each. Small, so a slow subscriber backs up
        into its queue, where old frames are dropped, rather than into buffers that would
        deliver them seconds late (the kernel would otherwise grow to megabytes).
    max_clients : int
        Open WebSocket connections; more are refused at the handshake (HTTP 503).
    """

    max_message_bytes: int = 16384
    hard_max_bytes: int = 1 << 20
    max_rate: float | None = 250.0
    burst: int = 250
    queue_frames: int = 64
    send_buffer_bytes: int = 16384
    max_clients: int = 256

    def __post_init__(self):
        checks = (
            ("max_message_bytes", self.max_message_bytes >= 64),
            ("hard_max_bytes", self.hard_max_bytes >= self.max_message_bytes),
            ("max_rate", self.max_rate is None or (math.isfinite(self.max_rate) and self.max_rate > 0)),
            ("burst", self.burst >= 1),
            ("queue_frames", self.queue_frames >= 1),
            ("send_buffer_bytes", self.send_buffer_bytes >= 1024),
            ("max_clients", self.max_clients >= 1),
        )
        for name, ok in checks:
            if not ok:
                raise InputError(f"Limits: {name}: expected a positive value (hard_max_bytes >= "
                                 f"max_message_bytes >= 64, send_buffer_bytes >= 1024), found {getattr(self, name)!r}")

    def as_dict(self):
        return asdict(self)


def morph_weights(alpha):
    """The glTF morph weights of a pose: the clamped alpha itself, in package order.

    ``render.gltf`` writes one morph target per parameter, in the package's order, whose
    POSITION delta is ``A_k`` in metres, so weight ``w_k`` moves the mesh to
    ``M + sum_k w_k A_k``: the weights are alpha, unscaled (weight 1 = +1 SD).

    Parameters
    ----------
    alpha : (P,) float array
        SD units, already clamped to the package's ranges.

    Returns
    -------
    list of float, length P
    """
    return [float(v) for v in alpha]


class FrameCodec:
    """Decodes publisher messages and encodes subscriber frames for one package.

    Parameters
    ----------
    package : runtime.package.ConformationPackage
        Its parameter names (the order of alpha and weights) and ranges (values are clamped
        into them).
    clock : callable
        Seconds since the server started; stamps frames that carry no ``t``.
    """

    def __init__(self, package, *, clock):
        self.names = package.parameter_names
        self.parser = LineParser(self.names, [p.min for p in package.parameters], [p.max for p in package.parameters])
        self.clock = clock
        self.hello_body = {
            "speaker": package.speaker,
            "parameters": [{"name": p.name, "min": p.min, "max": p.max} for p in package.parameters],
        }

    @property
    def clamped(self):
        """Values clamped to their range so far, over every publisher."""
        return self.parser.clamped

    def decode(self, message, number):
        """A pose from one publisher message.

        Parameters
        ----------
        message : str or bytes
            One WebSocket message (bytes must be UTF-8 JSON).
        number : int
            The message's number on its connection, for the error text.

        Returns
        -------
        t : float
            Seconds (the message's ``t``, or the server clock's when it has none).
        alpha : (P,) float64 array
            Clamped to the package's ranges.

        Raises
        ------
        FrameError
            The message is not a usable frame; the text says why.
        """
        if isinstance(message, (bytes, bytearray, memoryview)):
            try:
                message = bytes(message).decode("utf-8")
            except UnicodeDecodeError:
                raise FrameError("expected UTF-8 JSON text, found bytes that are not UTF-8") from None
        text = message.strip()
        if not text.startswith("{"):
            raise FrameError(f'expected a JSON object {{"t": seconds, "alpha": {{"name": value}}}}, found {text[:40]!r}')
        try:
            sample = self.parser.parse(number, text)
        except ValueError as error:
            raise FrameError(str(error)) from None
        t = sample.t if sample.t is not None else round(self.clock(), 6)
        return t, sample.alpha

    def encode(self, seq, t, alpha):
        """The subscriber message of one frame (see the module docstring), as JSON text."""
        weights = morph_weights(alpha)
        frame = {"seq": seq, "t": t, "alpha": dict(zip(self.names, weights)), "weights": weights}
        return json.dumps(frame, separators=(",", ":"), allow_nan=False)

    def hello(self, role, limits, *, model):
        """The first message on every connection, as JSON text."""
        body = {"role": role, **self.hello_body, "model": model, "limits": limits.as_dict()}
        return json.dumps({"hello": body}, separators=(",", ":"))


def error_message(text):
    """The reply to a message that could not be used."""
    return json.dumps({"error": text}, separators=(",", ":"))
