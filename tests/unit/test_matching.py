"""Known-answer tests for conformation.matching.matcher."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import trimesh

from conformation.matching.matcher import _rotation, match, similarity_from_pairs
from conformation.matching.distance import (DistanceField, ExactSurface, PointSet,
                                            closest_on_triangles)
from conformation.matching.lattice import Lattice


def blob(subdivisions=3):
    """An asymmetric closed surface (mm): ellipsoid 60 x 44 x 36 with a sine ripple."""
    ico = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = ico.vertices * [30.0, 22.0, 18.0]
    v[:, 0] += 5.0 * np.sin(v[:, 1] / 8.0)
    return v, np.asarray(ico.faces, dtype=np.int64)


def warp(p):
    """Known smooth warp, amplitude up to 2 mm, wavelength ~60-90 mm."""
    return p + np.stack([2.0 * np.sin(p[:, 1] / 15.0), 1.5 * np.cos(p[:, 0] / 12.0),
                         1.0 * np.sin(p[:, 2] / 10.0)], axis=1)


# ----------------------------------------------------------------------- closest points


def test_exact_surface_matches_brute_force():
    v, f = blob(2)
    rng = np.random.default_rng(0)
    q = rng.uniform(-40, 40, size=(300, 3))
    c = ExactSurface(v, f).query(q)
    # Brute force: every query against every triangle.
    tri = v[f]
    n, m = len(q), len(f)
    bary = closest_on_triangles(np.repeat(tri[None, :, 0], n, 0).reshape(-1, 3),
                                np.repeat(tri[None, :, 1], n, 0).reshape(-1, 3),
                                np.repeat(tri[None, :, 2], n, 0).reshape(-1, 3),
                                np.repeat(q, m, axis=0))
    cp = np.einsum("ij,ijk->ik", bary, np.tile(tri, (n, 1, 1)))
    best = np.linalg.norm(cp - np.repeat(q, m, axis=0), axis=1).reshape(n, m).min(axis=1)
    np.testing.assert_allclose(np.linalg.norm(c.points - q, axis=1), best, atol=1e-9)


def test_closest_on_triangle_regions():
    a, b, c = np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    p = np.array([[0.2, 0.2, 5.0], [-1, -1, 0], [2, -0.5, 0], [0.5, -1, 0], [1, 1, 0]])
    bary = closest_on_triangles(*(np.tile(x, (5, 1)) for x in (a, b, c)), p)
    want = np.array([[0.2, 0.2, 0.0], [0, 0, 0], [1, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0]])
    np.testing.assert_allclose(bary @ np.stack([a, b, c]), want, atol=1e-12)


def test_distance_field_close_to_exact_near_surface():
    v, f = blob(3)
    exact = ExactSurface(v, f)
    q = v * 1.02
    field = DistanceField(exact, cells=24)
    err = np.abs(field.query(q).residuals(q) - exact.query(q).residuals(q))
    # Interpolation error is a small fraction of a cell (cell = 3.6 mm here).
    assert np.median(err) < 0.05 * field.h
    assert err.max() < 0.5 * field.h


def test_point_set_normals_on_sphere():
    pts = trimesh.creation.icosphere(subdivisions=3).vertices * 10.0
    c = PointSet(pts).query(pts * 1.1)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", c.normals, pts / 10.0)), 1.0,
                               atol=0.01)


# ----------------------------------------------------------------------- lattice


def test_lattice_reproduces_linear_field_and_is_continuous():
    lat = Lattice.cover(np.zeros(3), np.array([10.0, 8.0, 6.0]), 5)
    lat.activate_cells_of(np.array([[1.0, 1.0, 1.0], [9.0, 7.0, 5.0], [5.0, 4.0, 3.0]]))
    nodes = np.stack(np.unravel_index(lat.active, tuple(lat.shape)), 1) * lat.h + lat.origin
    a = np.array([[0.1, -0.2, 0.05], [0.0, 0.3, 0.1], [-0.1, 0.0, 0.2]])
    lat.displacement = nodes @ a.T
    # Inside a cell whose 8 nodes are all active, trilinear interpolation is exact for a
    # linear field.
    p = np.array([[1.3, 1.1, 0.7], [5.3, 4.5, 3.1]])
    np.testing.assert_allclose(lat.displace(p), p @ a.T, atol=1e-12)
    # Across the face between an active and an inactive cell the field does not jump.
    x = 2 * lat.h
    left = lat.displace(np.array([[x - 1e-9, 1.0, 1.0]]))
    right = lat.displace(np.array([[x + 1e-9, 1.0, 1.0]]))
    np.testing.assert_allclose(left, right, atol=1e-8)


# ----------------------------------------------------------------------- matching


def test_rigid_transform_recovered_to_numerical_precision():
    v, f = blob(3)
    r = _rotation(np.array([0.2, -0.1, 0.15]))
    t = np.array([3.0, -2.0, 4.0])
    res = match((v, f), (v @ r.T + t, f), levels=0)
    np.testing.assert_allclose(res.transform.matrix[:3, :3], r, atol=1e-9)
    np.testing.assert_allclose(res.transform.matrix[:3, 3], t, atol=1e-8)
    assert res.report.source_to_target_max < 1e-8


def test_similarity_from_pairs_known_answer():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(10, 3))
    r = _rotation(np.array([0.5, 0.2, -0.3]))
    m = similarity_from_pairs(p, 2.5 * p @ r.T + [1, 2, 3])
    np.testing.assert_allclose(m[:3, :3], 2.5 * r, atol=1e-12)
    np.testing.assert_allclose(m[:3, 3], [1, 2, 3], atol=1e-12)


@pytest.fixture(scope="module")
def smooth_case():
    """Source blob (642 vertices), target = warp of a finer blob (2562 vertices), landmarks =
    30 source vertices paired with their warped positions; each match run once."""
    v, f = blob(3)
    tv, tf = blob(4)
    tv = warp(tv)
    rng = np.random.default_rng(2)
    idx = rng.choice(len(v), 30, replace=False)
    lm_src = {str(i): int(i) for i in idx}
    lm_tgt = {str(i): warp(v[[i]])[0] for i in idx}
    plain = match((v, f), (tv, tf), levels=2, iterations=10)
    marked = match((v, f), (tv, tf), source_landmarks=lm_src, target_landmarks=lm_tgt,
                   levels=2, iterations=10)
    return v, f, tv, tf, plain, marked


def test_smooth_deformation_recovered(smooth_case):
    v, f, tv, tf, _, marked = smooth_case
    err = np.linalg.norm(marked.vertices - warp(v), axis=1)
    # Stated tolerance: with 30 landmark pairs and two lattice levels the true correspondence
    # of a 2 mm warp on a 60 mm blob is recovered to 0.2 mm mean, 1 mm max (measured 0.155 and
    # 0.60), and the surface to 0.02 mm mean (measured 0.019; with the default three levels
    # 0.143, 0.58 and 0.009).
    print(f"smooth warp: correspondence error mean {err.mean():.3f} max {err.max():.3f} mm")
    assert err.mean() < 0.2
    assert err.max() < 1.0
    assert marked.report.source_to_target_mean < 0.02


def test_landmarks_improve_correspondence(smooth_case):
    v, _, _, _, plain, marked = smooth_case
    e_plain = np.linalg.norm(plain.vertices - warp(v), axis=1).mean()
    e_marked = np.linalg.norm(marked.vertices - warp(v), axis=1).mean()
    print(f"correspondence error without landmarks {e_plain:.3f} mm, with {e_marked:.3f} mm")
    assert e_marked < 0.5 * e_plain
    assert max(marked.report.landmark_errors.values()) < 0.5


def test_inverse_of_forward_is_identity(smooth_case):
    v, _, _, _, _, marked = smooth_case
    x = np.concatenate([v, 0.5 * v])        # vertices and inner helper points
    back = marked.transform.inverse(marked.transform(x))
    np.testing.assert_allclose(back, x, atol=1e-7)
    np.testing.assert_allclose(marked.transform(v), marked.vertices, atol=1e-12)


def test_cone_to_sphere_symmetric_cuts_target_to_source_max():
    """The method's cone-to-sphere case (its Table 1): a sphere matched onto a cone; the apex
    and rim are far from every source point's closest point, which only the symmetric term
    pulls in."""
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=20.0)
    cone = trimesh.creation.cone(radius=20.0, height=40.0, sections=32)
    cone = trimesh.remesh.subdivide_to_size(cone.vertices, cone.faces, max_edge=6.0)
    cone_v = cone[0] - [0.0, 0.0, 13.0]      # centroid of the solid cone near the origin
    kwargs = dict(levels=2, iterations=8)
    std = match(sphere, (cone_v, cone[1]), **kwargs).report
    sym = match(sphere, (cone_v, cone[1]), symmetric=True, **kwargs).report
    print("\ncone to sphere        s->t mean  s->t max  t->s mean  t->s max")
    for name, r in (("standard", std), ("symmetric", sym)):
        print(f"{name:20s} {r.source_to_target_mean:9.3f} {r.source_to_target_max:9.3f} "
              f"{r.target_to_source_mean:10.3f} {r.target_to_source_max:9.3f}")
    assert sym.target_to_source_max < 0.5 * std.target_to_source_max
    assert sym.source_to_target_mean < 1.0


def test_bad_input_is_named():
    v, f = blob(1)
    with pytest.raises(ValueError, match="target: vertices contain NaN"):
        match((v, f), np.full((5, 3), np.nan))
    with pytest.raises(ValueError, match=r"source_landmarks\['a'\]: vertex index 9999"):
        match((v, f), (v, f), source_landmarks={"a": 9999}, target_landmarks={"a": 0})
    with pytest.raises(ValueError, match="linear: expected"):
        match((v, f), (v, f), linear="projective")
    with pytest.raises(ValueError, match=r"source: face index out of range"):
        match((v, f + 1000), (v, f))


# ----------------------------------------------------------------------- files and CLI


def test_load_landmarks_formats_and_errors(tmp_path):
    from conformation.meshio import load_landmarks

    a = tmp_path / "a.json"
    a.write_text(json.dumps({"landmarks": {"nasion": 3, "tip": 7}}))
    assert load_landmarks(a) == {"nasion": 3, "tip": 7}
    b = tmp_path / "b.json"
    b.write_text(json.dumps({"nasion": [1, 2, 3.5]}))
    np.testing.assert_array_equal(load_landmarks(b)["nasion"], [1, 2, 3.5])
    c = tmp_path / "c.json"
    c.write_text(json.dumps({"nasion": [1, 2]}))
    with pytest.raises(ValueError, match=r"c.json: landmark 'nasion': expected"):
        load_landmarks(c)


def test_cli_writes_mesh_report_and_pictures(tmp_path):
    from conformation.meshio import load_geometry
    from talkinghead import cmd_match

    v, f = blob(2)
    tv, tf = blob(3)
    trimesh.Trimesh(v, f, process=False).export(tmp_path / "src.ply")
    trimesh.Trimesh(warp(tv), tf, process=False).export(tmp_path / "tgt.obj")
    (tmp_path / "s.json").write_text(json.dumps({"landmarks": {"a": 0, "b": 5, "c": 11}}))
    (tmp_path / "t.json").write_text(json.dumps(
        {k: warp(v[[i]])[0].tolist() for k, i in (("a", 0), ("b", 5), ("c", 11))}))
    parser = argparse.ArgumentParser()
    cmd_match.register_match(parser.add_subparsers(dest="command"), argparse.RawDescriptionHelpFormatter)
    out = tmp_path / "out.ply"
    args = parser.parse_args(["match", str(tmp_path / "src.ply"), str(tmp_path / "tgt.obj"),
                              "--landmarks", str(tmp_path / "s.json"), str(tmp_path / "t.json"),
                              "--symmetric", "--levels", "2", "-o", str(out),
                              "--report", str(tmp_path / "r.json"),
                              "--histogram", str(tmp_path / "h.png"),
                              "--distance-map", str(tmp_path / "d.png")])
    assert args.run(args) == 0
    mv, mf = load_geometry(out)
    np.testing.assert_array_equal(mf, f)
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["source_to_target"]["mean_mm"] < 0.3
    assert set(report["landmarks"]["errors"]) == {"a", "b", "c"}
    assert [s["name"] for s in report["stages"]] == ["rigid", "lattice0", "lattice1"]
    for png in ("h.png", "d.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The distance map shows the matched mesh in the bands' colours (mostly red: < 1 mm).
    import matplotlib.image as mpimg

    img = mpimg.imread(tmp_path / "d.png")[..., :3]
    reddish = (img[..., 0] > 0.3) & (img[..., 1] < 0.5 * img[..., 0]) & (img[..., 2] < 0.3)
    assert reddish.mean() > 0.2


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    from talkinghead import cmd_match

    parser = argparse.ArgumentParser()
    cmd_match.register_match(parser.add_subparsers(dest="command"), argparse.RawDescriptionHelpFormatter)
    out = tmp_path / "out.ply"
    args = parser.parse_args(["match", str(tmp_path / "missing.ply"), str(tmp_path / "t.ply"),
                              "-o", str(out), "--report", str(tmp_path / "r.json")])
    assert args.run(args) == 2
    assert "missing.ply: no such file" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "r.json").exists()


# ----------------------------------------------------------------------- sparse, open, noisy


def _grid(x0, x1, y0, y1, z, n, *, down=False):
    """A flat n x n triangulated patch at height z, facing +z (or -z with ``down``)."""
    from scipy.spatial import Delaunay

    x, y = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    v = np.stack([x.ravel(), y.ravel(), np.full(n * n, float(z))], axis=1)
    f = Delaunay(v[:, :2]).simplices
    tri = v[f]
    up = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2] > 0
    f = np.where(up[:, None], f, f[:, ::-1])
    return v, (f[:, ::-1] if down else f).astype(np.int64)


def test_roughness_is_about_the_vertex_noise():
    from conformation.matching.geometry import roughness

    v, f = _grid(0, 29, 0, 29, 0.0, 30)
    noisy = v.copy()
    noisy[:, 2] += np.random.default_rng(0).normal(size=len(v)) * 0.2
    # |n - mean of ~6 neighbours' n| for n ~ N(0, 0.2): median 0.674 * 0.2 * sqrt(7/6) = 0.15
    # (measured 0.13 on this Delaunay grid); zero on the flat patch.
    assert 0.5 * 0.2 < roughness(noisy, f) < 0.85 * 0.2
    assert roughness(v, f) < 1e-12


def test_smoothed_normals_follow_the_surface_under_noise():
    from conformation.matching.distance import face_normals
    from conformation.matching.geometry import smoothed_vertex_normals

    ico = trimesh.creation.icosphere(subdivisions=4, radius=20.0)
    v = ico.vertices * (1 + 0.01 * np.random.default_rng(1).normal(size=(len(ico.vertices), 1)))
    f = np.asarray(ico.faces, np.int64)
    true = v / np.linalg.norm(v, axis=1, keepdims=True)
    smooth = smoothed_vertex_normals(v, f, 3)
    faces = face_normals(v, f)
    centre = v[f].mean(axis=1)
    err_smooth = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", smooth, true), -1, 1)))
    err_face = np.degrees(np.arccos(np.clip(np.einsum(
        "ij,ij->i", faces, centre / np.linalg.norm(centre, axis=1, keepdims=True)), -1, 1)))
    print(f"normal error: face {err_face.mean():.1f} deg, smoothed {err_smooth.mean():.1f} deg")
    assert err_smooth.mean() < 0.3 * err_face.mean()


def test_has_border():
    from conformation.matching.geometry import has_border

    ico = trimesh.creation.icosphere(subdivisions=2)
    assert not has_border(np.asarray(ico.faces))
    assert has_border(np.asarray(ico.faces)[1:])


def test_pcg_solves_the_damped_system():
    import scipy.sparse as sp

    from conformation.matching.solver import _pcg

    rng = np.random.default_rng(3)
    j = sp.random(3000, 900, density=0.01, random_state=4, format="csr") + \
        sp.identity(3000, format="csr")[:, :900]
    a = (j.T @ j).tocsr()
    b = rng.normal(size=900)
    d = a.diagonal()
    x = _pcg(a + sp.diags(1e-3 * d), b, 1.0 / ((1 + 1e-3) * d), rtol=1e-10)
    direct = sp.linalg.spsolve((a + sp.diags(1e-3 * d)).tocsc(), b)
    np.testing.assert_allclose(x, direct, rtol=1e-6, atol=1e-9)


def test_incompatible_normals_are_left_out():
    """A patch facing +z above two sheets: the lower one faces it (+z), the nearer one over a
    third of it faces away (-z, the inside of a wall). Points whose closest point is on the
    wrong sheet take no part; the others do."""
    from conformation.matching.terms import Problem

    sv, sf = _grid(1, 9, 1, 9, 0.0, 15)
    av, af = _grid(-2, 12, -2, 12, -1.0, 30)
    bv, bf = _grid(-2, 3.5, -2, 12, 0.3, 16, down=True)
    tv, tf = np.concatenate([av, bv]), np.concatenate([af, bf + len(av)])
    prob = Problem(sv, sf, tv, tf, np.zeros((0, 3)), np.zeros((0, 3)), symmetric=False,
                   distance="exact", border_cos=0.8, normal_cos=0.5, symmetric_points=100)
    c = prob.target.query(sv)
    usable = prob.usable(c, sv)
    on_wrong = c.points[:, 2] > 0
    assert on_wrong.sum() > 50 and usable.sum() > 50
    assert not (usable & on_wrong).any()
    assert (usable | on_wrong).all()


def test_target_wound_the_other_way_matches_as_well():
    """The normal test takes the surfaces' relative orientation from the data, so a target
    whose triangles face inward is not rejected wholesale."""
    v, f = blob(3)
    tv, tf = blob(4)
    tv = warp(tv)
    a = match((v, f), (tv, tf), levels=2)
    b = match((v, f), (tv, tf[:, ::-1]), levels=2)
    ea = np.linalg.norm(a.vertices - warp(v), axis=1).mean()
    eb = np.linalg.norm(b.vertices - warp(v), axis=1).mean()
    print(f"outward {ea:.3f} mm, inward {eb:.3f} mm, "
          f"apart {np.abs(a.vertices - b.vertices).max():.3f} mm")
    # Rounding differs with the normals' signs and LM's stopping decisions follow it: the two
    # fits agree to a tenth of the warp (measured 0.085 mm), equally good.
    assert b.report.source_used.all()
    assert abs(ea - eb) < 0.1 * ea
    np.testing.assert_allclose(a.vertices, b.vertices, atol=0.2)


def test_normal_only_level_moves_nodes_along_the_normal():
    """A flat patch 0.3 above a flat target: one normal-only level takes every point onto it,
    every node moving along z only."""
    from conformation.matching.stages import lattice_box, lattice_stage
    from conformation.matching.terms import Problem

    sv, sf = _grid(0, 10, 0, 10, 0.3, 11)
    tv, tf = _grid(-3, 13, -3, 13, 0.0, 33)
    prob = Problem(sv, sf, tv, tf, np.zeros((0, 3)), np.zeros((0, 3)), symmetric=False,
                   distance="exact", border_cos=0.8, normal_cos=0.5, symmetric_points=100)
    report, lat = lattice_stage(prob, 0, lattice_box(sv, 4), 1e-3, sv, 20, normal_only=True)
    assert report.name == "lattice0n" and report.unknowns == len(lat.active)
    np.testing.assert_allclose(lat.displacement[:, :2], 0.0, atol=1e-12)
    moved = sv + lat.displace(sv)
    np.testing.assert_allclose(moved[:, 2], 0.0, atol=1e-3)


def _bumpy_sphere(noise=0.0):
    """Dense sphere (r 20 mm) with a 0.6 mm ripple of ~12 mm wavelength, optionally with
    vertex noise along the normals (mm)."""
    ico = trimesh.creation.icosphere(subdivisions=5, radius=20.0)
    p = ico.vertices
    v = p / 20.0 * (20.0 + 0.6 * np.sin(0.5 * p[:, 0]) * np.sin(0.5 * p[:, 1]))[:, None]
    if noise:
        n = trimesh.Trimesh(v, ico.faces, process=False).vertex_normals
        v = v + np.random.default_rng(5).normal(size=(len(v), 1)) * noise * n
    return v, np.asarray(ico.faces, np.int64)


def test_normal_levels_follow_a_sparse_source_onto_detail_but_not_onto_noise():
    src = trimesh.creation.icosphere(subdivisions=2, radius=20.0)       # 162 vertices
    clean = match(src, _bumpy_sphere(), cells=2)
    without = match(src, _bumpy_sphere(), cells=2, normal_levels=0)
    names = [s.name for s in clean.report.stages]
    # Stated: the normal-only level halves the distance to the ripple (measured 0.132 ->
    # 0.064 mm); on a scan whose noise (0.3 mm) exceeds what is left, none is added.
    assert names[-1].endswith("n") and not any(n.endswith("n") for n in names[:-1])
    assert clean.report.source_to_target_mean < 0.7 * without.report.source_to_target_mean
    noisy = match(src, _bumpy_sphere(noise=0.3), cells=2)
    assert not any(s.name.endswith("n") for s in noisy.report.stages)


def test_sparse_source_recovers_a_smooth_warp():
    """162-vertex sphere onto a warped 10k-vertex sphere with 12 landmark pairs: the
    correspondence error stays a fraction of the warp (2 mm)."""
    src = trimesh.creation.icosphere(subdivisions=2, radius=20.0)
    tgt = trimesh.creation.icosphere(subdivisions=5, radius=20.0)
    idx = np.random.default_rng(0).choice(len(src.vertices), 12, replace=False)
    res = match(src, (warp(tgt.vertices), tgt.faces),
                source_landmarks={str(i): int(i) for i in idx},
                target_landmarks={str(i): warp(src.vertices[[i]])[0] for i in idx})
    err = np.linalg.norm(res.vertices - warp(src.vertices), axis=1)
    print(f"sparse sphere: correspondence error mean {err.mean():.3f} max {err.max():.3f} mm")
    # Stated: 0.5 mm mean, 1.5 mm max (measured 0.32 and 0.84).
    assert err.mean() < 0.5 and err.max() < 1.5


def test_lattice_landmark_weight_falls_with_few_points_per_pair():
    from conformation.matching.matcher import lattice_landmark_weight

    assert lattice_landmark_weight(3.0, 9279, 30) == 3.0
    assert lattice_landmark_weight(3.0, 480, 20) == pytest.approx(3.0 * 24 / 200)
    assert lattice_landmark_weight(3.0, 480, 0) == 3.0


def test_report_target_side_on_first_access(smooth_case):
    v, f, tv, tf, _, marked = smooth_case
    rep = marked.report
    direct = ExactSurface(marked.vertices, f).query(tv)
    np.testing.assert_allclose(rep.target_distances,
                               np.linalg.norm(tv - direct.points, axis=1), atol=1e-12)
    assert rep.target_used.all()                        # a closed source has no border
    assert rep.to_dict()["target_to_source"]["points"] == len(tv)


def test_matching_errors_are_input_errors():
    from conformation.matching.matcher import MatchingError
    from runtime.errors import InputError

    v, f = blob(1)
    assert issubclass(MatchingError, InputError)
    with pytest.raises(MatchingError, match="levels: expected an integer >= 0, found -1"):
        match((v, f), (v, f), levels=-1)
    with pytest.raises(MatchingError, match="normal_levels: expected 'auto'"):
        match((v, f), (v, f), normal_levels="many")
    with pytest.raises(MatchingError, match="normal_cos: expected a value in"):
        match((v, f), (v, f), normal_cos=2.0)
