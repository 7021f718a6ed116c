"""The conformation package format: round trip, schema, and every corruption named."""

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from runtime import package as pk
from runtime.package import ConformationPackage, PackageFormatError, Parameter, Textures

SCHEMA = Path(pk.__file__).parent / "schema" / "package-1.schema.json"


def make_package(n_params=6, textures=True, seed=0):
    """A small valid package: an octahedron with a random basis and two textures."""
    rng = np.random.default_rng(seed)
    mean = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32) * 50
    faces = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], np.int32
    )
    basis = rng.normal(size=(n_params, 6, 3)).astype(np.float32)
    uv = rng.uniform(size=(6, 2)).astype(np.float32)
    tex = None
    if textures:
        tex = Textures(
            mode="convex",
            images=rng.integers(0, 256, size=(2, 8, 8, 3), dtype=np.uint8),
            weights=rng.normal(size=(2, n_params + 1)),
        )
    return ConformationPackage(
        speaker="octahedron",
        mean=mean,
        basis=basis,
        faces=faces,
        uv=uv,
        parameters=[Parameter(name, pk.PARAMETER_DESCRIPTIONS[name]) for name in pk.PARAMETER_NAMES[:n_params]],
        textures=tex,
        landmarks={"pronasale": 4},
        fdp={"9.3": 4},
        fapu={"MNS0": 0.02},
        fleshpoints={"nose_000": [0, 0.2, 0.3, 0.5]},
        provenance={"generator": "tests", "seed": seed},
    )


def test_round_trip_is_exact(tmp_path):
    original = make_package()
    path = tmp_path / "octa.cpkg"
    pk.save_package(original, path)
    loaded = pk.load_package(path)
    for name in ("mean", "basis", "faces", "uv"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(original, name))
        assert getattr(loaded, name).dtype == getattr(original, name).dtype
    np.testing.assert_array_equal(loaded.textures.images, original.textures.images)
    np.testing.assert_allclose(loaded.textures.weights, original.textures.weights)
    assert loaded.parameters == original.parameters
    assert loaded.landmarks == original.landmarks and loaded.fdp == original.fdp
    assert loaded.fleshpoints == original.fleshpoints and loaded.provenance == original.provenance
    alpha = np.linspace(-1, 1, 6)
    np.testing.assert_allclose(loaded.articulate(alpha), original.articulate(alpha))


def test_package_without_textures_round_trips(tmp_path):
    path = tmp_path / "plain.cpkg"
    pk.save_package(make_package(n_params=3, textures=False), path)
    loaded = pk.load_package(path)
    assert loaded.textures is None and loaded.parameter_names == pk.PARAMETER_NAMES[:3]


def test_archive_lists_the_documented_members(tmp_path):
    path = tmp_path / "octa.cpkg"
    pk.save_package(make_package(), path)
    with zipfile.ZipFile(path) as zf:
        assert sorted(zf.namelist()) == sorted(
            ["manifest.json", "mean.npy", "basis.npy", "faces.npy", "uv.npy", "textures.npy"]
        )


def test_written_manifest_validates_against_schema(tmp_path):
    import jsonschema
    schema = json.loads(SCHEMA.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    for kwargs in ({}, {"textures": False}):
        path = tmp_path / "p.cpkg"
        pk.save_package(make_package(**kwargs), path)
        jsonschema.validate(pk.read_manifest(path), schema)


def test_schema_rejects_what_the_reader_rejects():
    import jsonschema
    schema = json.loads(SCHEMA.read_text())
    manifest = pk.manifest_of(make_package())
    jsonschema.validate(manifest, schema)
    for mutate in (
        lambda m: m.update(format_version=[2, 0]),
        lambda m: m.update(units="inch"),
        lambda m: m["arrays"]["mean"].update(dtype="float64"),
        lambda m: m["parameters"][0].update(sd=0),
        lambda m: m.pop("arrays"),
    ):
        bad = json.loads(json.dumps(manifest))
        mutate(bad)
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, schema)


