"""Phantom skulls (issue #8): meshes, known modes, whitened design, CT voxelisation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conformation import phantom_skull as ps
from conformation.ct import isosurface, read_volume, split_mandible
from conformation.matching_distance import ExactSurface


@pytest.fixture(scope="module")
def coarse():
    return ps.generic_bones(skull_vertices=900, mandible_vertices=450, voxel=3.0)


def closed_and_outward(v, f):
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    tri = v[f]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    return bool(np.all(counts == 2)), volume


def test_full_size_generic_meets_the_vertex_budget():
    g = ps.generic_bones()
    assert len(g.skull_vertices) >= 3000 and len(g.mandible_vertices) >= 1000
    for v, f in ((g.skull_vertices, g.skull_faces), (g.mandible_vertices, g.mandible_faces)):
        closed, volume = closed_and_outward(v, f)
        assert closed and volume > 0
    # The bones do not touch: every mandible vertex is > 5 mm outside the skull.
    d = ps.skull_sdf(tuple(g.mandible_vertices[:, k] for k in range(3)))
    assert d.min() > 5.0
    # Skull: about 140 mm wide, 165 tall (vault to maxilla), 190 deep.
    ext = g.skull_vertices.max(axis=0) - g.skull_vertices.min(axis=0)
    np.testing.assert_allclose(ext, [140, 165, 190], atol=15)


def test_training_design_is_whitened_and_roles_partial():
    subs = ps.make_subjects(n_train=12, n_test=2, seed=3)
    train = np.stack([np.r_[s.z, s.w] for s in subs if s.role == "train"])
    np.testing.assert_allclose(train.mean(axis=0), 0, atol=1e-12)
    np.testing.assert_allclose(np.cov(train.T), np.eye(6), atol=1e-12)
    assert [s.role for s in subs].count("test") == 2
    assert sum(s.fov_top is not None for s in subs) == 7
    for s in subs:
        np.testing.assert_allclose(s.pose[:3, :3] @ s.pose[:3, :3].T, np.eye(3), atol=1e-12)


def test_modes_are_linear_in_their_coefficients(coarse):
    v = coarse.skull_vertices
    a, b = np.array([1.0, -2, 0.5, 1]), np.array([-0.3, 1, 2, -1])
    np.testing.assert_allclose(ps.skull_displacement(v, a + b),
                               ps.skull_displacement(v, a) + ps.skull_displacement(v, b),
                               atol=1e-12)
    m = coarse.mandible_vertices
    np.testing.assert_allclose(
        ps.mandible_displacement(m, a, [1, 2]),
        ps.mandible_displacement(m, a, [0, 0]) + ps.mandible_displacement(m, 0 * a, [1, 2]),
        atol=1e-12)
    # Cranial length does not act on the mandible; the skull's breadth does.
    assert np.abs(ps.mandible_displacement(m, [1, 0, 0, 0], [0, 0])).max() == 0
    assert np.abs(ps.mandible_displacement(m, [0, 1, 0, 0], [0, 0])).max() > 2


def test_voxelised_ct_surfaces_lie_on_the_true_bones(coarse):
    s = ps.make_subjects(seed=1)[1]                     # a partial scan
    assert s.fov_top is not None
    vol = ps.voxelise(s, voxel=3.0, noise=40.0)
    surf = isosurface(vol)
    (sv, sf), (mv, mf) = split_mandible(surf.vertices, surf.faces)
    # Every CT vertex lies near the true (posed, warped) bone surface, within a voxel.
    gen = ps.generic_bones(skull_vertices=5000, mandible_vertices=2000, voxel=2.5)
    d_s = np.linalg.norm(sv - ExactSurface(ps.true_skull(gen, s), gen.skull_faces)
                         .query(sv).points, axis=1)
    d_m = np.linalg.norm(mv - ExactSurface(ps.true_mandible(gen, s), gen.mandible_faces)
                         .query(mv).points, axis=1)
    assert np.median(d_s) < 1.0 and np.median(d_m) < 1.0
    assert np.percentile(d_s, 99) < 3.0 and np.percentile(d_m, 99) < 3.0
    # The scan stops at its field of view.
    assert sv[:, 1].max() <= s.fov_top + 1e-6


def test_write_skull_set_files(tmp_path, capsys):
    from talkinghead.cmd_shapes import write_phantom_skulls

    assert write_phantom_skulls(tmp_path, seed=0, quiet=False, n_train=7, n_test=1, voxel=4.0,
                                skull_vertices=600, mandible_vertices=300, mesh_voxel=4.0) == 0
    assert "8 subjects (7 training, 1 held out; 4 partial scans)" in capsys.readouterr().out
    subs = ps.make_subjects(n_train=7, n_test=1, seed=0)
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert [t["name"] for t in truth["subjects"]] == [s.name for s in subs]
    vol = read_volume(tmp_path / "S02" / "ct.nrrd")
    assert vol.space == "LPS" and vol.spacing.tolist() == [4.0, 4.0, 4.0]
    assert (tmp_path / "generic" / "skull.ply").stat().st_size > 0
    assert not list(tmp_path.rglob(".*"))               # no temporary file left behind
