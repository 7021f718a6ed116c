"""Playback pipelines that compose runtime (package, tracks, renderer) with render (outputs)."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from runtime.errors import InputError

IMAGE_SUFFIXES = (".png", ".exr", ".tif", ".tiff", ".jpg", ".jpeg")


class PlaybackError(InputError):
    """A playback request that cannot be carried out as given (bad output name, no frames)."""


@dataclass(frozen=True)
class View:
    """How to look at the head: the renderer options shared by ``play``, ``render`` and ``demo``.

    ``view`` ('full', 'upper', 'head'), ``zoom`` and ``orbit`` ((yaw, pitch) degrees) frame the
    preset camera (see :class:`runtime.renderer.Renderer`).
    """

    size: tuple = (512, 512)
    camera: str = "front"
    view: str = "full"
    zoom: float = 1.0
    orbit: tuple = (0.0, 0.0)
    samples: int = 4
    background: tuple | None = (1.0, 1.0, 1.0)  # None: transparent RGBA
    backend: str = "auto"

    def renderer(self, package, *, allow_transparent=True):
        from runtime.renderer import Renderer

        transparent = self.background is None
        if transparent and not allow_transparent:
            raise PlaybackError("a transparent background needs an image output (.png, .exr, .tif), not video")
        return Renderer(
            package, size=self.size, camera=self.camera, view=self.view, zoom=self.zoom, orbit=self.orbit,
            samples=self.samples,
            background=None if transparent else self.background, transparent=transparent, backend=self.backend,
        )


@dataclass(frozen=True)
class PlayResult:
    output: Path
    frames: int
    fps: float
    duration: float
    seconds: float
    clamped: int


def _is_video(output):
    return Path(output).suffix.lower() in (".mp4", ".m4v", ".mov")


def _open_sink(output, *, fps, size, audio, total, quiet):
    from render.images import ImageSequenceWriter
    from render.video import VideoWriter

    text = str(output)
    if _is_video(output):
        return VideoWriter(output, fps=fps, size=size, audio=audio, total=total, quiet=quiet)
    if Path(text).suffix.lower() in IMAGE_SUFFIXES:
        if audio is not None:
            raise PlaybackError(f"{output}: --audio needs a video output (.mp4)")
        if "%" not in text:
            raise PlaybackError(f"{output}: an image sequence needs a frame field such as frames/%05d.png")
        return ImageSequenceWriter(output, total=total, quiet=quiet)
    raise PlaybackError(f"{output}: expected an .mp4 video or an image pattern such as frames/%05d.png")


def play(package, track, output, *, fps=25.0, view=View(), audio=None, interpolation="cubic", duration=None,
         quiet=False, max_frames=None, strict=False):
    """Render ``track`` on ``package`` into a video or an image sequence.

    Parameters
    ----------
    package : runtime.package.ConformationPackage
    track : runtime.tracks.Track
        Any parameter order, put on the package by :func:`runtime.tracks.map_to_package`:
        parameters the track lacks are 0, standard ones the package lacks are left out with a
        warning (an error with ``strict``), names no speaker has are an error. Head-pose
        channels turn and move the head.
    output : str or Path
        ``.mp4`` (H.264, yuv420p) or an image pattern with one ``%05d`` field.
    fps : float
        Output frame rate; the track is resampled to it.
    view : View
    audio : Path, optional
        Muxed into the video, cut or padded to its length.
    interpolation : {'linear', 'cubic'}
    duration : float, optional
        Seconds of video; default the track's duration (the last pose holds beyond it).
    quiet : bool
        No progress bar.
    max_frames : int, optional
        Refuse more frames than this (default :data:`runtime.limits.MAX_FRAMES`).
    strict : bool
        Refuse track channels the package lacks.

    Returns
    -------
    PlayResult
    """
    _check_audio(audio)
    started = time.perf_counter()
    with view.renderer(package, allow_transparent=not _is_video(output)) as renderer:
        result = play_on(
            renderer, package, track, output, fps=fps, audio=audio, interpolation=interpolation, duration=duration,
            quiet=quiet, max_frames=max_frames, strict=strict,
        )
    # The seconds a user waits include setting up the renderer.
    return replace(result, seconds=time.perf_counter() - started)


def play_on(renderer, package, track, output, *, fps=25.0, audio=None, interpolation="cubic", duration=None,
            quiet=False, max_frames=None, progress=None, strict=False):
    """:func:`play` with a renderer the caller owns, so many tracks share one (``batch``).

    Parameters
    ----------
    renderer : runtime.renderer.Renderer
        Made for ``package``; its size is the output's. A renderer on a host context needs
        that context current on this thread.
    package, track, output, fps, audio, interpolation, duration, quiet, max_frames, strict
        As for :func:`play`.
    progress : callable, optional
        Called as ``progress(done, total)`` after each frame is handed to the output.

    Returns
    -------
    PlayResult
    """
    from runtime.pose import eye_samples, head_pose_centre, head_pose_matrices, split_head_pose
    from runtime.tracks.mapping import clamp_to_package, map_to_package, on_package
    from runtime.tracks.timeline import resample

    _check_audio(audio)
    if renderer.components == 4 and _is_video(output):
        raise PlaybackError("a transparent background needs an image output (.png, .exr, .tif), not video")
    if not on_package(track, package):        # the CLI's readers give tracks already on it
        track = map_to_package(track, package, strict=strict)
    resampled, clamped = clamp_to_package(resample(track, fps, method=interpolation, duration=duration,
                                                   max_frames=max_frames), package)
    frames, pose = split_head_pose(resampled)
    poses = [None] * frames.n_samples if pose is None else head_pose_matrices(pose, head_pose_centre(package))
    # Every run frames its own poses (a batch worker's renderer may have framed another track's).
    renderer.frame_poses(None if pose is None else poses)
    eyes = eye_samples(resampled)
    started = time.perf_counter()
    width, height = renderer.size
    total = frames.n_samples
    # One image buffer for the whole run: the renderer reads back into it every frame.
    image = np.empty((height, width, renderer.components), np.uint8)
    with _open_sink(output, fps=fps, size=renderer.size, audio=audio, total=total, quiet=quiet) as sink:
        for done, (alpha, head_pose, eye) in enumerate(zip(frames.values, poses, eyes), 1):
            renderer.render(alpha, out=image, head_pose=head_pose, eyes=eye)
            sink.write(image)
            if progress is not None:
                progress(done, total)
    return PlayResult(
        output=Path(output), frames=total, fps=fps, duration=total / fps,
        seconds=time.perf_counter() - started, clamped=clamped,
    )


def _check_audio(audio):
    if audio is not None and not Path(audio).is_file():
        raise FileNotFoundError(2, "no such audio file", str(audio))


def stream(package, lines, output, *, fps=25.0, view=View(), paced=True, quiet=False, on_player=None,
           max_frames=None, strict=False):
    """Render stream lines (JSON lines or CSV) live into a video, images or raw RGB on stdout.

    Parameters
    ----------
    package : ConformationPackage
    lines : iterable of str
        The source, e.g. ``sys.stdin``.
    output : str or Path
        ``.mp4``, an image pattern, or ``-`` for raw RGB frames (H*W*3 bytes each) on stdout.
    paced : bool
        Follow the wall clock (drop frames when late) or render as fast as possible.
    on_player : callable, optional
        Called with the :class:`runtime.live.player.StreamPlayer` before it runs (the CLI hooks
        SIGINT/SIGTERM to its ``stop`` so the output is finalised).
    strict : bool
        Skip lines naming a parameter the package lacks, instead of ignoring that name.

    Returns
    -------
    runtime.live.player.StreamStats
    """
    import contextlib
    import sys

    from runtime.live.player import LineParser, RawSink, StreamPlayer
    from runtime.pose import eye_channels, head_pose_centre

    parser = LineParser(package.parameter_names, [p.min for p in package.parameters],
                        [p.max for p in package.parameters], speaker=package.speaker, strict=strict,
                        centre=head_pose_centre(package), eyes=eye_channels(package))
    raw = str(output) == "-"
    with view.renderer(package, allow_transparent=not raw and not _is_video(output)) as renderer:
        # A stream's poses are not known ahead: frame the head through a margin of turns and nods.
        renderer.frame_poses(stream_pose_margin(head_pose_centre(package)))
        player = StreamPlayer(renderer, parser, fps=fps, paced=paced, max_frames=max_frames)
        if on_player is not None:
            on_player(player)
        if raw:
            sink = contextlib.nullcontext(RawSink(sys.stdout.buffer))
        else:
            sink = _open_sink(output, fps=fps, size=view.size, audio=None, total=None, quiet=quiet)
        with sink as opened:
            stats = player.run(lines, opened)
            if stats.frames == 0:
                # Raised inside the sink's block, so a video or image sequence leaves nothing.
                raise PlaybackError(f"{output}: no valid frame in the input ({stats.lines} lines, {stats.skipped} "
                                    "skipped); nothing written")
            return stats


#: The head turns (yaw, degrees) and nods (pitch) a stream's framing keeps in view: a ``head``
#: view fits the head through every combination, so a live head moving this far stays whole.
STREAM_YAW, STREAM_PITCH = 20.0, 15.0


def stream_pose_margin(centre):
    """(9, 4, 4) head poses at yaw and pitch 0 and +-:data:`STREAM_YAW` / :data:`STREAM_PITCH`
    about ``centre`` (mm): the framing margin of a stream, whose poses come later."""
    from runtime.pose import pose_matrix

    return np.stack([pose_matrix(pitch, yaw, 0.0, centre=centre)
                     for yaw in (-STREAM_YAW, 0.0, STREAM_YAW) for pitch in (-STREAM_PITCH, 0.0, STREAM_PITCH)])


def render_still(package, alpha, output, *, view=View(), head_pose=None, eyes=None):
    """Render one pose to an image file (any format OpenImageIO writes); ``head_pose`` (4, 4)
    turns the head (:func:`runtime.pose.pose_matrix`), ``eyes`` ``{eye channel: value}`` moves
    the eyes (:data:`runtime.pose.EYE_CHANNELS`)."""
    from render.images import write_image

    if Path(output).suffix.lower() not in IMAGE_SUFFIXES:
        raise PlaybackError(f"{output}: expected an image file ({', '.join(IMAGE_SUFFIXES)})")
    with view.renderer(package) as renderer:
        renderer.frame_poses(None if head_pose is None else [head_pose])
        write_image(output, renderer.render(alpha, head_pose=head_pose, eyes=eyes))


def describe(package, path=None):
    """A readable multi-line summary of a package (``talkinghead info``)."""
    lines = []
    title = f"{path}: " if path is not None else ""
    lines.append(f"{title}speaker {package.speaker!r}")
    extent = package.mean.max(axis=0) - package.mean.min(axis=0)
    lines.append(
        f"  mesh        {package.n_vertices} vertices, {len(package.faces)} faces, "
        f"{extent[0]:.0f} x {extent[1]:.0f} x {extent[2]:.0f} {package.units}"
    )
    from runtime.parameters import PARAMETER_NAMES

    standard = [n for n in PARAMETER_NAMES if n in package.parameter_names]
    lacks = [n for n in PARAMETER_NAMES if n not in package.parameter_names]
    extra = [n for n in package.parameter_names if n not in PARAMETER_NAMES]
    lines.append(f"  parameters  {package.n_parameters} (SD units): {len(standard)} of the standard six"
                 + (f", lacks {', '.join(lacks)}" if lacks else "")
                 + (f"; its own: {', '.join(extra)}" if extra else ""))
    for p, mode in zip(package.parameters, package.basis):
        travel = float(np.linalg.norm(mode, axis=1).max())
        lines.append(
            f"    {p.name:<12} [{p.min:+.1f}, {p.max:+.1f}]  max travel {travel:.1f} {package.units}/SD"
            + (f"  {p.description}" if p.description else "")
        )
    if package.textures is None:
        lines.append("  textures    none")
    else:
        k, h, w, c = package.textures.images.shape
        lines.append(
            f"  textures    {k} x {w}x{h} {'RGBA' if c == 4 else 'RGB'} {package.textures.images.dtype}, "
            f"mode {package.textures.mode}"
        )
    if package.organs:
        lines.append(f"  organs      {len(package.organs)}")
        lines += [f"    {_organ_summary(o)}" for o in package.organs]
    if package.calibration is not None:
        lines += _calibration_lines(package.calibration)
    for label, entries in (("landmarks", package.landmarks), ("fdp points", package.fdp), ("fleshpoints", package.fleshpoints)):
        if entries:
            names = ", ".join(list(entries)[:6]) + (", ..." if len(entries) > 6 else "")
            lines.append(f"  {label:<11} {len(entries)}: {names}")
    if package.fapu:
        lines.append("  fapu        " + ", ".join(f"{k} {v:.4g}" for k, v in package.fapu.items()))
    if package.provenance:
        lines.append("  provenance")
        for key, value in package.provenance.items():
            text = value if isinstance(value, str) else repr(value)
            lines.append(f"    {key}: {text if len(text) <= 100 else text[:97] + '...'}")
    return "\n".join(lines)


def _calibration_lines(c):
    """``info``'s lines about a package's calibration against a rig (``talkinghead calibrate``)."""
    rig = ", ".join(f"{k} {v}" for k, v in c.rig.items()) or "unrecorded"
    names = ", ".join(c.names[:6]) + (" ..." if len(c.names) > 6 else "")
    return [f"  calibration {c.scheme}, {len(c.names)} shapes ({names}); {c.method} fit, residual {c.residual_mm:.2f} mm",
            f"    rig       {rig}"]


def _organ_summary(organ):
    """``lower_teeth   1792 vertices, 3528 faces, rigid: jaw_open, jaw_advance`` for ``info``."""
    from runtime.package import LinearMotion

    if isinstance(organ.motion, LinearMotion):
        how = "linear"
    elif organ.motion.steps:
        how = "rigid: " + ", ".join(step.parameter for step in organ.motion.steps)
    else:
        how = "fixed to the skull"
    return f"{organ.name:<12}  {len(organ.vertices)} vertices, {len(organ.faces)} faces, {how}"