def test_write_is_atomic_and_refuses_invalid_packages(tmp_path):
    path = tmp_path / "bad.cpkg"
    bad = make_package()
    bad.mean = bad.mean.copy()
    bad.mean[2, 1] = np.nan
    with pytest.raises(PackageFormatError, match=r"mean\.npy.*finite"):
        pk.save_package(bad, path)
    assert list(tmp_path.iterdir()) == []


def test_save_replaces_an_existing_file(tmp_path):
    path = tmp_path / "p.cpkg"
    pk.save_package(make_package(seed=1), path)
    pk.save_package(make_package(seed=2), path)
    assert pk.load_package(path).provenance["seed"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.cpkg"]


# ---------------------------------------------------------------------------------------------
# Corruptions: each is a PackageFormatError whose message names the problem.


def rewrite(path, *, manifest=None, members=None, drop=(), extra=()):
    """Rebuild a package archive with a changed manifest or members."""
    with zipfile.ZipFile(path) as zf:
        contents = {name: zf.read(name) for name in zf.namelist()}
    if manifest is not None:
        contents["manifest.json"] = json.dumps(manifest).encode()
    contents.update(members or {})
    for name in drop:
        contents.pop(name)
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in list(contents.items()) + list(extra):
            zf.writestr(name, data)


def npy(array):
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


@pytest.fixture
def saved(tmp_path):
    path = tmp_path / "speaker.cpkg"
    pk.save_package(make_package(), path)
    return path


def corrupt_not_zip(path):
    path.write_bytes(b"this is not a zip file at all")


def corrupt_truncated(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def corrupt_major_version(path):
    m = pk.read_manifest(path)
    m["format_version"] = [2, 0]
    rewrite(path, manifest=m)


def corrupt_missing_member(path):
    rewrite(path, drop=["basis.npy"])


def corrupt_missing_manifest(path):
    rewrite(path, drop=["manifest.json"])


def corrupt_shape(path):
    rewrite(path, members={"mean.npy": npy(np.zeros((5, 3), np.float32))})


def corrupt_dtype(path):
    rewrite(path, members={"faces.npy": npy(np.zeros((8, 3), np.int64))})


def corrupt_nan_in_basis(path):
    basis = np.zeros((6, 6, 3), np.float32)
    basis[3, 2, 1] = np.inf
    rewrite(path, members={"basis.npy": npy(basis)})


def corrupt_nan_in_mean(path):
    mean = np.zeros((6, 3), np.float32)
    mean[1, 0] = np.nan
    rewrite(path, members={"mean.npy": npy(mean)})


def corrupt_face_index(path):
    faces = np.zeros((8, 3), np.int32)
    faces[5, 2] = 6
    rewrite(path, members={"faces.npy": npy(faces)})


def corrupt_escaping_member(path):
    rewrite(path, extra=[("../../etc/evil.npy", b"x")])


def corrupt_larger_than_declared(path):
    rewrite(path, members={"uv.npy": npy(np.zeros((6, 2), np.float32)) + b"\0" * 4096})


def corrupt_declared_shape_wrong(path):
    m = pk.read_manifest(path)
    m["arrays"]["uv"]["shape"] = [6, 3]
    rewrite(path, manifest=m)


def corrupt_pickled_member(path):
    rewrite(path, members={"uv.npy": npy(np.array([object()] * 12, dtype=object).reshape(6, 2))})


def corrupt_manifest_json(path):
    rewrite(path, members={"manifest.json": b"{not json"})


def corrupt_weights_shape(path):
    m = pk.read_manifest(path)
    m["textures"]["weights"] = [[1.0, 0.0]]
    rewrite(path, manifest=m)


CORRUPTIONS = {
    corrupt_not_zip: r"archive: expected a ZIP file",
    corrupt_truncated: r"archive: expected a ZIP file|truncated|corrupt",
    corrupt_major_version: r"format_version: expected major version 1 .*found 2\.0",
    corrupt_missing_member: r"arrays\.basis\.member: expected member 'basis\.npy'.*no such member",
    corrupt_missing_manifest: r"manifest\.json: expected a manifest\.json member, found no such member",
    corrupt_shape: r"mean\.npy: expected shape \[6, 3\] float32 .*found shape \[5, 3\] float32",
    corrupt_dtype: r"faces\.npy: expected shape \[8, 3\] int32 .*found shape \[8, 3\] int64",
    corrupt_nan_in_basis: r"basis\.npy: expected finite values, found inf at index \[3, 2, 1\]",
    corrupt_nan_in_mean: r"mean\.npy: expected finite values, found nan at index \[1, 0\]",
    corrupt_face_index: r"faces\.npy: expected vertex indices in \[0, 6\), found face 5",
    corrupt_escaping_member: r"member '\.\./\.\./etc/evil\.npy': expected a path inside the archive",
    corrupt_larger_than_declared: r"uv\.npy: expected .*found .*larger than declared",
    corrupt_declared_shape_wrong: r"manifest\.arrays\.uv: expected shape \[6, 2\] float32, found shape \[6, 3\]",
    corrupt_pickled_member: r"uv\.npy: expected .*(object|pickle)",
    corrupt_manifest_json: r"manifest\.json: expected a JSON document",
    corrupt_weights_shape: r"manifest\.textures\.weights: expected a \(2, 7\) matrix",
}


@pytest.mark.parametrize("corrupt", list(CORRUPTIONS), ids=lambda f: f.__name__[8:])
def test_corrupt_package_names_the_problem(saved, corrupt):
    corrupt(saved)
    with pytest.raises(PackageFormatError, match=CORRUPTIONS[corrupt]) as info:
        pk.load_package(saved)
    message = str(info.value)
    assert message.startswith(str(saved)) and "\n" not in message


def test_newer_minor_version_is_read(saved):
    m = pk.read_manifest(saved)
    m["format_version"] = [1, 7]
    m["a_future_optional_field"] = {"anything": True}
    rewrite(saved, manifest=m)
    assert pk.load_package(saved).n_vertices == 6


def test_alpha_vector_names_unknown_parameters():
    package = make_package()
    np.testing.assert_array_equal(package.alpha_vector({"lip_open": 2}), [0, 0, 2, 0, 0, 0])
    with pytest.raises(KeyError, match="unknown parameter 'smile'"):
        package.alpha_vector({"smile": 1})


@pytest.mark.parametrize("corrupt", list(CORRUPTIONS), ids=lambda f: f.__name__[8:])
def test_cli_reports_each_corruption_in_one_line_with_exit_2(saved, corrupt, capsys):
    from talkinghead.cli import main

    corrupt(saved)
    assert main(["info", str(saved)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("talkinghead info: error: ") and err.count("\n") == 1 and "Traceback" not in err
    assert str(saved) in err


def test_loading_keeps_one_copy_of_the_textures(tmp_path):
    """Textures are decompressed straight into the array's buffer: no second copy on the way."""
    import tracemalloc

    package = make_package()
    rng = np.random.default_rng(1)
    package.textures = Textures(
        "linear", rng.integers(0, 256, size=(7, 512, 512, 4), dtype=np.uint8), np.eye(7)
    )
    path = tmp_path / "big.cpkg"
    pk.save_package(package, path)
    del package
    tracemalloc.start()
    try:
        loaded = pk.load_package(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    size = loaded.textures.images.nbytes
    assert size == 7 * 512 * 512 * 4
    # A few MiB of read chunks and zlib buffers on top of the one copy; a second copy would
    # add the whole 7 MiB.
    assert peak < size + 4 * 2**20, f"peak {peak / 2**20:.1f} MiB for {size / 2**20:.1f} MiB of textures"
