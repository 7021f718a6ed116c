"""The paced stream loop on a machine so loaded that the clock moves between two readings (no GL)."""

import json
import time

from runtime.live.player import LineParser, StreamPlayer


class FakeRenderer:
    size, components = (2, 2), 3

    def render(self, alpha, *, out=None, head_pose=None):
        out[...] = 0
        return out


class Sink:
    frames = 0

    def write(self, image):
        self.frames += 1


def test_a_paced_wait_never_asks_for_a_negative_sleep():
    # Virtual time: each reading of the clock costs 9 ms (a loaded machine), a sleep passes as
    # asked. After the first frame (read at 9 and 18 ms, due times every 40 ms), the wait for
    # frame 1 reads the clock at 36 ms, before it is due; a second reading would be at 45 ms.
    now = [0.0]

    def clock():
        now[0] += 0.009
        return now[0]

    def sleep(seconds):
        if seconds < 0:  # as time.sleep does
            raise ValueError("sleep length must be non-negative")
        now[0] += seconds

    def source():
        yield json.dumps({"alpha": {"jaw_open": 1.0}})
        time.sleep(0.3)  # the producer lags: frame 1 is waited for

    names = ("jaw_open",)
    player = StreamPlayer(FakeRenderer(), LineParser(names, [-3.0], [3.0]), fps=25, paced=True, clock=clock,
                          sleep=sleep)
    sink = Sink()
    stats = player.run(source(), sink)
    assert stats.lines == 1 and sink.frames == stats.frames >= 2
