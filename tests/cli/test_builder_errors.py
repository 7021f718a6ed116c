"""The builder's input errors reach the user as one line with exit status 2, never a traceback."""

import pytest

from conformation.phantom.head import make_phantom
from conformation.phantom.session import write_phantom_session
from talkinghead.cli import main


@pytest.fixture(scope="module")
def session_folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli_session")
    write_phantom_session(root, 1, n_frames=16, n_face=60, with_textures=False, phantom=make_phantom(1, texture_size=32),
                          photos=False)
    return root


def _one_line_error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


def test_build_of_a_session_with_misnamed_groups(session_folder, tmp_path, capsys):
    toml = session_folder / "session.toml"
    original = toml.read_text()
    try:
        toml.write_text(original.replace("\njaw = [", "\nmandible = [").replace("\nchin = [", "\nmandible_tip = ["))
        err = _one_line_error(capsys, ["build", str(session_folder), "-o", str(tmp_path / "p.cpkg"), "--levels", "0", "-q"])
    finally:
        toml.write_text(original)
    assert f"{toml}: groups: DOF 'jaw_open' expected points" in err
    assert "['jaw', 'chin']" in err and "'mandible'" in err
    assert not (tmp_path / "p.cpkg").exists()
