"""`play` and `stream` of one track on speakers with different parameter sets (PNG frames)."""

import numpy as np
import pytest

from render.images import read_image
from runtime import package as pk
from talkinghead.cli import main

pytestmark = [pytest.mark.render, pytest.mark.gl]

SIX = pk.PARAMETER_NAMES
FIVE = SIX[:5]


def sphere_package(tmp_path, names, speaker):
    """A UV sphere whose first five parameters deform it the same way whatever the set."""
    lat, lon = np.meshgrid(np.linspace(0.1, np.pi - 0.1, 12), np.linspace(0, 2 * np.pi, 16, endpoint=False),
                           indexing="ij")
    mean = 60 * np.stack([np.sin(lat) * np.sin(lon), np.cos(lat), np.sin(lat) * np.cos(lon)], -1).reshape(-1, 3)
    faces = []
    for i in range(11):
        for j in range(16):
            a, b, c, d = i * 16 + j, i * 16 + (j + 1) % 16, (i + 1) * 16 + j, (i + 1) * 16 + (j + 1) % 16
            faces += [(a, c, b), (b, c, d)]
    rng = np.random.default_rng(0)
    basis = rng.normal(0, 4, (6, len(mean), 3))[: len(names)]
    package = pk.ConformationPackage(
        speaker=speaker, mean=mean.astype(np.float32), basis=basis.astype(np.float32),
        faces=np.array(faces, np.int32), uv=np.zeros((len(mean), 2), np.float32),
        parameters=[pk.Parameter(n) for n in names])
    path = tmp_path / f"{speaker}.cpkg"
    pk.save_package(package, path)
    return path


def track(tmp_path, names, name):
    path = tmp_path / name
    values = {n: (1.5, -1.0, 2.0, 0.5, -0.5, 2.5)[k] for k, n in enumerate(SIX)}
    path.write_text("time," + ",".join(names) + "\n0.0," + ",".join("0" for _ in names) + "\n0.08,"
                    + ",".join(str(values[n]) for n in names) + "\n")
    return path


def play(tmp_path, package, track_path, backend, *extra):
    folder = tmp_path / f"{package.stem}-{track_path.stem}"
    folder.mkdir()
    argv = ["play", str(package), str(track_path), "-o", str(folder / "%03d.png"), "--size", "48x48",
            "--samples", "0", "--backend", backend, "-q", *extra]
    status = main(argv)
    return status, [read_image(p) for p in sorted(folder.glob("*.png"))]


def test_six_parameter_track_plays_on_five_as_its_five_columns(tmp_path, backend, capsys):
    five = sphere_package(tmp_path, FIVE, "facecap-session")
    status, frames = play(tmp_path, five, track(tmp_path, SIX, "six.csv"), backend)
    assert status == 0 and len(frames) == 3
    assert "larynx: not a parameter of speaker 'facecap-session'; ignored" in capsys.readouterr().err
    # the larynx column left out is the same as a track without it
    _, same = play(tmp_path, five, track(tmp_path, FIVE, "five.csv"), backend)
    for a, b in zip(frames, same):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(frames[0], frames[-1])  # and the face moved
    status, refused = play(tmp_path, five, track(tmp_path, SIX, "six2.csv"), backend, "--strict")
    assert status == 2 and refused == []


def test_five_parameter_track_plays_on_six_with_the_sixth_at_the_mean(tmp_path, backend):
    six = sphere_package(tmp_path, SIX, "six")
    zero = tmp_path / "zero.csv"
    zero.write_text("time," + ",".join(SIX) + "\n0," + ",".join("0" * 6) + "\n0.08,1.5,-1.0,2.0,0.5,-0.5,0\n")
    status, frames = play(tmp_path, six, track(tmp_path, FIVE, "five.csv"), backend, "--strict")
    _, expected = play(tmp_path, six, zero, backend)
    assert status == 0
    for a, b in zip(frames, expected):
        np.testing.assert_array_equal(a, b)


def test_stream_leaves_out_the_channel_and_says_so_once(tmp_path, backend, capsys, monkeypatch):
    import io
    import sys

    five = sphere_package(tmp_path, FIVE, "facecap-session")
    lines = "".join(f'{{"t": {k / 25}, "alpha": {{"jaw_open": {k / 2}, "larynx": 1}}}}\n' for k in range(3))
    monkeypatch.setattr(sys, "stdin", io.StringIO(lines))
    folder = tmp_path / "s"
    folder.mkdir()
    assert main(["stream", str(five), "-o", str(folder / "%03d.png"), "--as-fast-as-possible", "--size", "48x48",
                 "--samples", "0", "--backend", backend, "-q"]) == 0
    err = capsys.readouterr().err
    assert err.count("larynx: not a parameter of speaker 'facecap-session'; ignored") == 1
    assert len(list(folder.glob("*.png"))) == 3


@pytest.fixture(scope="module")
def mpeg4_phantom(tmp_path_factory):
    """The seed-0 phantom with its FDP points, saved."""
    from conformation.phantom.fdp import with_mpeg4
    from conformation.phantom.head import phantom_package

    path = tmp_path_factory.mktemp("mpeg4") / "phantom.cpkg"
    pk.save_package(with_mpeg4(phantom_package(0, texture_size=64, n_samples=40)), path)
    return path


def _mask(*numbers):
    return " ".join("1" if n in numbers else "0" for n in range(1, 69))


