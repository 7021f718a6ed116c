"""VideoWriter: H.264 + AAC in MP4, decoded back with PyAV and checked against the input."""

import wave
from fractions import Fraction

import av
import numpy as np
import pytest

from render.video import AudioInputError, VideoWriter

pytestmark = pytest.mark.render

W, H, FPS, N = 96, 64, 25, 30  # 30 frames at 25 fps = 1.2 s


def _frame(k):
    """A smooth gradient that changes with k (no hard edges: H.264 keeps it above 30 dB)."""
    y, x = np.mgrid[0:H, 0:W]
    r = x * 180 // (W - 1) + 2 * k
    g = y * 255 // (H - 1)
    b = np.full_like(x, 40 + 5 * k)
    return np.stack([r, g, b], axis=-1).astype(np.uint8)


def _tone(path, seconds, *, rate=44100, channels=1, freq=440.0):
    """Write a 16-bit PCM sine tone with the stdlib wave module."""
    t = np.arange(int(round(seconds * rate))) / rate
    pcm = (0.5 * 32767 * np.sin(2 * np.pi * freq * t)).astype("<i2")
    pcm = np.repeat(pcm[:, None], channels, axis=1)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(channels)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(pcm.tobytes())
    return path


def _encode(path, *, audio=None, n=N, **kwargs):
    with VideoWriter(path, fps=FPS, size=(W, H), audio=audio, quiet=True, **kwargs) as video:
        for k in range(n):
            video.write(_frame(k))
    return video


def _psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return 10 * np.log10(255.0**2 / mse)


def _decoded_audio(path):
    with av.open(str(path)) as c:
        frames = list(c.decode(audio=0))
        stream = c.streams.audio[0]
        return frames, stream


