"""Format 1.3's calibration: declared, validated, round-tripped, applied; 1.0-1.2 files still read."""

import json

import numpy as np
import pytest

from runtime import package as pk
from runtime.package import Calibration, PackageFormatError
from runtime.rigs.solve import alpha_from_weights, weights_from_alpha

from .test_package import SCHEMA, make_package
from .test_package_markers import rewrite_manifest, saved_manifest


def with_calibration(seed=0, k=3):
    package = make_package(seed=seed)
    rng = np.random.default_rng(seed)
    p, v = package.n_parameters, package.n_vertices
    d = rng.normal(size=(k, 20))
    package.calibration = Calibration(
        scheme="custom", names=[f"shape{i}" for i in range(k)], rig={"file": "rig.glb", "mesh": "face", "vertices": 20},
        method="geometry", shapes=rng.normal(size=(k, v, 3)).astype(np.float32), normal=d @ d.T,
        rhs=rng.normal(size=(k, p + 1)), inverse=rng.normal(size=(p, k + 1)), residual_mm=0.4, fit={"note": "test"})
    return package


def test_calibration_round_trips(tmp_path):
    original = with_calibration()
    path = tmp_path / "c.cpkg"
    pk.save_package(original, path)
    loaded = pk.load_package(path).calibration
    assert loaded.names == ["shape0", "shape1", "shape2"] and loaded.scheme == "custom" and loaded.method == "geometry"
    assert loaded.rig == {"file": "rig.glb", "mesh": "face", "vertices": 20} and loaded.residual_mm == 0.4
    for key in ("shapes", "normal", "rhs", "inverse"):
        np.testing.assert_array_equal(getattr(loaded, key), getattr(original.calibration, key))
    manifest = saved_manifest(path)
    assert manifest["format_version"] == [1, 3] and manifest["calibration"]["normal"] == "calibration_normal"
    import jsonschema

    jsonschema.validate(manifest, json.loads(SCHEMA.read_text()))


@pytest.mark.parametrize("version", [[1, 0], [1, 1], [1, 2]])
def test_older_packages_read_without_calibration(tmp_path, version):
    path = tmp_path / "old.cpkg"
    pk.save_package(make_package(), path)
    manifest = saved_manifest(path)
    manifest["format_version"] = version
    rewrite_manifest(path, manifest)
    assert pk.load_package(path).calibration is None


def _scheme(m):
    m["calibration"]["scheme"] = "blendshapes"


def _names_repeated(m):
    m["calibration"]["names"][1] = "shape0"


def _unknown_field(m):
    m["calibration"]["gain"] = 2


def _array_missing(m):
    m["calibration"]["rhs"] = "nowhere"


def _array_shape(m):
    m["arrays"]["calibration_inverse"]["shape"] = [2, 4]


def _residual(m):
    m["calibration"]["residual_mm"] = -1


@pytest.mark.parametrize("edit, message", [
    (_scheme, r"manifest\.calibration\.scheme: expected arkit or oculus or vrm or custom, found 'blendshapes'"),
    (_names_repeated, r"manifest\.calibration\.names: expected a non-empty list of unique names"),
    (_unknown_field, r"manifest\.calibration: expected fields .*found also \['gain'\]"),
    (_array_missing, r"manifest\.calibration\.rhs: expected the name of a declared calibration array, found 'nowhere'"),
    (_array_shape, r"manifest\.arrays\.calibration_inverse: expected shape \[6, 4\] float64, found shape \[2, 4\]"),
    (_residual, r"manifest\.calibration\.residual_mm: expected a finite number >= 0"),
])
def test_bad_calibration_names_the_field(tmp_path, edit, message):
    path = tmp_path / "c.cpkg"
    pk.save_package(with_calibration(), path)
    manifest = saved_manifest(path)
    edit(manifest)
    rewrite_manifest(path, manifest)
    with pytest.raises(PackageFormatError, match=message):
        pk.load_package(path)


def test_a_non_symmetric_normal_matrix_is_refused(tmp_path):
    package = with_calibration()
    package.calibration.normal[0, 1] += 1.0
    with pytest.raises(PackageFormatError, match=r"calibration_normal\.npy: expected a symmetric matrix"):
        pk.save_package(package, tmp_path / "c.cpkg")


def test_applied_both_ways():
    """A rig whose shapes are the speaker's basis itself: weights = alpha inside the box, and back."""
    package = make_package()
    p = package.n_parameters
    d = np.asarray(package.basis, dtype=np.float64).reshape(p, -1)
    c = 0.2 * d.sum(axis=0)                                   # the mean face is the rig at w = 0.2
    normal = d @ d.T
    calibration = Calibration(scheme="custom", names=list(package.parameter_names), rig={}, method="geometry",
                              shapes=package.basis, normal=normal,
                              rhs=np.concatenate([(d @ c)[:, None], normal], axis=1),
                              inverse=np.concatenate([-np.linalg.solve(normal, d @ c)[:, None], np.eye(p)], axis=1))
    alpha = np.array([[0.3, -0.1, 0.0, 0.5, -0.2, 0.1], [2.0, -1.0, 0.0, 0.0, 0.0, 0.0]])
    w = weights_from_alpha(calibration, alpha)
    np.testing.assert_allclose(w[0], alpha[0] + 0.2, atol=1e-9)
    assert w[1, 0] == 1.0 and w[1, 1] == 0.0                  # clamped to the box
    np.testing.assert_allclose(alpha_from_weights(calibration, w[0]), alpha[0], atol=1e-9)
