"""Video files through PyAV: H.264 (libx264, yuv420p) in MP4, with optional AAC audio.

The audio comes from any file FFmpeg decodes (normally a WAV). It is decoded and resampled
as the video is written, and cut or padded with silence so that it lasts exactly as long as
the video (``n_frames / fps``). Both start at t = 0.

Sizes: H.264 in yuv420p subsamples chroma by 2 in both directions, so width and height must
be even; an odd size is refused with a clear error rather than padded silently (render at
an even size).

Colour: frames are RGB (sRGB-encoded uint8) converted to limited-range BT.601 YUV by
swscale, the conversion a PyAV/FFmpeg decoder inverts by default.

The file is written to a temporary file in the destination folder and renamed into place
only when the ``with`` block and the encode finish without error; on any error, including
KeyboardInterrupt, the temporary is removed and no output appears.

Overlap: :meth:`VideoWriter.write` copies the frame into one of a few preallocated buffers
and returns; a worker thread converts, encodes (libx264 releases the GIL) and muxes, so the
caller renders frame k + 1 while frame k is encoded. The bounded pool keeps memory flat: when
every buffer is waiting for the encoder, ``write`` blocks. An encoder error is raised by the
next ``write`` or by ``close``.
"""

from __future__ import annotations

import queue
import threading
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from runtime import atomic

from .progress import progress_bar
from runtime.errors import InputError

__all__ = ["AAC_SAMPLE_RATES", "AudioInputError", "VideoSettingsError", "VideoWriter"]

# Rates the AAC encoder supports; any other input rate is resampled to 48 kHz.
AAC_SAMPLE_RATES = (96000, 88200, 64000, 48000, 44100, 32000, 24000, 22050, 16000, 12000, 11025, 8000)
_AAC_FRAME = 1024  # samples per AAC frame (per channel)


class AudioInputError(InputError):
    """An audio file cannot be used; the message names the file and the reason."""


class VideoSettingsError(InputError):
    """Video settings the encoder cannot take (an odd size for H.264, a bad fps), or no frames."""


class _Aborted(Exception):
    """Set as the worker's error by abort(): it skips the frames still queued."""


def _fps_fraction(fps):
    """fps as an exact Fraction (29.97 -> 2997/100), positive."""
    try:
        value = Fraction(fps).limit_denominator(100000) if not isinstance(fps, Fraction) else fps
    except (TypeError, ValueError, OverflowError):
        raise VideoSettingsError(f"fps must be a positive finite number, got {fps!r}") from None
    if not value > 0:
        raise VideoSettingsError(f"fps must be a positive finite number, got {fps!r}")
    return value


class _AudioFeed:
    """Decoded, resampled audio handed out in exact sample counts, silence after the end.

    Samples are ``(channels, n)`` float32 planar, at ``rate`` Hz.
    """

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(2, "audio file not found", str(self.path))
        try:
            self._container = av.open(str(self.path))
        except av.FFmpegError as exc:
            raise AudioInputError(f"{self.path}: cannot open as audio: {_ffmpeg_reason(exc)}") from None
        try:
            if not self._container.streams.audio:
                raise AudioInputError(f"{self.path}: expected an audio stream, found none")
            stream = self._container.streams.audio[0]
            rate = stream.codec_context.sample_rate
            channels = stream.codec_context.channels
            if not rate or not channels:
                raise AudioInputError(f"{self.path}: audio stream has no sample rate or channel count")
            self.rate = rate if rate in AAC_SAMPLE_RATES else 48000
            self.layout = "mono" if channels == 1 else "stereo"
            self.channels = 1 if channels == 1 else 2
            self._resampler = av.AudioResampler(format="fltp", layout=self.layout, rate=self.rate)
            self._frames = self._container.decode(stream)
            self._chunks = []
            self._buffered = 0
            self._exhausted = False
        except BaseException:
            self._container.close()
            raise

    def _pull(self):
        """Decode one more input frame into the buffer; False once the input is spent."""
        if self._exhausted:
            return False
        try:
            frame = next(self._frames)
        except StopIteration:
            frame = None
        except av.FFmpegError as exc:
            raise AudioInputError(f"{self.path}: cannot decode audio: {exc}") from None
        # resample(None) flushes the samples the resampler still holds.
        for out in self._resampler.resample(frame):
            chunk = out.to_ndarray().reshape(self.channels, -1).astype(np.float32, copy=False)
            self._chunks.append(chunk)
            self._buffered += chunk.shape[1]
        if frame is None:
            self._exhausted = True
        return True

    def take(self, n):
        """The next ``n`` samples, ``(channels, n)`` float32; silence once the input ends."""
        while self._buffered < n and self._pull():
            pass
        data = (
            np.concatenate(self._chunks, axis=1) if self._chunks else np.zeros((self.channels, 0), np.float32)
        )
        out, rest = data[:, :n], data[:, n:]
        self._chunks = [rest] if rest.shape[1] else []
        self._buffered = rest.shape[1]
        if out.shape[1] < n:
            out = np.concatenate([out, np.zeros((self.channels, n - out.shape[1]), np.float32)], axis=1)
        return out

    def close(self):
        self._container.close()


