"""Format 1.2's organs: declared, validated, round-tripped; 1.0 and 1.1 files still read."""

import json
import zipfile

import numpy as np
import pytest

from runtime import package as pk
from runtime.package import LinearMotion, Organ, PackageFormatError, RigidMotion, RigidStep

from .test_package import SCHEMA, make_package
from .test_package_markers import rewrite_manifest, saved_manifest, with_markers


def tetrahedron(offset=(0.0, 0.0, 0.0)):
    v = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], np.float32) + np.float32(offset)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int32)
    return v, f


def with_organs(seed=0, markers=False):
    rng = np.random.default_rng(seed)
    package = with_markers(seed=seed) if markers else make_package(seed=seed)
    v, f = tetrahedron()
    jaw = RigidMotion(pivot=np.array([0.0, -10.0, 5.0]), steps=[
        RigidStep("jaw_open", axis=np.array([1.0, 0.0, 0.0]), degrees_per_sd=3.0,
                  translation_mm_per_sd=np.zeros(3), range=(-0.5, 3.0)),
        RigidStep("jaw_advance", axis=np.array([0.0, 1.0, 0.0]), degrees_per_sd=0.0,
                  translation_mm_per_sd=np.array([0.0, 0.0, 1.6]))])
    package.organs = [
        Organ("upper_teeth", v, f, RigidMotion(pivot=np.zeros(3)), colour=(0.93, 0.9, 0.82)),
        Organ("lower_teeth", v + np.float32([0, -5, 0]), f, jaw, colour=(0.9, 0.9, 0.8)),
        Organ("tongue", v * np.float32(0.5), f,
              LinearMotion(basis=rng.normal(size=(6, 4, 3)).astype(np.float32)),
              uv=rng.uniform(size=(4, 2)).astype(np.float32),
              texture=rng.integers(0, 256, size=(4, 4, 3), dtype=np.uint8)),
    ]
    return package


def test_organs_round_trip_exactly(tmp_path):
    original = with_organs()
    path = tmp_path / "o.cpkg"
    pk.save_package(original, path)
    loaded = pk.load_package(path)
    assert [o.name for o in loaded.organs] == ["upper_teeth", "lower_teeth", "tongue"]
    for a, b in zip(original.organs, loaded.organs):
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)
        assert b.vertices.dtype == np.float32 and b.faces.dtype == np.int32
        assert a.colour == b.colour
    jaw = loaded.organ("lower_teeth").motion
    assert isinstance(jaw, RigidMotion) and [s.parameter for s in jaw.steps] == ["jaw_open", "jaw_advance"]
    assert jaw.steps[0].range == (-0.5, 3.0) and jaw.steps[1].range is None
    np.testing.assert_array_equal(jaw.pivot, [0.0, -10.0, 5.0])
    tongue = loaded.organ("tongue")
    np.testing.assert_array_equal(tongue.motion.basis, original.organ("tongue").motion.basis)
    np.testing.assert_array_equal(tongue.texture, original.organ("tongue").texture)
    assert tongue.colour is None
    manifest = saved_manifest(path)
    assert manifest["format_version"] == list(pk.FORMAT_VERSION) == [1, 3]
    assert manifest["arrays"]["organ_tongue_basis"]["shape"] == [6, 4, 3]
    with zipfile.ZipFile(path) as zf:
        assert "organ_lower_teeth_vertices.npy" in zf.namelist()


def test_unknown_organ_name_is_a_key_error_naming_the_organs():
    with pytest.raises(KeyError, match="upper_teeth, lower_teeth, tongue"):
        with_organs().organ("palate")


@pytest.mark.parametrize("version", [[1, 0], [1, 1]])
def test_older_packages_without_organs_still_read(tmp_path, version):
    path = tmp_path / "old.cpkg"
    pk.save_package(with_markers() if version == [1, 1] else make_package(), path)
    manifest = saved_manifest(path)
    assert "organs" not in manifest
    manifest["format_version"] = version
    rewrite_manifest(path, manifest)
    loaded = pk.load_package(path)
    assert loaded.organs == []
    assert (loaded.markers is not None) == (version == [1, 1])


def _organs_not_a_list(m):
    m["organs"] = {"upper_teeth": {}}


def _duplicate_name(m):
    m["organs"][1]["name"] = "upper_teeth"


def _bad_name(m):
    m["organs"][0]["name"] = "Upper Teeth"


def _unknown_field(m):
    m["organs"][0]["shine"] = 1.0


def _vertices_not_declared(m):
    m["organs"][0]["vertices"] = "nowhere"


def _vertices_are_the_face(m):
    m["organs"][0]["vertices"] = "mean"


def _shared_array(m):
    m["organs"][1]["faces"] = m["organs"][0]["faces"]


def _vertices_float64(m):
    m["arrays"]["organ_upper_teeth_vertices"]["dtype"] = "float64"


def _colour_and_texture(m):
    m["organs"][2]["colour"] = [1, 1, 1]


def _neither_colour_nor_texture(m):
    del m["organs"][0]["colour"]


def _colour_out_of_range(m):
    m["organs"][0]["colour"] = [1.2, 0.5, 0.5]


def _uv_without_texture(m):
    del m["organs"][2]["texture"]


def _unknown_motion(m):
    m["organs"][1]["motion"]["type"] = "spline"


def _step_unknown_parameter(m):
    m["organs"][1]["motion"]["steps"][0]["parameter"] = "smile"


