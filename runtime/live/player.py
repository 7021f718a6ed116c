"""Live streaming: parameter lines in, frames out, paced to the wall clock.

Sources are lines of text (``sys.stdin`` in ``talkinghead stream``):

- JSON lines ``{"t": 0.04, "alpha": {"jaw_open": 1.2}}`` (``t`` in seconds, optional in paced
  mode; absent parameters are 0; the head-pose channels ``head_pitch`` ... ``head_z`` of
  :mod:`runtime.tracks` may sit among them and turn the head), or
- CSV lines after a header ``t,jaw_open,lip_open,...`` (``time`` is accepted for ``t``).

A line that cannot be used (bad JSON, a non-number, an unknown parameter, NaN) is a
:class:`StreamWarning` naming its line number, and the stream goes on. A standard parameter
the speaker lacks (``larynx`` on a speaker built without throat markers) is left out, said once
per name (:class:`runtime.parameters.ParameterWarning`); with ``strict`` its lines are skipped.

Pacing. In **paced** mode frame ``k`` is due at ``start + k / fps`` on the wall clock; it shows
the newest pose received by then. When input lags, the last pose is held; when rendering lags
(a frame finishes after the next one was due) the frames that could not be made in time are
dropped and counted — a sink that needs a constant frame rate (MP4) repeats the last image in
their place so the video keeps the wall clock's timing. In **as-fast-as-possible** mode frame
``k`` shows the pose at stream time ``k / fps`` (the newest sample with ``t <= k / fps``) and is
rendered as soon as that pose is known; nothing is dropped.

A sink is any object with ``write(image)`` (and optionally ``constant_rate = True``); the CLI
builds them from ``render`` (MP4, PNG sequence) or uses :class:`RawSink` (raw RGB bytes to a
binary stream). Stopping (end of input, or :meth:`StreamPlayer.stop` from a signal handler)
returns normally, so the caller's ``with`` block finalises the output.

The per-frame path allocates nothing: the image buffer is allocated once and rendered into.
In as-fast-as-possible mode the reader waits when :data:`FAST_QUEUE_SAMPLES` parsed samples
are ahead of the renderer, so memory stays flat however fast the source is; in paced mode
the reader never waits (the newest pose must be seen on time).
"""

from __future__ import annotations

import json
import math
import queue
import threading
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from runtime.errors import InputError, OutputError
from runtime.limits import check_frame_count
from runtime.parameters import ParameterWarning, alpha_vector, ignored_note, sort_names
from runtime.pose import HEAD_CHANNELS, clamp_eyes, clamp_head_pose, pose_matrix, split_eye_values, split_head_values
from runtime.tracks.timeline import clamp_values

#: Parsed samples the reader may be ahead of the renderer in as-fast-as-possible mode.
FAST_QUEUE_SAMPLES = 64


#: Longest stream line, characters: a line over it is skipped without being held in memory
#: (a frame of every parameter of a large package is a few kilobytes).
MAX_LINE = 1 << 20


class _LongLine(str):
    """Stands for a line over :data:`MAX_LINE` that was read past, not kept."""


def bounded_lines(source, limit=MAX_LINE):
    """The lines of ``source``, each over ``limit`` characters replaced by a :class:`_LongLine`.

    A text stream (anything with ``readline(size)``, as ``sys.stdin``) is read at most
    ``limit + 1`` characters at a time, so a line of any length costs no more memory than that;
    another iterable of str is passed through with long lines replaced.
    """
    readline = getattr(source, "readline", None)
    if readline is None:
        for text in source:
            yield _LongLine() if len(text.rstrip("\r\n")) > limit else text
        return
    while True:
        text = readline(limit + 1)
        if not text:
            return
        if len(text) <= limit or (len(text) == limit + 1 and text.endswith("\n")):
            yield text
            continue
        while text and not text.endswith("\n"):  # read past the rest of the line
            text = readline(limit + 1)
        yield _LongLine()


class StreamWarning(UserWarning):
    """A stream line that was skipped (its number and the reason are in the message)."""


class StreamSourceError(InputError):
    """The stream's input cannot be read (a closed stdin, bytes that are not text)."""


@dataclass
class Sample:
    """One parsed stream line: ``t`` in seconds (None when absent), alpha (P,), when it was read,
    its head pose ((4, 4), None when the line has no head-pose channel) and its eye channels
    (``{name: value}`` the speaker follows, None when none)."""

    line: int
    t: float | None
    alpha: np.ndarray
    received: float
    pose: np.ndarray | None = None
    eyes: dict | None = None


