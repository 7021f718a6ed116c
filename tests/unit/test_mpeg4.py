"""FAPUs and FAP <-> alpha through a package: known answers and round trips."""

import warnings

import numpy as np
import pytest

from runtime.mpeg4.basis import (EXPRESSIBLE_FAPS, Mpeg4Error, alpha_to_faps, fap_basis, fapu_distances,
                           fapu_from_distances, faps_to_alpha, faps_to_track, track_to_faps)
from runtime.mpeg4.fap_files import FAP_COUNT, FAP_GEOMETRY, FapStream, read_fap, write_fap
from runtime.package import PARAMETER_NAMES, ConformationPackage, Parameter
from runtime.tracks import Track

# A tiny "face": one vertex per feature point (positions in mm, x left, y up, z forward).
POINTS = {
    "3.1": (16, 9, 40), "3.3": (16, 3, 38), "3.5": (16, 7, 39), "3.6": (-16, 7, 39),
    "9.15": (0, -18, 45), "2.1": (0, -40, 40), "2.10": (0, -45, 38), "2.2": (0, -27, 44),
    "2.3": (0, -28, 44), "2.4": (12, -27, 37), "2.5": (-12, -27, 37), "2.6": (6, -27, 43),
    "2.7": (-6, -27, 43), "2.8": (5, -28, 42), "2.9": (-5, -28, 42), "8.1": (0, -25, 46),
    "8.2": (0, -31, 42), "8.3": (13, -26, 37), "8.4": (-13, -26, 37), "8.5": (7, -25, 43),
    "8.6": (-7, -25, 43), "8.7": (4, -31, 41), "8.8": (-4, -31, 41),
}


@pytest.fixture(scope="module")
def package():
    names = list(POINTS)
    mean = np.array([POINTS[n] for n in names], dtype=np.float32)
    rng = np.random.default_rng(7)
    basis = rng.normal(0, 1.5, (6, len(names), 3)).astype(np.float32)
    return ConformationPackage(
        speaker="points", mean=mean, basis=basis, faces=np.array([[0, 1, 2]], np.int32),
        uv=np.zeros((len(names), 2), np.float32),
        parameters=[Parameter(n) for n in PARAMETER_NAMES],
        fdp={n: i for i, n in enumerate(names)},
    )


def test_fapu_definitions():
    d = fapu_distances(POINTS)
    assert d == pytest.approx({"IRISD": 6, "ES": 32, "ENS": 25, "MNS": 9, "MW": 26})
    u = fapu_from_distances(d)
    assert u["MNS"] == pytest.approx(9 / 1024) and u["AU"] == 1e-5
    # a face in the wrong frame (mirrored) is refused, not given negative units
    mirrored = {k: (-x, y, z) for k, (x, y, z) in POINTS.items()}
    with pytest.raises(Mpeg4Error, match="MW|ES"):
        fapu_distances(mirrored)


def test_basis_rows_are_feature_point_displacements(package):
    b = fap_basis(package)
    assert b.numbers == EXPRESSIBLE_FAPS
    mns, mw = 9 / 1024, 26 / 1024
    A = package.basis.astype(np.float64)
    fdp = package.fdp
    row = {n: b.matrix[i] for i, n in enumerate(b.numbers)}
    np.testing.assert_allclose(row[3], -A[:, fdp["2.1"], 1] / mns, rtol=1e-12)     # open_jaw: down
    np.testing.assert_allclose(row[7], -A[:, fdp["2.5"], 0] / mw, rtol=1e-12)      # stretch right: -x
    np.testing.assert_allclose(row[53], A[:, fdp["8.3"], 0] / mw, rtol=1e-12)      # stretch left: +x
    np.testing.assert_allclose(row[16], A[:, fdp["2.3"], 2] / mns, rtol=1e-12)     # push_b_lip: +z
    # the same thing from geometry: move by alpha, measure the point, divide by the FAPU
    alpha = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2])
    moved = package.articulate(alpha)
    expect = -(moved[fdp["2.1"], 1] - package.mean[fdp["2.1"], 1]) / mns
    assert alpha_to_faps(alpha, b)[0] == pytest.approx(expect, rel=1e-5)