def _steps_out_of_order(m):
    steps = m["organs"][1]["motion"]["steps"]
    steps.reverse()


def _axis_not_unit(m):
    m["organs"][1]["motion"]["steps"][0]["axis"] = [2.0, 0.0, 0.0]


def _range_reversed(m):
    m["organs"][1]["motion"]["steps"][0]["range"] = [3.0, -1.0]


def _pivot_short(m):
    m["organs"][1]["motion"]["pivot"] = [0.0, 1.0]


def _degrees_not_a_number(m):
    m["organs"][1]["motion"]["steps"][0]["degrees_per_sd"] = "3"


def _basis_wrong_shape(m):
    m["arrays"]["organ_tongue_basis"]["shape"] = [5, 4, 3]


def _texture_two_channels(m):
    m["arrays"]["organ_tongue_texture"]["shape"] = [4, 4, 2]


CASES = {
    _organs_not_a_list: r"manifest\.organs: expected a list",
    _duplicate_name: r"manifest\.organs\[1\]\.name: expected unique organ names",
    _bad_name: r"manifest\.organs\[0\]\.name: expected a name of lower-case letters",
    _unknown_field: r"manifest\.organs\[0\]: expected fields .*also \['shine'\]",
    _vertices_not_declared: r"manifest\.organs\[0\]\.vertices: expected the name of a declared array",
    _vertices_are_the_face: r"manifest\.organs\[0\]\.vertices: expected an array of this organ field alone",
    _shared_array: r"manifest\.organs\[1\]\.faces: expected an array of this organ field alone",
    _vertices_float64: r"manifest\.arrays\.organ_upper_teeth_vertices: expected shape \['N', 3\] float32",
    _colour_and_texture: r"manifest\.organs\[2\]: expected a colour or a texture .* found both",
    _neither_colour_nor_texture: r"manifest\.organs\[0\]: expected a colour or a texture .* found neither",
    _colour_out_of_range: r"manifest\.organs\[0\]\.colour: expected 3 numbers in \[0, 1\]",
    _uv_without_texture: r"manifest\.organs\[2\]: expected uv and texture together",
    _unknown_motion: r"manifest\.organs\[1\]\.motion\.type: expected 'rigid' or 'linear', found 'spline'",
    _step_unknown_parameter: r"motion\.steps\[0\]\.parameter: expected one of the parameters",
    _steps_out_of_order: r"motion\.steps\[1\]\.parameter: expected each parameter once, in the package's",
    _axis_not_unit: r"motion\.steps\[0\]\.axis: expected a unit vector",
    _range_reversed: r"motion\.steps\[0\]\.range: expected \[min, max\]",
    _pivot_short: r"motion\.pivot: expected 3 finite numbers",
    _degrees_not_a_number: r"motion\.steps\[0\]\.degrees_per_sd: expected a finite number",
    _basis_wrong_shape: r"manifest\.arrays\.organ_tongue_basis: expected shape \[6, 4, 3\] float32",
    _texture_two_channels: r"manifest\.arrays\.organ_tongue_texture: expected shape \['N', 'N', '3\|4'\] uint8",
}


@pytest.mark.parametrize("corrupt", list(CASES), ids=lambda f: f.__name__[1:])
def test_a_bad_organ_is_named(tmp_path, corrupt):
    path = tmp_path / "o.cpkg"
    pk.save_package(with_organs(), path)
    manifest = saved_manifest(path)
    corrupt(manifest)
    rewrite_manifest(path, manifest)
    with pytest.raises(PackageFormatError, match=CASES[corrupt]):
        pk.load_package(path)


def test_bad_organ_values_are_refused_on_save():
    package = with_organs()
    package.organs[0].faces = package.organs[0].faces.copy()
    package.organs[0].faces[2, 1] = 4
    with pytest.raises(PackageFormatError, match=r"organ_upper_teeth_faces\.npy: expected vertex indices in \[0, 4\)"):
        pk.save_package(package, "never-written.cpkg")
    package = with_organs()
    package.organs[2].motion.basis[1, 2, 0] = np.inf
    with pytest.raises(PackageFormatError, match=r"organ_tongue_basis\.npy: expected finite values"):
        pk.save_package(package, "never-written.cpkg")


def test_nan_in_stored_organ_vertices_is_refused_on_load(tmp_path):
    path = tmp_path / "o.cpkg"
    pk.save_package(with_organs(), path)
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    import io

    buffer = io.BytesIO()
    np.save(buffer, np.full((4, 3), np.nan, np.float32))
    members["organ_lower_teeth_vertices.npy"] = buffer.getvalue()
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    with pytest.raises(PackageFormatError, match=r"organ_lower_teeth_vertices\.npy: expected finite values"):
        pk.load_package(path)


def test_manifests_with_organs_validate_against_the_schema_and_it_rejects_bad_ones(tmp_path):
    import jsonschema
    schema = json.loads(SCHEMA.read_text())
    path = tmp_path / "o.cpkg"
    pk.save_package(with_organs(markers=True), path)
    manifest = saved_manifest(path)
    jsonschema.validate(manifest, schema)
    for corrupt in (_colour_and_texture, _neither_colour_nor_texture, _unknown_motion, _bad_name, _unknown_field,
                    _uv_without_texture):
        bad = json.loads(json.dumps(manifest))
        corrupt(bad)
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, schema)
