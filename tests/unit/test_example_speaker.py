"""The shipped example speaker (runtime/data/example.cpkg): it loads with the current format, it
is small, it credits its sources, the name ``example`` finds it, and it is what the build script
makes now from ../shared/data."""

import importlib.util
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from runtime.package import EXAMPLE, FORMAT_VERSION, load_package, package_file, read_manifest

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "runtime" / "data" / "example.cpkg"


def _script():
    spec = importlib.util.spec_from_file_location("build_example", ROOT / "examples" / "build_example.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_committed_example_loads_with_the_current_format_and_is_at_most_3_mb():
    assert COMMITTED.stat().st_size <= 3 * 2**20
    with zipfile.ZipFile(COMMITTED) as zf:
        manifest = json.loads(zf.read("manifest.json"))
    assert tuple(manifest["format_version"]) == FORMAT_VERSION
    package = load_package(COMMITTED)
    # The real textured head: the scan's colour map, its landmarks and feature points, teeth.
    assert package.n_vertices > 5000 and package.textures is not None
    assert package.textures.images.shape[1:3] == (1024, 1024)
    assert {"gnathion", "pronasale"} <= set(package.landmarks) and "2.1" in package.fdp
    assert {"upper_teeth", "lower_teeth"} <= {organ.name for organ in package.organs}


def test_the_example_credits_the_scan_under_cc_by_3_and_the_face_cap_performance():
    credits = read_manifest(COMMITTED)["provenance"]["credits"]
    assert "Lee Perry-Smith" in credits["scan"] and "CC BY 3.0" in credits["scan"]
    assert "Face Cap" in credits["performance"] and "three.js" in credits["performance"]
    assert credits == _script().CREDITS


def test_the_name_example_resolves_to_the_shipped_file_unless_a_file_of_that_name_is_here(tmp_path, monkeypatch):
    assert package_file(EXAMPLE).resolve() == COMMITTED.resolve()
    assert package_file(Path("example")).resolve() == COMMITTED.resolve()
    assert package_file("speaker.cpkg") == Path("speaker.cpkg")
    monkeypatch.chdir(tmp_path)
    assert load_package("example").n_vertices == load_package(COMMITTED).n_vertices
    (tmp_path / "example").write_bytes(b"not a package")  # a file named example here wins: it is a path
    assert package_file("example") == Path("example")
    with pytest.raises(ValueError, match="ZIP"):
        load_package("example")


def test_info_example_shows_the_textured_head(capsys):
    from talkinghead.cli import main

    assert main(["info", "example"]) == 0
    text = capsys.readouterr().out
    assert "example: speaker 'facecap-session'" in text
    assert "textures    1 x 1024x1024 RGB uint8" in text and "credits" in text


@pytest.mark.data
def test_the_committed_example_is_what_the_build_script_makes_now(shared_data):
    built = _script().build_example(shared_data)
    committed = load_package(COMMITTED)
    assert built.parameter_names == committed.parameter_names
    np.testing.assert_array_equal(built.faces, committed.faces)
    np.testing.assert_allclose(built.mean, committed.mean, atol=0.01)           # mm
    np.testing.assert_allclose(built.basis, committed.basis, atol=0.01)         # mm per SD
    np.testing.assert_allclose(built.uv, committed.uv, atol=1e-5)
    assert np.abs(built.textures.images.astype(int) - committed.textures.images).max() <= 1
    assert built.landmarks == committed.landmarks and built.fdp == committed.fdp
    assert [o.name for o in built.organs] == [o.name for o in committed.organs]
    for mine, theirs in zip(built.organs, committed.organs):
        np.testing.assert_allclose(mine.vertices, theirs.vertices, atol=0.01)
    assert built.provenance["credits"] == committed.provenance["credits"]
