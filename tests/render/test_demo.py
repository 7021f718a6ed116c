"""The README's demo: the shipped example speaker says a sentence with eSpeak NG, in an H.264 MP4
with its speech as the audio track, framed on the head; PyAV decodes it."""

import av
import numpy as np
import pytest

from talkinghead.cli import main

pytestmark = [pytest.mark.render, pytest.mark.gl]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo.mp4"
    assert main(["demo", "-o", str(out), "--size", "128x128", "-q"]) == 0
    with av.open(str(out)) as container:
        (stream,) = container.streams.video
        assert stream.codec_context.name == "h264" and stream.average_rate == 25
        frames = np.stack([f.to_ndarray(format="rgb24").astype(np.float64) for f in container.decode(stream)])
    with av.open(str(out)) as container:
        (audio,) = container.streams.audio
        rate = audio.sample_rate
        decoded = list(container.decode(audio))
        samples = sum(f.samples for f in decoded)
        sound = np.concatenate([f.to_ndarray().reshape(-1) for f in decoded])
    return frames, samples / rate, sound


def test_the_demo_has_the_speech_as_an_audio_track_as_long_as_its_video(demo):
    frames, audio_seconds, sound = demo
    video_seconds = len(frames) / 25
    assert video_seconds >= 3.0
    assert abs(audio_seconds - video_seconds) <= 0.05, (audio_seconds, video_seconds)
    assert np.abs(sound).max() > 0.05  # speech, not silence


def test_the_head_fills_the_frame_and_the_mouth_moves_while_the_forehead_stays_still(demo):
    frames, _, _ = demo
    # The head view: the head from the top of the skull to the chin; the top is the first row
    # that is not the white background, the neck and shoulders below the chin reach the bottom.
    from runtime.camera import preset_camera, view_bounds
    from runtime.package import load_package

    drawn = (255.0 - frames[0]).max(axis=2) > 20
    rows = np.flatnonzero(drawn.any(axis=1))
    assert rows.min() < 0.2 * 128 and rows.max() == 127
    example = load_package("example")
    camera = preset_camera("front", view_bounds("head", example.mean, example.basis, landmarks=example.landmarks))
    chin_row = camera.project(example.mean[[example.landmarks["gnathion"]]], (128, 128))[0, 1]
    assert (chin_row - rows.min()) / 128 >= 0.6, (rows.min(), chin_row)
    spread = frames.std(axis=0).mean(axis=2)
    # Per-pixel variation over the sentence by band: in the head view the forehead is rows 20-35,
    # the mouth about rows 70-90 of 128.
    forehead = spread[20:35, 40:88].mean()
    mouth = spread[70:90, 44:84].mean()
    assert mouth > 2.0, f"mouth band barely changes ({mouth:.2f})"
    assert mouth > 10 * forehead, f"mouth {mouth:.2f} vs forehead {forehead:.2f}"
