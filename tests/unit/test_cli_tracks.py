"""One track on every speaker: the CLI leaves out what a speaker lacks, refuses typos and --strict."""

import re

import numpy as np
import pytest

from render.gltf import accessor_array, read_glb
from runtime import package as pk
from talkinghead.cli import main

SIX = pk.PARAMETER_NAMES
FIVE = SIX[:5]


def save(tmp_path, names, speaker):
    """An octahedron whose parameters move its six vertices in six different ways."""
    mean = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32) * 50
    faces = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
                     np.int32)
    basis = np.random.default_rng(len(names)).normal(0, 3, (len(names), 6, 3)).astype(np.float32)
    package = pk.ConformationPackage(
        speaker=speaker, mean=mean, basis=basis, faces=faces, uv=np.zeros((6, 2), np.float32),
        parameters=[pk.Parameter(n) for n in names])
    path = tmp_path / f"{speaker}.cpkg"
    pk.save_package(package, path)
    return path


def track_file(tmp_path, names, name="t.csv"):
    path = tmp_path / name
    rows = [[0.0] + [0.5 * (k + 1) for k in range(len(names))], [0.4] + [-0.25 * (k + 1) for k in range(len(names))]]
    path.write_text("time," + ",".join(names) + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def animation(path):
    doc, blob = read_glb(path.read_bytes())
    sampler = doc["animations"][0]["samplers"][0]
    return accessor_array(doc, blob, sampler["output"]).reshape(-1, len(doc["meshes"][0]["weights"]))


def test_six_parameter_track_exports_on_five_parameter_speaker_with_the_note(tmp_path, capsys):
    five = save(tmp_path, FIVE, "facecap-session")
    out = tmp_path / "x.glb"
    assert main(["export", str(five), "-o", str(out), "--track", str(track_file(tmp_path, SIX))]) == 0
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        "talkinghead: warning: larynx: not a parameter of speaker 'facecap-session'; ignored"]
    np.testing.assert_allclose(animation(out), [[0.5, 1, 1.5, 2, 2.5], [-0.25, -0.5, -0.75, -1, -1.25]])


def test_strict_refuses_it_and_writes_nothing(tmp_path, capsys):
    five = save(tmp_path, FIVE, "facecap-session")
    out = tmp_path / "x.glb"
    argv = ["export", str(five), "-o", str(out), "--track", str(track_file(tmp_path, SIX)), "--strict"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "'larynx' is not a parameter of speaker 'facecap-session'" in err and err.count("\n") == 1
    assert not out.exists()


def test_five_parameter_track_exports_on_six_parameter_speaker(tmp_path, capsys):
    six = save(tmp_path, SIX, "six")
    out = tmp_path / "x.glb"
    assert main(["export", str(six), "-o", str(out), "--track", str(track_file(tmp_path, FIVE)), "--strict"]) == 0
    assert "warning" not in capsys.readouterr().err
    np.testing.assert_allclose(animation(out)[:, 5], 0)
    np.testing.assert_allclose(animation(out)[0, :5], [0.5, 1, 1.5, 2, 2.5])


def test_a_misspelt_column_is_refused_with_the_known_names(tmp_path, capsys):
    five = save(tmp_path, FIVE, "facecap-session")
    names = list(SIX)
    names[5] = "larnyx"
    assert main(["export", str(five), "-o", str(tmp_path / "x.glb"), "--track",
                 str(track_file(tmp_path, names))]) == 2
    err = capsys.readouterr().err
    assert "column 'larnyx': unknown parameter 'larnyx': expected one of jaw_open" in err


def test_convert_onto_a_package_drops_the_channel_with_the_note(tmp_path, capsys):
    five = save(tmp_path, FIVE, "facecap-session")
    out = tmp_path / "five.csv"
    assert main(["convert", str(track_file(tmp_path, SIX)), str(out), "--package", str(five)]) == 0
    assert "larynx: not a parameter" in capsys.readouterr().err
    assert out.read_text().splitlines()[0] == "time," + ",".join(FIVE)


def test_render_param_keeps_refusing_what_the_speaker_lacks(tmp_path, capsys):
    five = save(tmp_path, FIVE, "facecap-session")
    assert main(["render", str(five), "--param", "larynx=1", "-o", str(tmp_path / "x.png")]) == 2
    assert "--param: 'larynx' is not a parameter of speaker 'facecap-session'" in capsys.readouterr().err
    assert main(["render", str(five), "--param", "larnyx=1", "-o", str(tmp_path / "x.png")]) == 2
    assert "--param: unknown parameter 'larnyx'" in capsys.readouterr().err


@pytest.mark.parametrize("names, line", [
    (FIVE, "parameters  5 (SD units): 5 of the standard six, lacks larynx"),
    (SIX, "parameters  6 (SD units): 6 of the standard six"),
    (FIVE + ("tongue_tip",), "parameters  6 (SD units): 5 of the standard six, lacks larynx; its own: tongue_tip"),
])
def test_info_says_which_of_the_standard_six_a_speaker_has(tmp_path, capsys, names, line):
    assert main(["info", str(save(tmp_path, names, "s"))]) == 0
    assert line in capsys.readouterr().out


@pytest.fixture(scope="module")
def phantom_path(tmp_path_factory):
    import conformation.phantom.head as phantom
    from conformation.phantom.fdp import with_mpeg4

    path = tmp_path_factory.mktemp("phantom") / "phantom.cpkg"
    pk.save_package(with_mpeg4(phantom.phantom_package(0, texture_size=32, n_samples=40)), path)
    return path


def test_convert_of_phonemes_to_fap_writes_what_the_peers_read(tmp_path, capsys, phantom_path):
    from runtime.mpeg4.fap_files import read_fap

    phonemes = tmp_path / "p.tsv"
    phonemes.write_text("0.0 0.3 sil\n0.3 0.5 m\n0.5 0.8 aa\n0.8 1.0 s\n1.0 1.3 uw\n1.3 1.6 sil\n")
    out, greta = tmp_path / "p.fap", tmp_path / "g.fap"
    assert main(["convert", str(phonemes), str(out), "--package", str(phantom_path)]) == 0
    assert main(["convert", str(phonemes), str(greta), "--package", str(phantom_path), "--fap-form", "greta"]) == 0
    value_lines = out.read_text().splitlines()[2::2]
    assert len(value_lines) > 30 and all(re.fullmatch(r"-?\d+", x) for line in value_lines for x in line.split())
    stream = read_fap(out)
    assert stream.column(3).min() >= 0 and stream.column(14).min() >= 0
    assert read_fap(greta).same_as(stream)
    assert len(greta.read_text().splitlines()[1].split()) == 69