def test_round_trip_alpha_fap_alpha(package, tmp_path):
    rng = np.random.default_rng(3)
    t = np.arange(50) / 25.0
    values = np.clip(rng.normal(0, 1, (50, 6)), -3, 3)
    track = Track(t, values, PARAMETER_NAMES)
    stream = track_to_faps(track, package, fps=25, decimals=None)
    assert stream.n_frames == 50 and stream.mask[:, [n - 1 for n in EXPRESSIBLE_FAPS]].all()
    path = tmp_path / "t.fap"
    write_fap(stream, path)
    back = faps_to_track(read_fap(path), package, regularization=1e-9)
    np.testing.assert_allclose(back.times, t)
    np.testing.assert_allclose(back.values, values, atol=1e-6)


def test_masks_are_respected(package):
    b = fap_basis(package)
    alpha = np.array([1.0, -0.5, 0.8, 0.2, 0.0, 0.0])
    full = np.zeros((2, FAP_COUNT))
    cols = np.array(b.numbers) - 1
    full[:, cols] = alpha_to_faps(alpha, b)
    mask = np.zeros((2, FAP_COUNT), bool)
    mask[:, cols] = True
    # Frame 1: garbage in the FAPs it does not set must not matter; frame 0 sets nothing.
    mask[0] = False
    mask[1, cols[::2]] = False
    corrupted = full.copy()
    corrupted[1, cols[::2]] = 1e6
    got = faps_to_alpha(corrupted, mask, b, regularization=1e-9)
    np.testing.assert_allclose(got[0], 0.0)
    np.testing.assert_allclose(got[1], alpha, atol=1e-6)


def test_regularization_keeps_unobserved_parameters_at_zero(package):
    # Only FAPs of points that do not move with parameter 5 at all: it must stay at 0.
    pkg = ConformationPackage(**{**package.__dict__, "basis": package.basis.copy()})
    pkg.basis[5] = 0.0
    b = fap_basis(pkg)
    cols = np.array(b.numbers) - 1
    values = np.zeros((1, FAP_COUNT))
    values[0, cols] = alpha_to_faps(np.array([0.5, 0, 0, 0, 0, 0]), b)
    mask = np.zeros((1, FAP_COUNT), bool)
    mask[0, cols] = True
    got = faps_to_alpha(values, mask, b)
    assert got[0, 5] == 0.0
    assert got[0, 0] == pytest.approx(0.5, rel=1e-2)


def test_missing_feature_points_are_an_error(package):
    pkg = ConformationPackage(**{**package.__dict__, "fdp": {}})
    with pytest.raises(Mpeg4Error, match="feature points|FAPU"):
        fap_basis(pkg)
    with pytest.raises(Mpeg4Error, match="not expressible"):
        fap_basis(package, faps=[19])


def test_phantom_round_trip():
    import conformation.phantom.head as phantom
    from conformation.phantom.fdp import fdp_from_geometry, with_mpeg4

    pkg = with_mpeg4(phantom.phantom_package(0, texture_size=32, n_samples=40))
    fdp = pkg.fdp
    m = pkg.mean
    # anatomy: upper inner lip above the lower one, corners outside the midpoints, chin below
    assert m[fdp["2.2"], 1] > m[fdp["2.3"], 1] and m[fdp["8.1"], 1] > m[fdp["2.2"], 1]
    assert m[fdp["8.3"], 0] > m[fdp["8.5"], 0] > 0 > m[fdp["8.6"], 0] > m[fdp["8.4"], 0]
    assert m[fdp["9.15"], 1] > m[fdp["8.1"], 1] and m[fdp["2.1"], 1] < m[fdp["2.10"], 1] < m[fdp["8.2"], 1]
    # plausible adult sizes (mm): mouth width 35-70, mouth-nose separation 10-30
    assert 35 < pkg.fapu["MW"] * 1024 < 70 and 10 < pkg.fapu["MNS"] * 1024 < 30
    assert fdp_from_geometry(pkg.mean, pkg.landmarks) == {k: fdp[k] for k in fdp}
    b = fap_basis(pkg)
    # signs: jaw_open opens the jaw (FAP 3 > 0), lip_round pushes the lips forward (16, 17 > 0),
    # jaw_advance thrusts the jaw (14 > 0)
    row = {n: b.matrix[i] for i, n in enumerate(b.numbers)}
    k = {n: i for i, n in enumerate(PARAMETER_NAMES)}
    assert row[3][k["jaw_open"]] > 0 and row[14][k["jaw_advance"]] > 0
    assert row[16][k["lip_round"]] > 0 and row[17][k["lip_round"]] > 0
    rng = np.random.default_rng(0)
    values = np.clip(rng.normal(0, 1, (40, 6)), -3, 3)
    track = Track(np.arange(40) / 25.0, values, PARAMETER_NAMES)
    back = faps_to_track(track_to_faps(track, pkg, decimals=None), pkg, regularization=1e-8)
    # the five DOFs of jaw and lips come back; larynx moves no lip or chin point
    five = [k[n] for n in PARAMETER_NAMES if n != "larynx"]
    np.testing.assert_allclose(back.values[:, five], values[:, five], atol=0.05)
    assert len(FAP_GEOMETRY) == 26


