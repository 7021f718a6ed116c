"""Live streaming: line parsing, pacing, holding the last pose, dropping frames when late."""

import time
import warnings

import numpy as np
import pytest

from runtime.live.player import LineParser, RawSink, StreamPlayer, StreamWarning

NAMES = ("jaw_open", "lip_round", "lip_open", "lip_raise", "jaw_advance", "larynx")


class ListSink:
    """Keeps a copy of every image written (the player reuses one buffer)."""

    def __init__(self, constant_rate=False, delay=0.0):
        self.images = []
        self.constant_rate = constant_rate
        self.delay = delay

    def write(self, image):
        self.images.append(image.copy())
        if self.delay:
            time.sleep(self.delay)


def parser():
    return LineParser(NAMES, np.full(6, -3.0), np.full(6, 3.0))


def json_line(t, **alpha):
    import json

    return json.dumps({"t": t, "alpha": alpha})


def test_parser_reads_json_and_csv_and_clamps():
    p = parser()
    sample = p.parse(1, json_line(0.04, jaw_open=1.5, lip_open=9))
    assert sample.t == 0.04 and sample.alpha.tolist() == [1.5, 0, 3.0, 0, 0, 0] and p.clamped == 1
    c = parser()
    assert c.parse(1, "t,lip_round,jaw_open") is None
    assert c.parse(2, "0.5, -1, 2").alpha.tolist() == [2, -1, 0, 0, 0, 0]
    for bad, message in (
        ("{oops", "invalid JSON"),
        (json_line(0.1, smile=1), "unknown parameter 'smile'"),
        ('{"t": -1, "alpha": {}}', "finite time >= 0"),
        ('{"t": 0, "alpha": {"jaw_open": "x"}}', "finite number"),
    ):
        with pytest.raises(ValueError, match=message):
            parser().parse(3, bad)
    with pytest.raises(ValueError, match="expected 3 fields"):
        c.parse(3, "0.1,2")


def test_fast_mode_renders_one_frame_per_sample_exactly(make_renderer, package):
    renderer = make_renderer(package, size=(48, 48))
    alphas = [np.array([0.4 * k, -0.2 * k, 0.1 * k, 0, 0, 0]) for k in range(6)]
    lines = [json_line(k / 25, **dict(zip(NAMES, a.tolist()))) for k, a in enumerate(alphas)]
    sink = ListSink()
    stats = StreamPlayer(renderer, parser(), fps=25, paced=False).run(lines, sink)
    assert stats.frames == 6 and stats.dropped == 0 and len(stats.latencies) == 6
    for image, alpha in zip(sink.images, alphas):
        np.testing.assert_array_equal(image, renderer.render(alpha))
    assert not np.array_equal(sink.images[0], sink.images[-1])


def test_fast_mode_holds_the_pose_across_gaps(make_renderer, package):
    renderer = make_renderer(package, size=(32, 32))
    lines = [json_line(0.0, jaw_open=0), json_line(0.2, jaw_open=2)]  # frames 1..4 hold pose 0
    sink = ListSink()
    stats = StreamPlayer(renderer, parser(), fps=25, paced=False).run(lines, sink)
    assert stats.frames == 6
    for image in sink.images[1:5]:
        np.testing.assert_array_equal(image, sink.images[0])
    assert not np.array_equal(sink.images[5], sink.images[0])


def test_fast_mode_shows_the_newest_sample_at_or_before_each_frame_time(make_renderer, package):
    """Samples off the frame grid: frame k shows the newest sample with t <= k / fps."""
    renderer = make_renderer(package, size=(32, 32))
    times, poses = (0.0, 0.05, 0.10, 0.20), (0.0, 1.0, 2.0, 3.0)
    lines = [json_line(t, jaw_open=a) for t, a in zip(times, poses)]
    sink = ListSink()
    StreamPlayer(renderer, parser(), fps=25, paced=False).run(lines, sink)
    expected = [0.0, 0.0, 1.0, 2.0, 2.0, 3.0]           # frames at 0, 0.04, ..., 0.20 s
    assert len(sink.images) == len(expected)
    for image, jaw in zip(sink.images, expected):
        np.testing.assert_array_equal(image, renderer.render(np.array([jaw, 0, 0, 0, 0, 0])))


def test_malformed_line_warns_with_its_number_and_the_stream_goes_on(make_renderer, package):
    renderer = make_renderer(package, size=(32, 32))
    lines = [json_line(0.0), "{broken", json_line(0.04, lip_open=1), "", json_line(0.08, lip_open=2)]
    sink = ListSink()
    with pytest.warns(StreamWarning, match=r"stream line 2: invalid JSON"):
        stats = StreamPlayer(renderer, parser(), fps=25, paced=False).run(lines, sink)
    assert stats.frames == 3 and stats.skipped == 1 and stats.lines == 5


