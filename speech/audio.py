"""Audio in and out: any file FFmpeg reads, as mono 16-bit PCM at the rate the aligner needs.

Decoding and resampling go through PyAV (FFmpeg's decoders and libswresample), so WAV of any
rate and sample format, FLAC, MP3, M4A/AAC, Ogg and the audio of a video file all read the same
way. :func:`speech_extent` finds where the speech is by short-time energy (10 ms frames),
:func:`write_wav` writes PCM WAV atomically with the standard library.
"""

from __future__ import annotations

import wave
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.atomic import atomic_path

from .errors import AudioError

__all__ = ["ALIGNER_RATE", "Audio", "SILENCE_DBFS", "frame_energy_db", "read_audio", "speech_extent", "write_wav"]

ALIGNER_RATE = 16000  # Hz, PocketSphinx's US English acoustic model
#: A recording whose loudest 10 ms frame is below this level (dB re full scale) is silent.
SILENCE_DBFS = -55.0
_FRAME = 0.010  # s, energy frame
_SPEECH_BELOW_PEAK_DB = 35.0  # a frame is speech when within this many dB of the loudest frame


@dataclass(frozen=True, eq=False)
class Audio:
    """Mono PCM: ``samples`` (N,) int16 at ``rate`` Hz."""

    samples: np.ndarray
    rate: int

    @property
    def duration(self):
        """Seconds."""
        return len(self.samples) / self.rate


def read_audio(path, *, rate=ALIGNER_RATE):
    """Decode the first audio stream of a file to mono int16 at ``rate``.

    Parameters
    ----------
    path : str or Path
        Anything FFmpeg decodes.
    rate : int
        Output sample rate, Hz.

    Returns
    -------
    Audio

    Raises
    ------
    FileNotFoundError
        No such file.
    AudioError
        Not readable as audio, no audio stream, no samples, or silent (loudest 10 ms frame
        below :data:`SILENCE_DBFS`).
    """
    import av

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such audio file", str(path))
    _check_wav_whole(path)
    chunks = []
    try:
        with av.open(str(path)) as container:
            if not container.streams.audio:
                raise AudioError(f"{path}: expected an audio stream, found none")
            stream = container.streams.audio[0]
            resampler = av.AudioResampler(format="s16", layout="mono", rate=int(rate))
            for frame in container.decode(stream):
                chunks += [f.to_ndarray().reshape(-1) for f in resampler.resample(frame)]
            chunks += [f.to_ndarray().reshape(-1) for f in resampler.resample(None)]
    except av.FFmpegError as error:
        raise AudioError(f"{path}: cannot read as audio: {getattr(error, 'strerror', None) or error}") from None
    samples = np.concatenate(chunks).astype(np.int16, copy=False) if chunks else np.zeros(0, np.int16)
    if samples.size == 0:
        raise AudioError(f"{path}: the audio is empty (no samples)")
    energy = frame_energy_db(samples, int(rate))
    loudest = float(energy.max()) if energy.size else -np.inf
    if loudest < SILENCE_DBFS:
        raise AudioError(f"{path}: the audio is silent (loudest 10 ms at {loudest:.0f} dBFS, speech needs "
                         f"more than {SILENCE_DBFS:.0f} dBFS)")
    return Audio(samples=samples, rate=int(rate))


def _check_wav_whole(path):
    """Raise AudioError when a RIFF WAVE file holds less audio than its header says (truncated).

    FFmpeg reads what is there without a word, and a recording cut short then fails later as a
    transcript that does not fit. Other formats are left to FFmpeg.
    """
    import struct

    size = path.stat().st_size
    with open(path, "rb") as stream:
        head = stream.read(12)
        if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"WAVE":
            return
        byte_rate = None
        while True:
            chunk = stream.read(8)
            if len(chunk) < 8:
                return
            name, length = chunk[:4], struct.unpack("<I", chunk[4:])[0]
            if name == b"fmt ":
                fmt = stream.read(min(length, 16))
                if len(fmt) >= 12:
                    byte_rate = struct.unpack("<I", fmt[8:12])[0]
                stream.seek(length - len(fmt) + (length & 1), 1)
            elif name == b"data":
                held = size - stream.tell()
                # 0xFFFFFFFF (and 0) are what streaming writers put when the length is unknown.
                if byte_rate and length not in (0, 0xFFFFFFFF) and length > held:
                    raise AudioError(f"{path}: truncated WAV: its header promises {length / byte_rate:.2f} s of "
                                     f"audio, the file holds {held / byte_rate:.2f} s")
                return
            else:
                stream.seek(length + (length & 1), 1)


def frame_energy_db(samples, rate, *, frame=_FRAME):
    """RMS level of consecutive frames in dB re full scale.

    Parameters
    ----------
    samples : (N,) int16 or float array
        int16 full scale is 32768; floats are taken as already in [-1, 1].
    rate : int
        Hz.
    frame : float
        Frame length, seconds.

    Returns
    -------
    (N // frame_samples,) float64, dBFS (-inf for digital silence)
    """
    x = np.asarray(samples)
    x = x.astype(np.float64) / 32768.0 if x.dtype == np.int16 else x.astype(np.float64)
    n = max(1, int(round(frame * rate)))
    frames = x[: len(x) // n * n].reshape(-1, n)
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(np.mean(frames * frames, axis=1))


def speech_extent(samples, rate, *, below_peak_db=_SPEECH_BELOW_PEAK_DB):
    """Where the speech is: the first and last 10 ms frames within ``below_peak_db`` of the loudest.

    Parameters
    ----------
    samples : (N,) int16 or float array
    rate : int
        Hz.
    below_peak_db : float
        A frame louder than (loudest frame - this) is speech; at least :data:`SILENCE_DBFS`.

    Returns
    -------
    (float, float)
        Onset and offset in seconds (start of the first speech frame, end of the last).
    """
    energy = frame_energy_db(samples, rate)
    if energy.size == 0:
        return 0.0, 0.0
    threshold = max(float(energy.max()) - below_peak_db, SILENCE_DBFS)
    loud = np.flatnonzero(energy > threshold)
    if loud.size == 0:
        return 0.0, 0.0
    n = max(1, int(round(_FRAME * rate)))
    return loud[0] * n / rate, (loud[-1] + 1) * n / rate


def write_wav(path, samples, rate):
    """Write mono 16-bit PCM WAV, atomically.

    Parameters
    ----------
    path : str or Path
    samples : (N,) int16
    rate : int
        Hz.
    """
    data = np.ascontiguousarray(samples, dtype="<i2")
    with atomic_path(path) as tmp:
        with wave.open(str(tmp), "wb") as out:
            out.setnchannels(1)
            out.setsampwidth(2)
            out.setframerate(int(rate))
            out.writeframes(data.tobytes())
