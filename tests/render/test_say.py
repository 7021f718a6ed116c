"""``talkinghead say``: an MP4 whose audio and video are equally long and whose mouth follows the words."""

import av
import numpy as np
import pytest

from runtime.lipsync.phonemes import read_phonemes
from talkinghead.cli import main

pytestmark = [pytest.mark.render, pytest.mark.gl]


def test_say_writes_speech_video_and_timings_that_play_reads(tmp_path):
    out, timings = tmp_path / "say.mp4", tmp_path / "say.tsv"
    text = "My mother baked fresh bread. Bob bought a box of biscuits."
    assert main(["say", text, "-o", str(out), "--timings", str(timings), "--size", "128x128", "-q"]) == 0
    with av.open(str(out)) as container:
        video, audio = container.streams.video[0], container.streams.audio[0]
        video_seconds = float(video.duration * video.time_base)
        audio_seconds = float(audio.duration * audio.time_base)
        frames = np.stack([f.to_ndarray(format="rgb24").astype(np.float64) for f in container.decode(video)])
    assert abs(video_seconds - audio_seconds) <= 1 / 25 + 1e-6
    segments = read_phonemes(timings)
    assert abs(segments[-1].start - video_seconds) <= 1 / 25 + 1e-6  # the last sil ends with the audio
    # The mouth band moves with the words: closed at the bilabials, open at the open vowels.
    # Pixels of the mouth region that differ from the first frame (at rest) per frame: the lips
    # part and the mouth's inside shows (dark, teeth, tongue).
    band = frames[:, 60:76, 52:78]
    mouth = (np.abs(band - band[0]).max(axis=3) > 40).sum(axis=(1, 2))
    def at(kind):
        return [mouth[min(len(mouth) - 1, int(round((s.start + s.end) / 2 * 25)))] for s in segments if s.viseme == kind]
    assert np.median(at("open")) > np.median(at("bilabial")) + 15
    assert np.median(at("bilabial")) <= 5  # closed as at rest
    # play --phonemes reads the timings back.
    replay = tmp_path / "replay.mp4"
    pkg = tmp_path / "p.cpkg"
    assert main(["phantom", "-o", str(pkg), "--texture-size", "64"]) == 0
    assert main(["play", str(pkg), "--phonemes", str(timings), "-o", str(replay), "--size", "64x64", "-q"]) == 0
    assert replay.is_file()