# ------------------------------------------------ high-level FAPs, head rotation, the writer


def _stream(rows, **multi):
    """A stream from {fap: value} rows."""
    mask = np.zeros((len(rows), FAP_COUNT), bool)
    values = np.zeros((len(rows), FAP_COUNT))
    for i, row in enumerate(rows):
        for n, v in row.items():
            mask[i, n - 1], values[i, n - 1] = True, v
    return FapStream(fps=25, mask=mask, values=values, **multi)


def test_visemes_play_through_the_package_viseme_targets(package):
    from runtime.mpeg4.basis import viseme_alpha
    from runtime.lipsync.phonemes import viseme_table

    nan = [np.nan] * 4
    s = _stream([{1: 10}, {1: 1}, {}], viseme=[[10, 1, 21, 0], nan, nan])
    table = viseme_table(package)
    t = {k: np.array([table[k]["targets"].get(n, 0.0) for n in PARAMETER_NAMES]) for k in ("open", "bilabial")}
    got = viseme_alpha(s, package)
    np.testing.assert_allclose(got[0], t["open"] / 3 + 2 * t["bilabial"] / 3)   # blend 21 / 63
    np.testing.assert_allclose(got[1], t["bilabial"])                           # one value: select1
    np.testing.assert_array_equal(got[2], 0)
    # a package's own viseme frames replace the defaults
    own = ConformationPackage(**{**package.__dict__, "provenance": {"visemes": {"1": {"lip_open": -2.5}}}})
    assert viseme_alpha(s, own)[1].tolist() == [0, 0, -2.5, 0, 0, 0]
    with pytest.raises(Mpeg4Error, match="viseme 15"):
        viseme_alpha(_stream([{1: 15}]), package)


def test_expressions_scale_with_intensity_and_sum(package):
    from runtime.mpeg4.basis import EXPRESSION_FAPS, expression_alpha

    b = fap_basis(package)
    e = lambda *x: [list(x)]  # noqa: E731
    full = expression_alpha(_stream([{2: 1}], expression=e(1, 63, 0, 0, 0, 0)), b)[0]
    half = expression_alpha(_stream([{2: 1}], expression=e(1, 31.5, 0, 0, 0, 0)), b)[0]
    np.testing.assert_allclose(half, full / 2)
    anger = expression_alpha(_stream([{2: 3}]), b)[0]                    # one value: full intensity
    both = expression_alpha(_stream([{2: 1}], expression=e(1, 63, 3, 63, 0, 0)), b)[0]
    np.testing.assert_allclose(both, full + anger)
    # joy through F is the regularised least-squares fit of its profile's FAPs
    rows = [i for i, n in enumerate(b.numbers) if n in EXPRESSION_FAPS["joy"]]
    Fm = b.matrix[rows]
    profile = np.array([EXPRESSION_FAPS["joy"][b.numbers[i]] for i in rows])
    lam = 1e-2 * np.mean(np.sum(b.matrix ** 2, axis=0))
    np.testing.assert_allclose(full, np.linalg.solve(Fm.T @ Fm + lam * np.eye(6), Fm.T @ profile))
    assert np.count_nonzero(expression_alpha(_stream([{2: 0}]), b)) == 0  # expression 0: neutral