@dataclass
class StreamStats:
    """What a stream run did.

    Attributes
    ----------
    frames : int
        Frames rendered.
    dropped : int
        Frames skipped because rendering lagged (paced mode only).
    lines, skipped : int
        Lines read, and lines skipped with a warning.
    latencies : list of float
        Seconds from reading a line to the end of the first frame that showed it.
    """

    frames: int = 0
    dropped: int = 0
    lines: int = 0
    skipped: int = 0
    latencies: list = field(default_factory=list)


class LineParser:
    """Turns stream lines into :class:`Sample` objects for one set of parameters.

    Parameters
    ----------
    parameter_names : sequence of str
        The package's parameters, in order.
    lo, hi : (P,) float arrays
        Parameter ranges; values are clamped into them (the count is kept in ``clamped``).
    speaker : str, optional
        The speaker's name, for messages.
    strict : bool
        A line naming a standard parameter the speaker lacks is an error (the line is skipped)
        instead of that name being ignored.
    centre : (3,) float, optional
        The head pose's centre (:func:`runtime.pose.head_pose_centre`); without it head-pose
        channels count as absent on this speaker.
    eyes : sequence of str
        The eye channels the speaker follows (:func:`runtime.pose.eye_channels`); the others
        count as absent (said once, as for a parameter it lacks).
    """

    def __init__(self, parameter_names, lo, hi, *, speaker=None, strict=False, centre=None, eyes=(),
                 clock=time.perf_counter):
        self.names = tuple(parameter_names)
        self.eyes = tuple(eyes)
        self.centre = None if centre is None else np.asarray(centre, dtype=np.float64)
        self.speaker = speaker
        self.strict = strict
        self.ignored = set()
        self.lo = np.asarray(lo, dtype=np.float64)
        self.hi = np.asarray(hi, dtype=np.float64)
        self.clock = clock
        self.csv_columns = None
        self.clamped = 0

    def parse(self, number, text):
        """A Sample, or None for a blank/comment/header line; ValueError for a bad line."""
        try:
            return self._parse(number, text)
        except RecursionError:
            raise ValueError("invalid JSON (nested too deeply)") from None
        except OverflowError:
            # An integer written out in more digits than a float holds (1e999 as digits).
            raise ValueError("expected finite numbers, found an integer too large for a float") from None

    def _parse(self, number, text):
        text = text.strip()
        if not text or text.startswith("#"):
            return None
        received = self.clock()
        if text.startswith("{"):
            t, values = self._json(text)
        elif self.csv_columns is None:
            self._csv_header(text)
            return None
        else:
            t, values = self._csv(text)
        pose = None
        if self.centre is not None:
            values, head = split_head_values(values)
            if head:
                head, outside = clamp_head_pose(alpha_vector(head, HEAD_CHANNELS))  # as tracks: a turn, a metre
                self.clamped += int(outside.sum())
                pose = pose_matrix(*head, centre=self.centre)
        eyes = None
        if self.eyes:
            values, eyes = split_eye_values(values)
            ignored_eyes = [name for name in eyes if name not in self.eyes]
            self._note(set(ignored_eyes))
            for name, value in eyes.items():
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                    raise ValueError(f"{name}: expected a finite number, found {value!r}")
            eyes, moved = clamp_eyes({k: v for k, v in eyes.items() if k in self.eyes})
            self.clamped += len(moved)
            eyes = eyes or None
        ignored = set()
        alpha = alpha_vector(values, self.names, speaker=self.speaker, strict=self.strict, ignored=ignored)
        self._note(ignored)
        if t is not None and (not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t) or t < 0):
            raise ValueError(f"t: expected a finite time >= 0 in seconds, found {t!r}")
        alpha, outside = clamp_values(alpha, self.lo, self.hi)
        self.clamped += int(outside.sum())
        return Sample(number, None if t is None else float(t), alpha, received, pose, eyes)

    def _json(self, text):
        try:
            record = json.loads(text)
        except json.JSONDecodeError as error:
            raise ValueError(f"invalid JSON ({error.msg} at column {error.colno})") from None
        if not isinstance(record, dict) or not isinstance(record.get("alpha", {}), dict):
            raise ValueError('expected {"t": seconds, "alpha": {"name": value}}')
        unknown = set(record) - {"t", "alpha"}
        if unknown:
            raise ValueError(f"unknown fields {sorted(unknown)} (expected t and alpha)")
        return record.get("t"), record.get("alpha", {})

    def _csv_header(self, text):
        columns = [c.strip() for c in text.split(",")]
        if columns[0] in ("time",):
            columns[0] = "t"
        if columns[0] != "t":
            raise ValueError(f"a CSV stream starts with a header 't,<parameters>', found {text[:60]!r}")
        _, ignored = sort_names(columns[1:], self.names, speaker=self.speaker, strict=self.strict,
                                head=self.centre is not None, eyes=self.eyes, where="header")
        self._note(set(ignored))
        self.csv_columns = columns

    def _note(self, ignored):
        """Say once per name that a channel the speaker lacks is left out."""
        new = sorted(ignored - self.ignored)
        if new:
            self.ignored.update(new)
            warnings.warn(ignored_note(new, self.speaker), ParameterWarning, stacklevel=3)

    def _csv(self, text):
        fields = [f.strip() for f in text.split(",")]
        if len(fields) != len(self.csv_columns):
            raise ValueError(f"expected {len(self.csv_columns)} fields ({','.join(self.csv_columns)}), found {len(fields)}")
        try:
            numbers = [float(f) for f in fields]
        except ValueError:
            raise ValueError(f"expected numbers, found {text[:60]!r}") from None
        if not all(math.isfinite(v) for v in numbers):
            raise ValueError(f"expected finite numbers, found {text[:60]!r}")
        return numbers[0], dict(zip(self.csv_columns[1:], numbers[1:]))


