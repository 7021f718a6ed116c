"""The README's demo: a speaking phantom in an H.264 MP4 that PyAV decodes."""

import av
import numpy as np
import pytest

from talkinghead.cli import main

pytestmark = [pytest.mark.render, pytest.mark.gl]


def test_demo_speaks_with_the_mouth_while_the_forehead_stays_still(tmp_path):
    out = tmp_path / "demo.mp4"
    assert main(["demo", "-o", str(out), "--size", "128x128", "-q"]) == 0
    with av.open(str(out)) as container:
        (stream,) = container.streams.video
        assert stream.codec_context.name == "h264" and stream.average_rate == 25
        frames = np.stack([f.to_ndarray(format="rgb24").astype(np.float64) for f in container.decode(stream)])
    assert len(frames) / 25 >= 4.0
    # Per-pixel variation over the whole sentence, by image band (the front preset frames the
    # head and neck: the forehead lies in the upper third, the mouth a little below the middle).
    spread = frames.std(axis=0).mean(axis=2)
    forehead = spread[16:40].mean()
    mouth = spread[60:85].mean()
    assert mouth > 1.0, f"mouth band barely changes ({mouth:.2f})"
    assert mouth > 10 * forehead, f"mouth {mouth:.2f} vs forehead {forehead:.2f}"
