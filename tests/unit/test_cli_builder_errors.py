"""The builder's input errors reach the user as one line with exit status 2, never a traceback."""

import pytest

from talkinghead.cli import main


@pytest.fixture
def session_folder(small_phantom_session):
    return small_phantom_session


def _one_line_error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


def _copy_with_toml(session_folder, tmp_path, edit):
    """A copy of the session (its files linked) whose session.toml is ``edit(text)``."""
    folder = tmp_path / "session"
    folder.mkdir()
    for f in session_folder.iterdir():
        if f.name != "session.toml":
            (folder / f.name).symlink_to(f)
    (folder / "session.toml").write_text(edit((session_folder / "session.toml").read_text()))
    return folder


def test_build_of_a_session_with_misnamed_groups(session_folder, tmp_path, capsys):
    folder = _copy_with_toml(session_folder, tmp_path, lambda text: text.replace("\njaw = [", "\nmandible = [")
                             .replace("\nchin = [", "\nmandible_tip = ["))
    toml = folder / "session.toml"
    err = _one_line_error(capsys, ["build", str(folder), "-o", str(tmp_path / "p.cpkg"), "--levels", "0", "-q"])
    assert f"{toml}: groups: DOF 'jaw_open' expected points" in err
    assert "['jaw', 'chin']" in err and "'mandible'" in err
    assert not (tmp_path / "p.cpkg").exists()


def test_build_with_a_photo_of_another_size_than_its_camera(session_folder, tmp_path, capsys):
    import json

    import numpy as np

    from conformation.appearance.cameras import from_runtime_camera, write_cameras
    from render.images import write_image
    from runtime.camera import Camera

    folder = _copy_with_toml(session_folder, tmp_path, lambda text: text + '\n[photos]\nindex = "photos.json"\n')
    front = from_runtime_camera(Camera(eye=(0.0, -40.0, 500.0), target=(0.0, -40.0, 0.0), fov_y=40.0), (64, 48),
                                name="front")
    write_cameras(folder / "cameras.json", [front])
    frames = []
    for n in range(3):
        write_image(folder / f"f{n}.png", np.zeros((24 if n == 1 else 48, 64, 3), np.uint8))
        frames.append({"frame": n, "photos": [f"f{n}.png"]})
    (folder / "photos.json").write_text(json.dumps({"cameras": "cameras.json", "frames": frames}))
    out = tmp_path / "p.cpkg"
    err = _one_line_error(capsys, ["build", str(folder), "-o", str(out), "--levels", "0", "--texture-model", "convex",
                                   "--texture-size", "16", "-q"])
    assert f"{folder / 'f1.png'}: size: expected 64x48 pixels (camera 'front' is calibrated for that), found 64x24" in err
    assert not out.exists()


def test_build_with_a_generic_missing_its_texture_weights(session_folder, tmp_path, capsys):
    import numpy as np

    with np.load(session_folder / "generic.npz") as z:
        arrays = dict(z)
    arrays["textures"] = np.zeros((2, 8, 8, 3), np.uint8)       # two key textures, no weights
    np.savez(tmp_path / "generic.npz", **arrays)
    out = tmp_path / "p.cpkg"
    err = _one_line_error(capsys, ["build", str(session_folder), "-o", str(out), "--generic", str(tmp_path / "generic.npz"),
                                   "--landmarks", str(session_folder / "generic_landmarks.json"), "--levels", "0", "-q"])
    assert f"{tmp_path / 'generic.npz'}: texture_weights: expected a (2, P + 1) array for the 2 textures, found none" in err
    assert not out.exists()
