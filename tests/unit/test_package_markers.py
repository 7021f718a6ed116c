"""Format 1.1's marker model: declared, validated, round-tripped; 1.0 files still read."""

import io
import json
import zipfile

import numpy as np
import pytest

from runtime import package as pk
from runtime.package import MarkerModel, PackageFormatError

from .test_package import make_package


def with_markers(n_params=6, n_points=4, seed=0):
    rng = np.random.default_rng(seed)
    package = make_package(n_params=n_params, seed=seed)
    steps = []
    for k, name in enumerate(package.parameter_names):
        step = {"name": name, "coords": [3 * (k % n_points), 3 * (k % n_points) + 1],
                "direction": rng.normal(size=2).tolist(), "sd": 1.5 + k}
        if k == 0:
            step.update(skew=0.1, quadratic=rng.normal(size=3 * n_points).tolist(), rotation_rad_per_sd=[0.05, 0, 0])
        steps.append(step)
    package.markers = MarkerModel(labels=[f"lip_{i:03d}" for i in range(n_points)],
                                  mean=rng.normal(size=(n_points, 3)) * 20,
                                  columns=rng.normal(size=(n_params, n_points, 3)), steps=steps,
                                  skull={"skull_000": [0.0, 90.0, -10.0], "skull_001": [30.0, 80.0, -20.0]})
    return package


def saved_manifest(path):
    with zipfile.ZipFile(path) as zf:
        return json.loads(zf.read("manifest.json"))


def rewrite_manifest(path, manifest):
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    members["manifest.json"] = json.dumps(manifest).encode()
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)


def test_marker_model_round_trips_exactly_as_float64(tmp_path):
    original = with_markers()
    path = tmp_path / "m.cpkg"
    pk.save_package(original, path)
    loaded = pk.load_package(path).markers
    assert loaded.labels == original.markers.labels and loaded.skull == original.markers.skull
    np.testing.assert_array_equal(loaded.mean, original.markers.mean)
    np.testing.assert_array_equal(loaded.columns, original.markers.columns)
    assert loaded.mean.dtype == np.float64
    assert loaded.steps == original.markers.steps
    manifest = saved_manifest(path)
    assert manifest["format_version"] == list(pk.FORMAT_VERSION)
    assert manifest["arrays"]["marker_columns"]["shape"] == [6, 4, 3]


def test_a_format_1_0_package_without_markers_still_reads(tmp_path):
    path = tmp_path / "old.cpkg"
    pk.save_package(make_package(), path)
    manifest = saved_manifest(path)
    assert "markers" not in manifest
    manifest["format_version"] = [1, 0]
    rewrite_manifest(path, manifest)
    assert pk.load_package(path).markers is None


def _steps_renamed(m):
    m["markers"]["steps"][2]["name"] = "smile"


def _coords_out_of_range(m):
    m["markers"]["steps"][1]["coords"] = [0, 12]


def _direction_too_short(m):
    m["markers"]["steps"][1]["direction"] = [1.0]


def _sd_zero(m):
    m["markers"]["steps"][3]["sd"] = 0


def _quadratic_without_skew(m):
    del m["markers"]["steps"][0]["skew"]


def _columns_wrong_shape(m):
    m["arrays"]["marker_columns"]["shape"] = [5, 4, 3]


def _unknown_step_field(m):
    m["markers"]["steps"][0]["weights"] = [1]


def _array_not_declared(m):
    m["markers"]["mean"] = "nowhere"


def _skull_not_xyz(m):
    m["markers"]["skull"]["skull_000"] = [1.0, 2.0]


CASES = {
    _steps_renamed: r"manifest\.markers\.steps: expected one step per parameter",
    _coords_out_of_range: r"manifest\.markers\.steps\[1\]\.coords: expected coordinate indices in \[0, 12\)",
    _direction_too_short: r"manifest\.markers\.steps\[1\]\.direction: expected 2 finite numbers",
    _sd_zero: r"manifest\.markers\.steps\[3\]\.sd: expected a finite number > 0",
    _quadratic_without_skew: r"manifest\.markers\.steps\[0\]: expected skew and quadratic together",
    _columns_wrong_shape: r"manifest\.arrays\.marker_columns: expected shape \[6, 4, 3\] float64",
    _unknown_step_field: r"manifest\.markers\.steps\[0\]: expected fields .*also \['weights'\]",
    _array_not_declared: r"manifest\.markers\.mean: expected the name of a declared array",
    _skull_not_xyz: r"manifest\.markers\.skull: expected an object label -> \[x, y, z\]",
}


@pytest.mark.parametrize("corrupt", list(CASES), ids=lambda f: f.__name__[1:])
def test_a_bad_marker_model_is_named(tmp_path, corrupt):
    path = tmp_path / "m.cpkg"
    pk.save_package(with_markers(), path)
    manifest = saved_manifest(path)
    corrupt(manifest)
    rewrite_manifest(path, manifest)
    with pytest.raises(PackageFormatError, match=CASES[corrupt]):
        pk.load_package(path)


def test_nan_in_the_marker_arrays_is_refused_on_save_and_load(tmp_path):
    package = with_markers()
    package.markers.columns[2, 1, 0] = np.nan
    with pytest.raises(PackageFormatError, match=r"marker_columns\.npy: expected finite values"):
        pk.save_package(package, tmp_path / "nan.cpkg")
    good = tmp_path / "good.cpkg"
    pk.save_package(with_markers(), good)
    with zipfile.ZipFile(good) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    buffer = io.BytesIO()
    np.save(buffer, np.full((4, 3), np.inf))
    members["marker_mean.npy"] = buffer.getvalue()
    with zipfile.ZipFile(good, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    with pytest.raises(PackageFormatError, match=r"marker_mean\.npy: expected finite values"):
        pk.load_package(good)


def test_a_manifest_with_markers_validates_against_the_schema(tmp_path):
    import jsonschema
    from .test_package import SCHEMA

    path = tmp_path / "m.cpkg"
    pk.save_package(with_markers(), path)
    jsonschema.validate(saved_manifest(path), json.loads(SCHEMA.read_text()))