def test_video_stream_properties_and_content(tmp_path):
    path = tmp_path / "v.mp4"
    video = _encode(path)
    assert video.n_frames == N and video.duration == pytest.approx(1.2)
    with av.open(str(path)) as c:
        assert len(c.streams.video) == 1 and len(c.streams.audio) == 0
        stream = c.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert stream.codec_context.pix_fmt == "yuv420p"
        assert stream.average_rate == Fraction(FPS)
        assert (stream.codec_context.width, stream.codec_context.height) == (W, H)
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(frames) == N
    for k in (0, N // 2, N - 1):
        assert _psnr(frames[k], _frame(k)) > 30
    # The frames are distinguishable: frame 0 is not frame 15 (the check above can fail).
    assert _psnr(frames[0], _frame(N // 2)) < 30
    assert [p.name for p in tmp_path.iterdir()] == ["v.mp4"]


@pytest.mark.parametrize("seconds", [0.5, 3.0], ids=["shorter", "longer"])
def test_audio_is_cut_or_padded_to_video_length(tmp_path, seconds):
    wav = _tone(tmp_path / "tone.wav", seconds)
    path = tmp_path / "v.mp4"
    _encode(path, audio=wav)
    with av.open(str(path)) as c:
        assert len(c.streams.video) == 1 and len(c.streams.audio) == 1
        a = c.streams.audio[0]
        v = c.streams.video[0]
        assert a.codec_context.name == "aac" and a.codec_context.sample_rate == 44100
        video_s = float(v.duration * v.time_base)
        audio_s = float(a.duration * a.time_base)
    assert video_s == pytest.approx(N / FPS, abs=1e-6)
    assert abs(audio_s - video_s) <= 1024 / 44100  # within one AAC frame

    frames, _ = _decoded_audio(path)
    samples = np.concatenate([f.to_ndarray().reshape(-1) for f in frames])
    rate = 44100
    n_video = int(N / FPS * rate)
    # Decoded length matches within one AAC frame (the decoder may hand out a padded last frame).
    assert abs(samples.size - n_video) <= 1024
    rms_early = np.sqrt(np.mean(samples[int(0.1 * rate) : int(0.4 * rate)] ** 2))
    rms_late = np.sqrt(np.mean(samples[int(0.8 * rate) : int(1.1 * rate)] ** 2))
    assert rms_early == pytest.approx(0.5 / np.sqrt(2), rel=0.1)  # the tone is there
    if seconds < N / FPS:
        assert rms_late < 1e-3  # padded with silence after the 0.5 s tone
    else:
        assert rms_late == pytest.approx(0.5 / np.sqrt(2), rel=0.1)  # cut, not padded


def test_stereo_and_odd_rate_audio_is_resampled(tmp_path):
    wav = _tone(tmp_path / "tone.wav", 2.0, rate=37800, channels=2)
    path = tmp_path / "v.mp4"
    _encode(path, audio=wav)
    frames, stream = _decoded_audio(path)
    assert stream.codec_context.sample_rate == 48000 and stream.codec_context.channels == 2
    assert abs(sum(f.samples for f in frames) - int(N / FPS * 48000)) <= 1024


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_no_file_left_when_the_block_raises(tmp_path, error):
    wav = _tone(tmp_path / "tone.wav", 1.0)
    path = tmp_path / "v.mp4"
    with pytest.raises(error, match="boom"):
        with VideoWriter(path, fps=FPS, size=(W, H), audio=wav, quiet=True) as video:
            for k in range(5):
                video.write(_frame(k))
            raise error("boom")
    assert [p.name for p in tmp_path.iterdir()] == ["tone.wav"]


def test_wrong_frame_shape_is_an_error_and_leaves_nothing(tmp_path):
    path = tmp_path / "v.mp4"
    with pytest.raises(ValueError, match=r"\(64, 96, 3\|4\) uint8, got \(64, 94, 3\)"):
        with VideoWriter(path, fps=FPS, size=(W, H), quiet=True) as video:
            video.write(_frame(0))
            video.write(np.zeros((H, W - 2, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_odd_size_is_refused(tmp_path):
    with pytest.raises(ValueError, match="even width and height, got 95x64"):
        VideoWriter(tmp_path / "v.mp4", fps=FPS, size=(95, 64))


def test_missing_audio_file_is_named(tmp_path):
    missing = tmp_path / "nope.wav"
    with pytest.raises(FileNotFoundError, match="nope.wav"):
        VideoWriter(tmp_path / "v.mp4", fps=FPS, size=(W, H), audio=missing)


def test_undecodable_audio_file_is_named(tmp_path):
    bad = tmp_path / "noise.wav"
    bad.write_bytes(b"RIFF\x00\x00\x00\x00WAVEthis is not audio" * 3)
    with pytest.raises(AudioInputError, match="noise.wav"):
        VideoWriter(tmp_path / "v.mp4", fps=FPS, size=(W, H), audio=bad)
    assert [p.name for p in tmp_path.iterdir()] == ["noise.wav"]


def test_empty_video_is_refused(tmp_path):
    with pytest.raises(ValueError, match="no frames"):
        _encode(tmp_path / "v.mp4", n=0)
    assert list(tmp_path.iterdir()) == []


def test_frames_are_copied_so_the_caller_may_reuse_its_buffer(tmp_path):
    # The encoder runs on a worker thread: write() must copy, or a caller that renders the
    # next frame into the same buffer (as play and the stream player do) would race it.
    path = tmp_path / "v.mp4"
    image = np.empty((H, W, 4), np.uint8)
    with VideoWriter(path, fps=FPS, size=(W, H), quiet=True, buffers=1, threads=1) as video:
        for k in range(N):
            image[..., :3] = _frame(k)
            image[..., 3] = 7
            video.write(image)
            image[...] = 255  # overwritten at once
    with av.open(str(path)) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(frames) == N
    for k in range(N):
        assert _psnr(frames[k], _frame(k)) > 30
    assert _psnr(frames[3], _frame(9)) < 30


def test_an_encoder_error_surfaces_and_leaves_nothing(tmp_path):
    path = tmp_path / "v.mp4"
    with pytest.raises(av.FFmpegError, match="invalid preset|Invalid argument"):
        with VideoWriter(path, fps=FPS, size=(W, H), quiet=True, preset="nonsense") as video:
            for k in range(N):
                video.write(_frame(k))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option, value", [("threads", -1), ("threads", 1.5), ("buffers", 0)])
def test_bad_encoder_options_are_refused(tmp_path, option, value):
    with pytest.raises(ValueError, match=option):
        VideoWriter(tmp_path / "v.mp4", fps=FPS, size=(W, H), **{option: value})