class RawSink:
    """Raw frames to a binary stream (e.g. ``sys.stdout.buffer``): H*W*C bytes per frame, rows top first."""

    constant_rate = True

    def __init__(self, stream, name="stdout"):
        self.stream = stream
        self.name = name

    def write(self, image):
        try:
            self.stream.write(memoryview(np.ascontiguousarray(image)).cast("B"))
            self.stream.flush()
        except BrokenPipeError:
            raise                                    # the reader went away: the CLI ends quietly
        except OSError as error:                     # a full disk behind a redirection, say
            raise OutputError(error.errno, error.strerror or str(error), self.name) from error


class StreamPlayer:
    """Plays lines from a source through a renderer into a sink.

    Parameters
    ----------
    renderer : runtime.renderer.Renderer
        Its ``render(alpha, out=...)`` fills the preallocated image (``head_pose=`` too, for
        lines that carry head-pose channels).
    parser : LineParser
    fps : float
        Output frame rate.
    paced : bool
        True: follow the wall clock (live). False: as fast as possible, frames at stream time.
    clock : callable
        Monotonic seconds (tests pass a fake).
    max_frames : int, optional
        As fast as possible, a line whose time lies more frames ahead than this (default
        :data:`runtime.limits.MAX_FRAMES`) is skipped with a warning instead of rendered to.
    """

    def __init__(self, renderer, parser, *, fps=25.0, paced=True, clock=time.perf_counter, sleep=time.sleep,
                 max_frames=None):
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps!r}")
        self.max_frames = max_frames
        self._source_error = None
        self._ran = False
        self.renderer = renderer
        self.parser = parser
        self.fps = float(fps)
        self.paced = paced
        self.clock = clock
        self.sleep = sleep
        self._stop = threading.Event()
        width, height = renderer.size
        self.image = np.empty((height, width, renderer.components), np.uint8)
        self.stats = StreamStats()

    def stop(self):
        """Ask the run to finish after the current frame (safe from a signal handler)."""
        self._stop.set()

    # -------------------------------------------------------------------------------------

    def _reader(self, lines, samples):
        # Whatever happens to the source (a closed stdin, bytes that are not text), the end
        # sentinel goes out, so the frame loop never waits for a reader that is gone.
        try:
            for number, text in enumerate(bounded_lines(lines), 1):
                if self._stop.is_set():
                    break
                self.stats.lines += 1
                if isinstance(text, _LongLine):
                    self.stats.skipped += 1
                    warnings.warn(f"stream line {number}: longer than {MAX_LINE:,} characters; line skipped",
                                  StreamWarning, stacklevel=2)
                    continue
                try:
                    sample = self.parser.parse(number, text)
                    if sample is not None and sample.t is not None and not self.paced:
                        check_frame_count(sample.t * self.fps, what=f"t = {sample.t:g} s at {self.fps:g} fps",
                                          max_frames=self.max_frames)
                except ValueError as error:
                    self.stats.skipped += 1
                    warnings.warn(f"stream line {number}: {error}; line skipped", StreamWarning, stacklevel=2)
                    continue
                if sample is not None and not self._put(samples, sample):
                    return
        except (OSError, UnicodeDecodeError) as error:
            self._source_error = error
        finally:
            self._put(samples, None)

    def _get(self, samples):
        """The next queued sample; None at the end of the source or once stopped."""
        while not self._stop.is_set():
            try:
                return samples.get(timeout=0.1)
            except queue.Empty:
                continue
        return None

    def _put(self, samples, item):
        """Queue an item, waiting while a bounded queue is full; False once stopped."""
        while True:
            try:
                samples.put(item, timeout=0.1)
                return True
            except queue.Full:
                if self._stop.is_set():
                    return False

    def _frame(self, sample, sink, shown):
        # A renderer need only take head_pose when the stream moves the head.
        if sample.pose is None and sample.eyes is None:
            self.renderer.render(sample.alpha, out=self.image)
        elif sample.eyes is None:
            self.renderer.render(sample.alpha, out=self.image, head_pose=sample.pose)
        else:
            self.renderer.render(sample.alpha, out=self.image, head_pose=sample.pose, eyes=sample.eyes)
        sink.write(self.image)
        done = self.clock()
        for sample in shown:
            self.stats.latencies.append(done - sample.received)
        self.stats.frames += 1

    def run(self, lines, sink):
        """Read ``lines`` (an iterable of str) to the end or until :meth:`stop`; returns StreamStats.

        A player runs once: a second call raises RuntimeError (make a new player).
        """
        if self._ran:
            raise RuntimeError("a StreamPlayer runs once: make a new one for another stream")
        self._ran = True
        samples = queue.Queue(maxsize=0 if self.paced else FAST_QUEUE_SAMPLES)
        reader = threading.Thread(target=self._reader, args=(lines, samples), daemon=True)
        reader.start()
        if self.paced:
            self._run_paced(samples, sink)
        else:
            self._run_fast(samples, sink)
        if not self._stop.is_set():
            # The input ended: the reader has queued its end marker and is finishing; wait for
            # it so its counts (lines, clamped values, a source error) are final. Stopped, it
            # may be blocked reading stdin: a daemon thread, left to end with the process.
            reader.join()
        if self._source_error is not None:
            raise StreamSourceError(f"stream input: {self._source_error}") from self._source_error
        if self.parser.clamped:
            warnings.warn(f"clamped {self.parser.clamped} stream values to the parameter range", StreamWarning, stacklevel=2)
        return self.stats

    def _rest(self):
        """The neutral face, head at rest: what shows before the first sample."""
        return Sample(0, None, np.zeros(len(self.parser.names)), 0.0)

    def _run_paced(self, samples, sink):
        current = self._rest()
        period = 1.0 / self.fps
        start = None
        k = 0
        ended = False
        while not self._stop.is_set() and not ended:
            # Wait for the first sample before starting the clock, so a slow producer does not
            # begin the video with dropped frames.
            if start is None:
                first = self._get(samples)
                if first is None:
                    return
                current = first
                shown = [first]
                start = self.clock()
            else:
                shown = []
                due = start + k * period
                while True:
                    remaining = due - self.clock()
                    try:
                        sample = samples.get(timeout=max(remaining, 0.0)) if remaining > 0 else samples.get_nowait()
                    except queue.Empty:
                        break
                    if sample is None:
                        ended = True
                        break
                    current = sample
                    shown.append(sample)
                while not self._stop.is_set():
                    # One reading of the clock per wait: reading it twice, a loaded machine can
                    # pass the due time in between and ask for a negative sleep (a ValueError).
                    wait = due - self.clock()
                    if wait <= 0:
                        break
                    self.sleep(min(wait, period))
                if ended and not shown:
                    break
            self._frame(current, sink, shown)
            k += 1
            late = self.clock() - (start + k * period)
            if late > 0:
                # Rendering lagged past the next frame's due time: skip the frames missed.
                missed = int(late // period) + (1 if late % period > 0 else 0)
                self.stats.dropped += missed
                if getattr(sink, "constant_rate", False):
                    for _ in range(missed):
                        sink.write(self.image)
                k += missed

    def _run_fast(self, samples, sink):
        current = self._rest()
        period = 1.0 / self.fps
        k = 0
        pending = []
        while not self._stop.is_set():
            sample = self._get(samples)
            if sample is None:
                break
            t = k * period if sample.t is None else sample.t
            # Frames strictly before this sample's time show the pose before it: frame k is
            # the newest sample with t <= k / fps.
            while k * period < t - 1e-9 and not self._stop.is_set():
                self._frame(current, sink, pending)
                pending = []
                k += 1
            current = sample
            pending.append(sample)
            if abs(k * period - t) <= 1e-9 or sample.t is None:
                self._frame(current, sink, pending)
                pending = []
                k += 1
        if pending:
            self._frame(current, sink, pending)
