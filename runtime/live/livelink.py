"""Frames as Live Link Face UDP packets, so an Unreal MetaHuman (its Live Link Face source)
follows the face and the head.

Each frame is one datagram (:func:`runtime.rigs.livelink.encode_packet`, version 6): the
package's calibrated ARKit weights, then the head's yaw, pitch and roll in radians (from the
frame's head pose, when it has one) and the eyes' six rotations (0). UDP never waits; datagrams
the network refuses are counted, never raised, as for VMC.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np

from runtime.errors import InputError
from runtime.rigs.livelink import LiveLinkPacket, encode_packet

__all__ = ["LiveLinkSender"]


class _Counter(asyncio.DatagramProtocol):
    def __init__(self):
        self.errors = 0

    def error_received(self, exc):
        self.errors += 1


class LiveLinkEndpointError(InputError):
    """A Live Link receiver address that cannot be used."""


class LiveLinkSender:
    """Sends each frame's ARKit weights to one Live Link receiver.

    Parameters
    ----------
    host, port : the receiver (Unreal listens on 11111 by default)
    weights : callable, alpha (P,) -> (52,) ARKit weights (:class:`runtime.rigs.output.BlendShapes`)
    subject : str, the Live Link subject name Unreal shows
    fps : int, the frame rate stamped on each packet
    """

    label = "Live Link"

    def __init__(self, host, port, weights, *, subject="talkinghead", device_id="$talkinghead", fps=60):
        self.host, self.port = host, int(port)
        self.weights = weights
        self.subject, self.device_id, self.fps = subject, device_id, int(fps)
        self.sent = 0
        self._transport = None
        self._protocol = None
        self._clock = None

    @property
    def errors(self):
        return 0 if self._protocol is None else self._protocol.errors

    async def start(self):
        loop = asyncio.get_running_loop()
        try:
            self._transport, self._protocol = await loop.create_datagram_endpoint(_Counter, remote_addr=(self.host, self.port))
        except OSError as error:
            raise LiveLinkEndpointError(f"--livelink {self.host}:{self.port}: cannot send there ({error})") from error
        self._clock = loop.time()

    def packet(self, alpha, head=None, *, t=None):
        """The packet of one frame: alpha (P,), head (pitch, yaw, roll) degrees or None, t seconds."""
        values = np.zeros(61, dtype=np.float32)
        values[:52] = np.clip(self.weights(np.asarray(alpha, dtype=np.float64)), 0.0, 1.0)
        if head is not None:
            pitch, yaw, roll = (math.radians(float(v)) for v in head[:3])
            values[52:55] = (yaw, pitch, roll)
        seconds = 0.0 if t is None else float(t)
        frame = seconds * self.fps
        return LiveLinkPacket(self.device_id, self.subject, int(frame), float(frame - int(frame)), (self.fps, 1), values)

    def send(self, alpha, head=None, *, t=None):
        """Send one frame; never waits."""
        if self._transport is None or self._transport.is_closing():
            return
        if t is None and self._clock is not None:
            t = asyncio.get_running_loop().time() - self._clock
        self._transport.sendto(encode_packet(self.packet(alpha, head, t=t)))
        self.sent += 1

    def close(self):
        if self._transport is not None:
            self._transport.close()