def test_xface_visemes_and_expressions_play(tmp_path, backend, mpeg4_phantom):
    """Xface 1.0's multi-value FAP 1 and 2: rest, the open viseme, surprise, and half surprise."""
    path = tmp_path / "x.fap"
    path.write_text("2.1 Xface::FapFile 25 4\n"
                    f"{_mask(1)}\n0 0 0 63 0\n{_mask(1)}\n1 10 0 63 0\n"
                    f"{_mask(2)}\n2 6 63 0 0 0 0\n{_mask(2)}\n3 6 31.5 0 0 0 0\n")
    status, frames = play(tmp_path, mpeg4_phantom, path, backend, "--fps", "25", "--interpolation", "linear")
    assert status == 0 and len(frames) == 4
    rest, viseme, surprise, half = (f.astype(np.float64) for f in frames)
    for moved in (viseme, surprise, half):
        assert np.abs(moved - rest).mean() > 0.2
    # half the intensity moves the face less than the full expression
    assert np.abs(half - rest).mean() < np.abs(surprise - rest).mean()


def peer_files():
    from pathlib import Path

    peers = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mpeg4" / "peers"
    if not peers.is_dir():
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"{peers} is absent (CI provides it)"))]
    return sorted(peers.glob("*/*.fap"))


@pytest.mark.data
@pytest.mark.parametrize("path", peer_files(), ids=lambda p: getattr(p, "name", "absent"))
def test_every_peer_stream_plays(tmp_path, backend, mpeg4_phantom, path):
    from runtime.mpeg4.fap_files import read_fap

    status, frames = play(tmp_path, mpeg4_phantom, path, backend)
    stream = read_fap(path)
    assert status == 0 and len(frames) == int(stream.frames[-1] / stream.fps * 25 + 1e-9) + 1


# ------------------------------------------------------------------------ head pose


def _still(tmp_path, package, backend, *params, name="still.png"):
    out = tmp_path / name
    argv = ["render", str(package), "-o", str(out), "--size", "96x96", "--samples", "0", "--backend", backend,
            "-q"] + [x for p in params for x in ("--param", p)]
    assert main(argv) == 0
    return read_image(out)


def test_a_track_with_head_channels_turns_the_head_as_render_does(tmp_path, backend, mpeg4_phantom):
    path = tmp_path / "head.csv"
    path.write_text("time,jaw_open,head_yaw,head_pitch,head_x\n0,0,0,0,0\n0.04,1,25,-10,8\n")
    status, frames = play(tmp_path, mpeg4_phantom, path, backend, "--size", "96x96", "--interpolation", "linear")
    assert status == 0 and len(frames) == 2
    turned = _still(tmp_path, mpeg4_phantom, backend, "jaw_open=1", "head_yaw=25", "head_pitch=-10", "head_x=8")
    rest = _still(tmp_path, mpeg4_phantom, backend, name="rest.png")
    np.testing.assert_array_equal(frames[0], rest)
    np.testing.assert_array_equal(frames[1], turned)
    assert np.abs(turned.astype(float) - _still(tmp_path, mpeg4_phantom, backend, "jaw_open=1", name="j.png")).mean() > 5


def test_a_fap_stream_with_faps_48_to_50_turns_the_head(tmp_path, backend, mpeg4_phantom):
    path = tmp_path / "head.fap"
    au = 20 / np.degrees(1e-5)  # 20 degrees in AU
    path.write_text(f"2.1 head 25 1\n{_mask(48, 49, 50)}\n0 {-au / 2:.0f} {au:.0f} {au / 4:.0f}\n")
    status, frames = play(tmp_path, mpeg4_phantom, path, backend, "--size", "96x96")
    assert status == 0 and len(frames) == 1
    from runtime.mpeg4.basis import head_channels
    from runtime.mpeg4.fap_files import read_fap

    # the file's integer AU in degrees, as render's --param takes them
    degrees = head_channels(read_fap(path))
    assert degrees["head_yaw"][0] == pytest.approx(20, abs=1e-3)
    turned = _still(tmp_path, mpeg4_phantom, backend, *(f"{k}={float(v[0])!r}" for k, v in degrees.items()))
    np.testing.assert_array_equal(frames[0], turned)
    assert np.abs(turned.astype(float) - _still(tmp_path, mpeg4_phantom, backend, name="rest.png")).mean() > 5


def test_stream_lines_turn_the_head(tmp_path, backend, mpeg4_phantom, monkeypatch):
    import io
    import sys

    lines = 't,jaw_open,head_yaw\n0,0,0\n0.04,1,30\n'
    monkeypatch.setattr(sys, "stdin", io.StringIO(lines))
    folder = tmp_path / "s"
    folder.mkdir()
    assert main(["stream", str(mpeg4_phantom), "-o", str(folder / "%03d.png"), "--as-fast-as-possible",
                 "--size", "96x96", "--samples", "0", "--backend", backend, "-q"]) == 0
    frames = [read_image(p) for p in sorted(folder.glob("*.png"))]
    np.testing.assert_array_equal(frames[-1], _still(tmp_path, mpeg4_phantom, backend, "jaw_open=1", "head_yaw=30"))


def test_head_turned_golden(phantom, golden, backend):
    """The phantom turned and tilted: the golden shows the head posed about its centre."""
    from runtime.pose import pose_matrix
    from runtime.renderer import Renderer
    from runtime.tracks import head_pose_centre

    package = phantom
    pose = pose_matrix(10.0, 30.0, -8.0, 0.0, 0.0, 0.0, centre=head_pose_centre(package))
    with Renderer(package, size=(256, 256), camera="front", background=(1.0, 1.0, 1.0), backend=backend) as r:
        assert np.allclose(r.pose_centre, head_pose_centre(package))
        golden("head-turned-front", r.render(package.alpha_vector({"jaw_open": 1.0}), head_pose=pose), backend)
