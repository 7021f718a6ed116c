"""Option types and options several command families share, so no command module imports another.

Each type turns the text a user typed into a value or an ``argparse.ArgumentTypeError`` (a usage
error: one line, exit 2), and carries a ``show`` function that writes a value back the way one
types it, which the help uses for defaults (``512x512``, ``#ffffff``).
"""

from __future__ import annotations

import argparse
import math

__all__ = ["add_framing", "add_max_frames", "add_quiet", "add_view_options", "colour", "orbit", "zoom", "frame_rate", "image_size",
           "non_negative_number", "package_output", "positive_number", "seed", "view_of", "whole_number"]


def _integer(text, at_least, what):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, found {text!r}") from None
    if value < at_least:
        raise argparse.ArgumentTypeError(f"expected {what}, found {text!r}")
    return value


def whole_number(text):
    """A count: an integer >= 1."""
    return _integer(text, 1, "a whole number >= 1")


def seed(text):
    """A random seed: an integer >= 0 (numpy's generators take no negative seeds)."""
    return _integer(text, 0, "an integer >= 0")


def positive_number(text):
    """A positive finite number (a frame rate, say)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, found {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, found {text!r}")
    return value


positive_number.show = lambda value: f"{value:g}"

#: The slowest frame rate a command takes: one frame per 100 s. Video containers store the rate
#: as a fraction with a bounded denominator, and a slower "animation" is a still.
MIN_FRAME_RATE = 0.01


def frame_rate(text):
    """Frames per second: a finite number >= :data:`MIN_FRAME_RATE` (the frame-count limit
    bounds it from above, with the duration)."""
    value = positive_number(text)
    if value < MIN_FRAME_RATE:
        raise argparse.ArgumentTypeError(f"expected a frame rate of at least {MIN_FRAME_RATE:g} fps, found {text!r}")
    return value


frame_rate.show = positive_number.show


def non_negative_number(text):
    """A finite number >= 0 (a threshold, say)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, found {text!r}") from None
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, found {text!r}")
    return value


non_negative_number.show = positive_number.show


def package_output(text):
    """A package file to write: a path ending in ``.cpkg`` (a typo must not overwrite a track)."""
    from pathlib import Path

    path = Path(text)
    if path.suffix.lower() != ".cpkg":
        raise argparse.ArgumentTypeError(f"expected a package name ending in .cpkg, found {text!r}")
    return path


def image_size(text):
    """``WIDTHxHEIGHT`` in pixels, 16 to 8192 each."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 512x512, found {text!r}") from None
    if not (16 <= width <= 8192 and 16 <= height <= 8192):
        raise argparse.ArgumentTypeError(f"expected sizes between 16 and 8192, found {text!r}")
    return width, height


image_size.show = lambda size: f"{size[0]}x{size[1]}"


def colour(text):
    """``#rrggbb`` as (r, g, b) in [0, 1], or ``transparent`` as None."""
    value = text.lstrip("#")
    if text == "transparent":
        return None
    try:
        if len(value) != 6:
            raise ValueError
        return tuple(int(value[i : i + 2], 16) / 255.0 for i in (0, 2, 4))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected #rrggbb or 'transparent', found {text!r}") from None


colour.show = lambda rgb: "transparent" if rgb is None else "#" + "".join(f"{round(255 * c):02x}" for c in rgb)


def add_max_frames(parser):
    """``--max-frames N``: the bound on the frames one request may ask for."""
    from runtime.limits import MAX_FRAMES

    parser.add_argument("--max-frames", type=whole_number, default=MAX_FRAMES, metavar="N",
                        help="refuse a request for more frames than this, before any work")


def zoom(text):
    """A zoom factor: a number from 0.1 to 10 (1: the view as fitted)."""
    from runtime.camera import ZOOM_RANGE

    value = positive_number(text)
    if not ZOOM_RANGE[0] <= value <= ZOOM_RANGE[1]:
        raise argparse.ArgumentTypeError(f"expected a zoom from {ZOOM_RANGE[0]:g} to {ZOOM_RANGE[1]:g}, found {text!r}")
    return value


zoom.show = positive_number.show


def orbit(text):
    """``YAW,PITCH`` in degrees: the camera turned about the head (pitch within +-80)."""
    from runtime.camera import MAX_ORBIT_PITCH

    try:
        yaw, pitch = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected YAW,PITCH in degrees such as 30,10, found {text!r}") from None
    if not (math.isfinite(yaw) and math.isfinite(pitch) and abs(pitch) <= MAX_ORBIT_PITCH):
        raise argparse.ArgumentTypeError(f"expected a finite YAW and a PITCH within +-{MAX_ORBIT_PITCH:g} degrees, "
                                         f"found {text!r}")
    return yaw, pitch


orbit.show = lambda angles: f"{angles[0]:g},{angles[1]:g}"

#: --view choices (runtime.camera.VIEWS, listed here so the parser needs no runtime import).
VIEWS = ("head", "upper", "full")


def add_framing(group, *, view="full"):
    """``--view``, ``--zoom`` and ``--orbit`` on a parser or argument group: what the camera
    frames, how close, from where (``batch``: the defaults of jobs that do not say)."""
    group.add_argument("--view", choices=VIEWS, default=view,
                       help="what the camera frames: head (the face filling the frame, the whole head kept in\n"
                       "view through the track's head pose), upper (head and shoulders), full (the whole mesh)")
    group.add_argument("--zoom", type=zoom, default=1.0, metavar="Z", help="magnify the view (2: twice as large)")
    group.add_argument("--orbit", type=orbit, default=(0.0, 0.0), metavar="YAW,PITCH",
                       help="turn the camera about the head, degrees: yaw toward the subject's left, pitch from above")


def add_view_options(parser, *, view="full"):
    """The view options of everything that renders: size, camera, framing, MSAA, background, backend."""
    group = parser.add_argument_group("view")
    group.add_argument("--size", type=image_size, default=(512, 512), metavar="WxH", help="image size in pixels")
    group.add_argument(
        "--camera", choices=("front", "three_quarter", "profile"), default="front", help="camera preset"
    )
    add_framing(group, view=view)
    group.add_argument("--samples", type=int, choices=(0, 2, 4, 8), default=4, help="MSAA samples (0: off)")
    group.add_argument(
        "--background", type=colour, default=(1.0, 1.0, 1.0), metavar="#RRGGBB",
        help="background colour, or 'transparent' for RGBA output (images only)",
    )
    group.add_argument(
        "--backend", choices=("auto", "egl", "osmesa"), default="auto",
        help="headless OpenGL backend (auto: EGL, then OSMesa)",
    )


def view_of(args):
    """The :class:`talkinghead.playback.View` the view options ask for."""
    from .playback import View

    return View(
        size=args.size, camera=args.camera, view=args.view, zoom=args.zoom, orbit=tuple(args.orbit),
        samples=args.samples, background=args.background, backend=args.backend,
    )


def add_quiet(parser):
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def add_strict(parser):
    """``--strict``: refuse track channels the speaker lacks instead of ignoring them."""
    parser.add_argument(
        "--strict", action="store_true",
        help="refuse a track channel that is not a parameter of this speaker (default: leave it\n"
        "out with a warning, e.g. larynx on a speaker built without throat markers)",
    )
