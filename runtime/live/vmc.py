"""Frames as VMC protocol blend-shape messages over UDP (OSC, built with python-osc).

The Virtual Motion Capture protocol is OSC over UDP; a receiver (a VTuber app, a game engine
plug-in) applies blend shapes in two steps: ``/VMC/Ext/Blend/Val`` (name: string, value: float)
for each shape, then ``/VMC/Ext/Blend/Apply`` to show them together. Each frame goes out as one
OSC bundle (time tag "immediately") holding one ``Val`` per parameter, in package order, then
``Apply``: a datagram is delivered whole or not at all, so a receiver never applies half a pose.
By default the names are the package's parameters and the values the frame's clamped alpha in
SD units, as the glTF morph weights (the receiver maps the names onto its own blend shapes).
With a calibrated package the sender can speak what VTuber receivers apply as they are
(:class:`runtime.rigs.output.BlendShapes`): ARKit's 52 as VMC "perfect sync" names them
(``EyeBlinkLeft`` ... ``TongueOut``), VRM 1.0's presets (``aa ih ou ee oh``) or Oculus' visemes,
values in [0, 1].

UDP needs no connection and never waits: a receiver that is absent or slow loses datagrams and
holds up nothing. Send failures (e.g. ICMP port unreachable) are counted, never raised.
"""

from __future__ import annotations

import asyncio

from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from runtime.errors import InputError

__all__ = ["VmcSender", "parse_endpoint", "vmc_datagram"]

BLEND_VAL = "/VMC/Ext/Blend/Val"
BLEND_APPLY = "/VMC/Ext/Blend/Apply"


def parse_endpoint(text, option="--vmc", example="127.0.0.1:39539"):
    """``HOST:PORT`` (``[IPv6]:PORT`` too) as (host, port); InputError naming the option and what was found."""
    host, sep, port = str(text).rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not sep or not host or not 0 < number < 65536:
        raise InputError(f"{option}: expected HOST:PORT such as {example}, found {text!r}")
    return host, number


def vmc_datagram(names, values):
    """One OSC bundle: ``Val name value`` for each parameter, then ``Apply``.

    Parameters
    ----------
    names : sequence of str, length P
    values : sequence of float, length P

    Returns
    -------
    bytes
    """
    bundle = OscBundleBuilder(IMMEDIATELY)
    for name, value in zip(names, values):
        message = OscMessageBuilder(address=BLEND_VAL)
        message.add_arg(name, OscMessageBuilder.ARG_TYPE_STRING)
        message.add_arg(float(value), OscMessageBuilder.ARG_TYPE_FLOAT)
        bundle.add_content(message.build())
    bundle.add_content(OscMessageBuilder(address=BLEND_APPLY).build())
    return bundle.build().dgram


class _Counter(asyncio.DatagramProtocol):
    def __init__(self):
        self.errors = 0

    def error_received(self, exc):
        self.errors += 1


class VmcEndpointError(InputError):
    """A VMC receiver address that cannot be used (unknown host, no socket)."""


class VmcSender:
    """Sends each frame to one VMC receiver over UDP.

    Parameters
    ----------
    host : str
    port : int
    names : sequence of str
        Blend-shape names, in the order of the values given to :meth:`send` (or of what
        ``weights`` returns).
    weights : callable, optional
        alpha (P,) -> the values of ``names`` (:class:`runtime.rigs.output.BlendShapes`); None:
        :meth:`send` is given the values themselves.
    """

    label = "VMC"

    def __init__(self, host, port, names, *, weights=None):
        self.host, self.port = host, int(port)
        self.names = tuple(names)
        self.weights = weights
        self.sent = 0
        self._transport = None
        self._protocol = None

    @property
    def errors(self):
        """Datagrams the network refused (counted, never raised)."""
        return 0 if self._protocol is None else self._protocol.errors

    async def start(self):
        """Open the UDP socket (resolves the host).

        Raises
        ------
        VmcEndpointError
            The receiver's host cannot be resolved or the socket cannot be opened.
        """
        loop = asyncio.get_running_loop()
        try:
            self._transport, self._protocol = await loop.create_datagram_endpoint(
                _Counter, remote_addr=(self.host, self.port)
            )
        except OSError as error:                 # socket.gaierror included
            raise VmcEndpointError(f"--vmc {self.host}:{self.port}: cannot send there ({error})") from error

    def send(self, values, head=None, *, t=None):
        """Send one frame's values (length P, SD units; alpha when ``weights`` is set); never waits.

        ``head`` and ``t`` are what every frame sink is given (see :class:`runtime.live.livelink.LiveLinkSender`);
        VMC's blend-shape messages carry neither.
        """
        if self._transport is None or self._transport.is_closing():
            return
        if self.weights is not None:
            values = self.weights(values)
        self._transport.sendto(vmc_datagram(self.names, values))
        self.sent += 1

    def close(self):
        if self._transport is not None:
            self._transport.close()
