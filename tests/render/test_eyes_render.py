"""Eyes in the pictures: ``render --param blink=1`` closes both eyes, ``gaze_yaw=20`` turns them, ``say`` blinks."""

import av
import numpy as np
import pytest

from render.images import read_image
from talkinghead.cli import main

pytestmark = [pytest.mark.render, pytest.mark.gl]


@pytest.fixture(scope="module")
def phantom_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("eyes") / "phantom.cpkg"
    assert main(["phantom", "-o", str(path), "--texture-size", "256"]) == 0
    return path


def _render(package, tmp_path, name, *params, camera="front"):
    out = tmp_path / f"{name}.png"
    args = ["render", str(package), "-o", str(out), "--size", "512x512", "--camera", camera, "-q"]
    for param in params:
        args += ["--param", param]
    assert main(args) == 0
    return read_image(out)[..., :3].astype(np.int64)


def _eye_boxes(rest, closed):
    """The two eyes' boxes (rows, columns), image left then right: where closing the lids changed pixels."""
    changed = np.abs(rest - closed).max(axis=2) > 30
    boxes = []
    for half in (slice(0, 256), slice(256, 512)):
        ys, xs = np.nonzero(changed[:, half])
        assert len(ys) > 100, "closing the lids changed nothing on one side"
        boxes.append((slice(ys.min(), ys.max() + 1), slice(xs.min() + half.start, xs.max() + 1 + half.start)))
    return boxes


def _iris(image, box):
    """The dark pixels (iris and pupil) in a box: their count and mean column."""
    ys, xs = np.nonzero(image[box].max(axis=2) < 110)
    return len(xs), xs.mean() if len(xs) else np.nan


def test_blink_closes_both_eyes_and_gaze_turns_them(phantom_file, tmp_path):
    rest = _render(phantom_file, tmp_path, "rest")
    closed = _render(phantom_file, tmp_path, "blink", "blink=1")
    turned = _render(phantom_file, tmp_path, "yaw", "gaze_yaw=20")
    boxes = _eye_boxes(rest, closed)
    for box in boxes:
        open_iris, open_x = _iris(rest, box)
        assert open_iris > 150
        # Closed: the lids cover the iris (what stays dark is the lash line).
        assert _iris(closed, box)[0] < 0.35 * open_iris
        # Turned 20 degrees toward the subject's left: the iris moves right in the front view
        # (12 mm x sin 20 = 4.1 mm, about 5 pixels here).
        assert _iris(turned, box)[1] - open_x > 2.5
    # Nothing but the eyes changed.
    changed = np.abs(rest - closed).max(axis=2) > 30
    inside = np.zeros_like(changed)
    for box in boxes:
        inside[box] = True
    assert changed[~inside].sum() == 0
    # Seen at three-quarters (both eyes on the image's left half), the eyes still close and turn.
    rest_q = _render(phantom_file, tmp_path, "rest_q", camera="three_quarter")
    for params in (["blink=1"], ["gaze_yaw=20"]):
        moved = _render(phantom_file, tmp_path, "moved_q", *params, camera="three_quarter")
        changed = np.abs(rest_q - moved).max(axis=2) > 30
        assert changed.sum() > 150


def test_a_speaker_without_eyes_ignores_them_with_one_note(tmp_path, capsys):
    from conformation.phantom.head import phantom_package
    from runtime.package import save_package

    eyeless = tmp_path / "eyeless.cpkg"
    save_package(phantom_package(0, texture_size=64, n_samples=40, eyes=False), eyeless)
    out = tmp_path / "b.png"
    assert main(["render", str(eyeless), "--param", "blink=1", "--param", "jaw_open=1", "-o", str(out), "-q"]) == 0
    err = capsys.readouterr().err
    assert err.count("blink: not a parameter of speaker 'phantom-0'; ignored") == 1


def test_a_five_second_sentence_blinks_in_its_track_and_its_video(phantom_file, tmp_path):
    from runtime.tracks import read_any_track

    out, track_file = tmp_path / "say.mp4", tmp_path / "say.csv"
    text = "The quick brown fox jumps over the lazy dog, and then it rests for a while in the sun."
    assert main(["say", text, "--package", str(phantom_file), "-o", str(out), "--track", str(track_file),
                 "--size", "256x256", "-q"]) == 0
    track = read_any_track(track_file)
    with av.open(str(out)) as container:
        frames = [f.to_ndarray(format="rgb24").astype(np.int64) for f in container.decode(video=0)]
    assert len(frames) / 25 >= 4.5
    blink = track.column("blink")
    closed = [k for k in range(len(frames)) if blink[k] == 1.0]
    assert closed, "no blink within the video"
    # The frame of a blink against the nearest frame with the eyes open: the eyes' band changed.
    k = closed[0]
    open_k = min((j for j in range(len(frames)) if blink[j] == 0.0), key=lambda j: abs(j - k))
    changed = np.abs(frames[k] - frames[open_k]).max(axis=2) > 30
    assert changed[:128].sum() > 20
    # --no-blinks: no eye channels.
    plain = tmp_path / "plain.csv"
    assert main(["say", "Hello there.", "--package", str(phantom_file), "-o", str(tmp_path / "p.mp4"), "--track",
                 str(plain), "--size", "64x64", "--no-blinks", "-q"]) == 0
    assert "blink" not in read_any_track(plain).parameters