class HugeLineStdin:
    """A text stream like sys.stdin whose second line has ``size`` characters, made as it is read."""

    def __init__(self, size):
        self.parts = [json_line(0.0) + "\n", None, json_line(0.04, lip_open=1) + "\n"]
        self.left = size
        self.largest = 0

    def readline(self, size=-1):
        while self.parts and self.parts[0] is None and self.left == 0:
            self.parts.pop(0)
        if not self.parts:
            return ""
        if self.parts[0] is not None:
            return self.parts.pop(0)
        n = self.left if size is None or size < 0 else min(size, self.left)
        self.left -= n
        self.largest = max(self.largest, n)
        return "x" * n + ("\n" if self.left == 0 else "")

    def __iter__(self):
        return iter(self.readline, "")


def test_a_line_over_the_bound_is_skipped_without_being_read_whole(make_renderer, package):
    from runtime.live.player import MAX_LINE

    renderer = make_renderer(package, size=(32, 32))
    source = HugeLineStdin(50 * MAX_LINE)
    sink = ListSink()
    with pytest.warns(StreamWarning, match=rf"stream line 2: longer than {MAX_LINE:,} characters; line skipped"):
        stats = StreamPlayer(renderer, parser(), fps=25, paced=False).run(source, sink)
    assert stats.frames == 2 and stats.skipped == 1 and stats.lines == 3
    assert source.largest <= MAX_LINE + 1  # never more of the line in memory at once


def slow_source(lines, pause):
    for line in lines:
        yield line
        time.sleep(pause)


def test_paced_mode_holds_the_last_pose_when_input_lags(make_renderer, package):
    renderer = make_renderer(package, size=(32, 32))
    lines = [json_line(None, jaw_open=0), json_line(None, jaw_open=2)]
    sink = ListSink()
    stats = StreamPlayer(renderer, parser(), fps=50, paced=True).run(slow_source(lines, 0.25), sink)
    # Two poses, ~0.5 s of input at 50 fps: many frames, each one of the two poses.
    assert stats.frames >= 6
    first, last = sink.images[0], sink.images[-1]
    assert not np.array_equal(first, last)
    assert all(np.array_equal(im, first) or np.array_equal(im, last) for im in sink.images)


def test_paced_mode_drops_frames_when_rendering_lags(make_renderer, package):
    renderer = make_renderer(package, size=(32, 32))
    lines = [json_line(None, jaw_open=k / 10) for k in range(12)]
    sink = ListSink(constant_rate=True, delay=0.1)  # a sink 2.5x slower than 25 fps
    stats = StreamPlayer(renderer, parser(), fps=25, paced=True).run(slow_source(lines, 0.01), sink)
    assert stats.dropped > 0
    # A constant-rate sink gets the last image again for every dropped frame.
    assert len(sink.images) == stats.frames + stats.dropped


def test_raw_sink_writes_rgb_bytes_rows_top_first(make_renderer, package):
    import io

    renderer = make_renderer(package, size=(40, 24))
    buffer = io.BytesIO()
    StreamPlayer(renderer, parser(), fps=25, paced=False).run([json_line(0.0, jaw_open=1)], RawSink(buffer))
    expected = renderer.render(np.array([1.0, 0, 0, 0, 0, 0]))
    assert buffer.getvalue() == expected.tobytes() and len(buffer.getvalue()) == 40 * 24 * 3


def test_stop_ends_the_run_cleanly(make_renderer, package):
    renderer = make_renderer(package, size=(32, 32))
    player = StreamPlayer(renderer, parser(), fps=25, paced=False)

    def endless():
        k = 0
        while True:
            if k == 5:
                player.stop()
            yield json_line(k / 25)
            k += 1

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        stats = player.run(endless(), ListSink())
    # The endless source stops being read, and the run returns instead of hanging.
    assert stats.frames <= 8 and stats.lines <= 6


def test_fast_mode_reader_stays_a_bounded_number_of_samples_ahead(make_renderer, package):
    from runtime.live.player import FAST_QUEUE_SAMPLES

    renderer = make_renderer(package, size=(16, 16))
    n_lines = FAST_QUEUE_SAMPLES * 4
    consumed = []

    def lines():
        for k in range(n_lines):
            consumed.append(k)
            yield json_line(k / 25, jaw_open=0.01 * k)

    class CountingSink:
        def __init__(self):
            self.ahead = []

        def write(self, image):
            # The first frame waits: an unbounded reader would parse every line meanwhile.
            if not self.ahead:
                time.sleep(0.3)
            self.ahead.append(len(consumed) - (len(self.ahead) + 1))

    sink = CountingSink()
    stats = StreamPlayer(renderer, parser(), fps=25, paced=False).run(lines(), sink)
    assert stats.frames == n_lines
    # Queue + the sample in the reader's hand + the one the renderer took (+1 for the count).
    assert max(sink.ahead) <= FAST_QUEUE_SAMPLES + 3
    assert max(sink.ahead) >= FAST_QUEUE_SAMPLES  # the reader did run ahead while it could