def test_low_level_faps_take_precedence_over_the_viseme(package):
    b = fap_basis(package)
    alpha = np.array([1.0, -0.5, 0.8, 0.2, 0.0, 0.0])
    row = {n: v for n, v in zip(b.numbers, alpha_to_faps(alpha, b))}
    got = faps_to_track(_stream([{1: 10, **row}, {1: 10}]), package, regularization=1e-9)
    np.testing.assert_allclose(got.values[0], alpha, atol=1e-5)       # the FAPs win where set
    assert got.values[1, 0] == pytest.approx(2.0)                      # the viseme 'open' alone


def test_head_rotation_faps_become_head_channels_in_degrees(package, tmp_path):
    s = _stream([{48: 17453.3, 49: -8726.6, 3: 100}, {3: 0}])
    track = faps_to_track(s, package)
    assert track.parameters == PARAMETER_NAMES + ("head_pitch", "head_yaw")
    np.testing.assert_allclose(track.column("head_pitch"), [10.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(track.column("head_yaw"), [-5.0, 0.0], atol=1e-4)
    # and back: integer AU (the random basis may ask for a negative thrust_jaw: clamped)
    from runtime.mpeg4.basis import FapClampWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FapClampWarning)
        back = track_to_faps(track, package, fps=25)
    assert back.column(48)[0] == 17453 and back.column(49)[0] == -8727 and not back.mask[:, 49].any()


def test_the_writer_writes_integers_and_clamps_the_unidirectional_faps(package):
    from runtime.mpeg4.basis import FapClampWarning

    t = np.arange(20) / 25.0
    values = np.zeros((20, 6))
    values[:, 0] = np.linspace(-2, 2, 20)         # jaw_open through closed and open
    track = Track(t, values, PARAMETER_NAMES)
    row3 = fap_basis(package).matrix[fap_basis(package).numbers.index(3)]
    with pytest.warns(FapClampWarning, match=r"clamped \d+ negative values of unidirectional FAPs") as record:
        s = track_to_faps(track, package)
    expected = int(np.sum(np.round(values @ row3) < 0) + np.sum(np.round(values @ fap_basis(package).matrix[
        fap_basis(package).numbers.index(14)]) < 0))
    assert f"clamped {expected} " in str(record[0].message)
    assert np.all(s.values == np.round(s.values)) and s.column(3).min() >= 0 and s.column(14).min() >= 0
    exact = track_to_faps(track, package, decimals=None)
    assert exact.column(3).min() < 0                   # the exact values stay as computed


def test_head_translation_has_no_fap_and_says_so(package):
    from runtime.mpeg4.basis import FapClampWarning

    track = Track([0.0, 0.04], [[0, 0, 0, 0, 0, 0, 3.0, 12.0]] * 2, PARAMETER_NAMES + ("head_roll", "head_x"))
    with pytest.warns(FapClampWarning, match="head_x: MPEG-4 FAPs have no head translation"):
        s = track_to_faps(track, package, decimals=None)
    assert s.column(50)[0] == pytest.approx(3.0 / np.degrees(1e-5)) and s.mask[:, 49].all()


def test_expressions_on_the_phantom_move_the_mouth_as_table_c3_says():
    import conformation.phantom.head as phantom
    from conformation.phantom.fdp import with_mpeg4
    from runtime.mpeg4.basis import EXPRESSIONS, expression_alpha

    pkg = with_mpeg4(phantom.phantom_package(0, texture_size=32, n_samples=40))
    b = fap_basis(pkg)
    k = {n: i for i, n in enumerate(PARAMETER_NAMES)}
    alpha = {name: expression_alpha(_stream([{2: number}]), b)[0] for number, name in EXPRESSIONS.items()}
    assert alpha["surprise"][k["jaw_open"]] > 0.5                                # the jaw opens
    assert alpha["joy"][k["lip_open"]] > 0.5 and alpha["joy"][k["lip_round"]] < -0.5  # open, corners back
    assert alpha["fear"][k["lip_round"]] < -0.5                                  # stretched
    assert alpha["anger"][k["lip_open"]] < 0                                     # lips pressed
    assert alpha["disgust"][k["lip_raise"]] > 0.5                                # upper lip raised
    assert all(abs(a[k["larynx"]]) < 0.2 for a in alpha.values())                # nothing to do with it