def audio_duration(path):
    """Length of the first audio stream of a file, seconds.

    Raises
    ------
    FileNotFoundError, AudioInputError
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "audio file not found", str(path))
    try:
        with av.open(str(path)) as container:
            if not container.streams.audio:
                raise AudioInputError(f"{path}: expected an audio stream, found none")
            stream = container.streams.audio[0]
            if stream.duration is not None and stream.time_base is not None:
                return float(stream.duration * stream.time_base)
            if container.duration is not None:
                return container.duration / 1e6
            # No duration in the header: count the decoded samples.
            return sum(frame.samples for frame in container.decode(stream)) / stream.codec_context.sample_rate
    except av.FFmpegError as exc:
        raise AudioInputError(f"{path}: cannot open as audio: {_ffmpeg_reason(exc)}") from None


class VideoWriter:
    """Encode RGB frames to an H.264 MP4, optionally with an audio track.

    Parameters
    ----------
    path : str or Path
        Output file (``.mp4``).
    fps : float or Fraction
        Frame rate of the video (the track's frame rate).
    size : (int, int)
        ``(width, height)`` in pixels; both even.
    audio : str or Path, optional
        Audio file (WAV or anything FFmpeg decodes). Encoded as AAC at its own sample rate
        (48 kHz if AAC cannot use that rate), mono stays mono and more channels become
        stereo; cut or padded with silence to the video's duration.
    crf : int
        x264 constant rate factor, 0 (lossless) .. 51; 18 is visually lossless.
    preset : str
        x264 speed preset (``'ultrafast'`` .. ``'veryslow'``).
    threads : int, optional
        x264 threads (``threads`` option); default None lets x264 choose (1.5 per core, with
        frame threading). 1 keeps the encoder on one core beside the renderer.
    buffers : int
        Frames that may wait for the encoder (preallocated, >= 1; default 3).
    total : int, optional
        Expected number of frames, for the progress bar.
    quiet : bool
        No progress bar. Otherwise a bar is shown when stderr is a terminal.

    Raises
    ------
    VideoSettingsError
        Odd or non-positive size, bad fps.
    ValueError
        Bad crf, threads or buffers (programming errors).
    FileNotFoundError, AudioInputError
        Missing or undecodable audio file (raised here, before any frame is rendered).

    Examples
    --------
    >>> with VideoWriter("out.mp4", fps=25, size=(640, 480), audio="speech.wav") as video:  # doctest: +SKIP
    ...     for frame in frames:          # (480, 640, 3) uint8, row 0 at the top
    ...         video.write(frame)
    """

    def __init__(self, path, *, fps, size, audio=None, crf=18, preset="medium", total=None, quiet=False,
                 threads=None, buffers=3):
        self.path = Path(path)
        self.fps = _fps_fraction(fps)
        width, height = (int(v) for v in size)
        if width <= 0 or height <= 0:
            raise VideoSettingsError(f"{self.path}: video size must be positive, got {width}x{height}")
        if width % 2 or height % 2:
            raise VideoSettingsError(
                f"{self.path}: H.264 with yuv420p needs an even width and height, got {width}x{height}: "
                f"use --size {width + width % 2}x{height + height % 2} (or an image sequence)"
            )
        if not (isinstance(crf, int) and 0 <= crf <= 51):
            raise ValueError(f"crf must be an integer in 0..51, got {crf!r}")
        if threads is not None and not (isinstance(threads, int) and threads >= 0):
            raise ValueError(f"threads must be None or an integer >= 0 (0: x264 chooses), got {threads!r}")
        if not (isinstance(buffers, int) and buffers >= 1):
            raise ValueError(f"buffers must be an integer >= 1, got {buffers!r}")
        self._threads, self._n_buffers = threads, buffers
        self._worker = self._work = self._free = self._error = None
        self.size = (width, height)
        self.audio_path = None if audio is None else Path(audio)
        self.n_frames = 0
        self._crf, self._preset = crf, preset
        self._total, self._quiet = total, quiet
        self._container = self._tmp = self._audio = self._bar = None
        self._audio_sent = 0
        if self.audio_path is not None:
            # Open (and close) now so a bad audio file fails before any rendering starts.
            _AudioFeed(self.audio_path).close()

    # -- lifetime -------------------------------------------------------------------------

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    def open(self):
        """Create the temporary output and its streams (``with`` does this)."""
        if self._container is not None:
            raise RuntimeError(f"{self.path}: video writer is already open")
        self._tmp = str(atomic.reserve(self.path, suffix=".mp4"))
        try:
            # +faststart moves the index to the front so players can start before the end.
            self._container = av.open(self._tmp, mode="w", format="mp4", options={"movflags": "+faststart"})
            video = self._container.add_stream("libx264", rate=self.fps)
            video.width, video.height = self.size
            video.pix_fmt = "yuv420p"
            options = {"crf": str(self._crf), "preset": self._preset}
            if self._threads is not None:
                options["threads"] = str(self._threads)
            video.options = options
            self._video = video
            if self.audio_path is not None:
                self._audio = _AudioFeed(self.audio_path)
                stream = self._container.add_stream("aac", rate=self._audio.rate)
                stream.codec_context.layout = self._audio.layout
                stream.codec_context.format = "fltp"
                self._audio_stream = stream
            self._bar = progress_bar(total=self._total, desc=self.path.name, unit="frame", quiet=self._quiet)
            width, height = self.size
            self._free = queue.Queue()
            for _ in range(self._n_buffers):
                self._free.put(np.empty((height, width, 3), dtype=np.uint8))
            self._work = queue.Queue()
            self._error = None
            self._worker = threading.Thread(target=self._encode_loop, name=f"encode {self.path.name}", daemon=True)
            self._worker.start()
        except OSError as error:
            tmp = self._tmp
            self.abort()
            raise atomic.output_error(error, self.path, tmp) from error
        except BaseException:
            self.abort()
            raise

    def _encode_loop(self):
        """Worker: encode queued frames in order until the None sentinel; keep the first error."""
        encoded = 0
        while True:
            buffer = self._work.get()
            if buffer is None:
                return
            if self._error is None:
                try:
                    image = av.VideoFrame.from_ndarray(buffer, format="rgb24")
                    self._free.put(buffer)  # from_ndarray copied it: the caller may refill it
                    buffer = None
                    image.pts = encoded
                    image.time_base = 1 / self.fps
                    for packet in self._video.encode(image.reformat(format="yuv420p")):
                        self._container.mux(packet)
                    encoded += 1
                    self._encode_audio_until(encoded)
                except BaseException as error:  # handed to the caller's thread, raised there
                    self._error = error
            if buffer is not None:
                self._free.put(buffer)

    def _raise_worker_error(self):
        # Kept (the worker skips the frames after it) until abort(), which the failing with
        # block runs. A write error names the user's path, not the temporary file.
        if isinstance(self._error, OSError):
            raise atomic.output_error(self._error, self.path, self._tmp) from self._error
        if self._error is not None:
            raise self._error

    def _stop_worker(self):
        """Let the worker finish what is queued and wait for it."""
        if self._worker is not None:
            self._work.put(None)
            self._worker.join()
            self._worker = None

    def write(self, frame):
        """Encode one frame.

        Parameters
        ----------
        frame : (H, W, 3) or (H, W, 4) uint8 array
            RGB (alpha is dropped), row 0 at the top, ``(W, H) == size``.
        """
        if self._container is None:
            raise RuntimeError(f"{self.path}: video writer is not open (use it in a with block)")
        frame = np.asarray(frame)
        width, height = self.size
        if (
            frame.dtype != np.uint8
            or frame.ndim != 3
            or frame.shape[:2] != (height, width)
            or frame.shape[2] not in (3, 4)
        ):
            raise ValueError(
                f"{self.path}: frame {self.n_frames} must be ({height}, {width}, 3|4) uint8, "
                f"got {frame.shape} {frame.dtype}"
            )
        self._raise_worker_error()
        # Blocks while every buffer waits for the encoder (memory stays bounded).
        buffer = self._free.get()
        np.copyto(buffer, frame[:, :, :3])
        self._work.put(buffer)
        self.n_frames += 1
        if self._bar is not None:
            self._bar.update(1)

    def _encode_audio_until(self, n_frames, *, final=False):
        """Encode audio up to the end of frame ``n_frames - 1`` (whole AAC frames unless final)."""
        if self._audio is None:
            return
        end = int(round(n_frames / self.fps * self._audio.rate))
        while self._audio_sent < end:
            n = min(_AAC_FRAME, end - self._audio_sent)
            if n < _AAC_FRAME and not final:
                # Keep AAC frames full-size; the short remainder goes out at close.
                break
            samples = self._audio.take(n)
            frame = av.AudioFrame.from_ndarray(samples, format="fltp", layout=self._audio.layout)
            frame.sample_rate = self._audio.rate
            frame.pts = self._audio_sent
            frame.time_base = Fraction(1, self._audio.rate)
            for packet in self._audio_stream.encode(frame):
                self._container.mux(packet)
            self._audio_sent += n

    def close(self):
        """Flush the encoders, finish the file and move it into place."""
        if self._container is None:
            return
        try:
            self._stop_worker()
            self._raise_worker_error()
            if self.n_frames == 0:
                raise VideoSettingsError(f"{self.path}: no frames were written; refusing to create an empty video")
            for packet in self._video.encode(None):
                self._container.mux(packet)
            if self._audio is not None:
                self._encode_audio_until(self.n_frames, final=True)
                for packet in self._audio_stream.encode(None):
                    self._container.mux(packet)
            self._container.close()
            self._container = None
            atomic.commit(self._tmp, self.path)
            self._tmp = None
        except OSError as error:             # a full disk while flushing: name the user's path
            raise atomic.output_error(error, self.path, self._tmp) from error
        finally:
            self.abort()

    def abort(self):
        """Stop without output: close everything and remove the temporary file."""
        if self._worker is not None:
            # Drop what is queued (it would be discarded anyway), then stop the worker.
            self._error = self._error or _Aborted()
            self._stop_worker()
        self._error = None
        for closer in (self._container, self._audio):
            if closer is not None:
                try:
                    closer.close()
                except (av.FFmpegError, OSError):
                    pass  # the file is being discarded; its close error adds nothing
        self._container = self._audio = None
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if self._tmp is not None:
            atomic.discard(self._tmp)
        self._tmp = None

    @property
    def duration(self):
        """Seconds of video written so far, ``n_frames / fps``."""
        return float(self.n_frames / self.fps)


def _ffmpeg_reason(error):
    """FFmpeg's words for an error, without its errno (``[Errno 1094995529]`` means nothing to a user)."""
    return getattr(error, "strerror", None) or str(error)
