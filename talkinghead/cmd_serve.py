"""``talkinghead serve``: a package live over the network (runtime.live), its model from render.gltf."""

from __future__ import annotations

import asyncio
import os
import signal
import sys
from pathlib import Path

from runtime.errors import InputError

from . import options

#: Where ``npm ci --prefix examples/threejs`` (install.sh) puts three.js, relative to a checkout.
THREE_IN_CHECKOUT = Path("examples") / "threejs" / "node_modules" / "three"


class ServeError(InputError):
    """A ``serve`` option that cannot be used as given."""


def register_serve(subparsers, formatter):
    parser = subparsers.add_parser(
        "serve",
        help="serve a package live: WebSocket frames, a browser viewer, VMC output",
        description="Serve PKG live on one port: GET / is a three.js viewer, GET /model.glb the package as\n"
        "glTF, and the WebSocket at / takes frames from publishers (?role=publish; the JSON lines\n"
        "`stream` reads, {\"t\": 0.04, \"alpha\": {\"jaw_open\": 1.2}}) and sends each, clamped, with its\n"
        "glTF morph weights to every subscriber (?role=subscribe). Ctrl-C or SIGTERM close every\n"
        "connection cleanly. Example:\n"
        "  talkinghead serve speaker.cpkg --vmc 127.0.0.1:39539    # then open http://127.0.0.1:8765/",
        formatter_class=formatter,
    )
    parser.add_argument("package", type=Path, help="conformation package (.cpkg)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (0.0.0.0: every interface)")
    parser.add_argument("--port", type=_port, default=8765, help="TCP port (0: any free port, printed)")
    parser.add_argument(
        "--token", default=os.environ.get("TALKINGHEAD_TOKEN"),
        help="require ?token=TOKEN on every request (default $TALKINGHEAD_TOKEN, which `ps` does not show)",
    )
    parser.add_argument("--vmc", metavar="HOST:PORT", help="also send every frame as VMC blend shapes over UDP")
    parser.add_argument("--blendshapes", choices=("parameters", "arkit", "vrm", "oculus"), default="parameters",
                        help="what --vmc sends: the parameters in SD units (default), or, for a calibrated package\n"
                        "(talkinghead calibrate), ARKit's 52 named as VMC perfect sync expects (EyeBlinkLeft ...),\n"
                        "VRM 1.0's presets (aa ih ou ee oh) or Oculus' 15 visemes, values in [0, 1]")
    parser.add_argument("--livelink", metavar="HOST:PORT",
                        help="also send every frame as Live Link Face UDP packets (61 values) to Unreal's Live Link,\n"
                        "e.g. 127.0.0.1:11111 (a calibrated package)")
    parser.add_argument(
        "--three", metavar="DIR|URL",
        help=f"three.js for the viewer: a folder with the npm package, or a URL serving its files "
        f"(default: {THREE_IN_CHECKOUT} of this checkout or the current folder)",
    )
    parser.add_argument(
        "--allow-origin", action="append", default=[], metavar="ORIGIN",
        help="a web page origin (http://host:port) whose scripts may connect, besides the viewer's own; '*': any",
    )
    # A finite rate, refused by the parser otherwise: nan and inf (and 1e400, which is inf) have
    # no whole burst size.
    parser.add_argument("--max-rate", type=options.non_negative_number, default=250.0, metavar="FPS",
                        help="frames per second one publisher may send (0: no limit)")
    parser.add_argument("--queue", type=int, default=64, metavar="FRAMES",
                        help="frames kept per slow subscriber before the oldest are dropped")
    parser.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    parser.set_defaults(run=run_serve)


def _port(text):
    import argparse

    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value < 65536:
        raise argparse.ArgumentTypeError(f"expected a port 0..65535, found {text!r}")
    return value


def find_three(option):
    """three.js for the viewer: a folder (Path), a base URL (str), or None when there is none."""
    if option is not None:
        if option.startswith(("http://", "https://")):
            return option
        folder = Path(option)
        if not (folder / "build" / "three.module.js").is_file():
            raise ServeError(f"--three: expected a folder holding build/three.module.js or an http(s) URL, found {option!r}")
        return folder.resolve()
    for root in (Path.cwd(), Path(__file__).resolve().parents[1]):
        folder = root / THREE_IN_CHECKOUT
        if (folder / "build" / "three.module.js").is_file():
            return folder.resolve()
    return None


def run_serve(args):
    from render.gltf import glb_bytes
    from runtime.live.protocol import Limits
    from runtime.live.vmc import parse_endpoint
    from runtime.package import load_package

    package = load_package(args.package)
    if args.max_rate < 0 or args.queue < 1:
        raise ServeError(f"--max-rate: expected >= 0 and --queue >= 1, found {args.max_rate:g} and {args.queue}")
    limits = Limits(max_rate=args.max_rate or None, burst=max(1, int(args.max_rate) or 1), queue_frames=args.queue)
    vmc = parse_endpoint(args.vmc) if args.vmc else None
    sinks = rig_sinks(package, args, vmc)
    if sinks and vmc is not None and args.blendshapes != "parameters":
        vmc = None                                  # the mapped VMC sender is one of the sinks
    three = find_three(args.three)
    if three is None and not args.quiet:
        print(f"talkinghead serve: three.js not found ({THREE_IN_CHECKOUT}; run `npm ci --prefix examples/threejs` "
              "or pass --three): the viewer page will say so", file=sys.stderr)
    return asyncio.run(_serve(args, package, glb_bytes(package), three, vmc, limits, sinks))


def rig_sinks(package, args, vmc):
    """The frame senders --blendshapes and --livelink ask for (none by default)."""
    from runtime.live.vmc import VmcSender, parse_endpoint
    from runtime.rigs.output import BlendShapes

    sinks = []
    if vmc is not None and args.blendshapes != "parameters":
        shapes = BlendShapes(package, args.blendshapes, where=str(args.package))
        sinks.append(VmcSender(*vmc, shapes.names, weights=shapes))
    if args.livelink:
        from runtime.live.livelink import LiveLinkSender

        host, port = parse_endpoint(args.livelink, "--livelink", "127.0.0.1:11111")
        sinks.append(LiveLinkSender(host, port, BlendShapes(package, "arkit", where=str(args.package)),
                                    subject=package.speaker))
    return sinks


async def _serve(args, package, model, three, vmc, limits, sinks=()):
    from runtime.live.server import LiveServer

    server = LiveServer(package, model=model, host=args.host, port=args.port, token=args.token, three=three,
                        vmc=vmc, limits=limits, origins=args.allow_origin, sinks=sinks)
    try:
        await server.start()
    except OSError as error:
        raise ServeError(f"--host/--port: cannot listen on {args.host}:{args.port}: {error.strerror or error}") from None
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    try:
        if not args.quiet:
            token = " (add ?token=TOKEN)" if args.token else ""
            vmc_text = f", VMC to {vmc[0]}:{vmc[1]}" if vmc else ""
            vmc_text += "".join(f", {s.label} to {s.host}:{s.port}" for s in sinks)
            print(f"talkinghead serve: {package.speaker} at {server.url}{token}; publish to "
                  f"ws://{server.url[len('http://'):]}?role=publish{vmc_text}; Ctrl-C stops", flush=True)
        await stop.wait()
    finally:
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(signum)
        await server.stop()
    if not args.quiet:
        s = server.stats
        print(f"talkinghead serve: stopped; {s.frames} frames, {s.errors} errors, {s.dropped} dropped, "
              f"{s.connections} connections", flush=True)
    return 0
