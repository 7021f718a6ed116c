"""The registration entry point: a source mesh onto a target surface from landmarks (known answers)."""

import numpy as np
import pytest

from conformation.registration import RegistrationError, register


def _dome(n=15, size=60.0, height=0.01):
    """An n x n grid dome (mm) and its faces."""
    x, y = (a.ravel() for a in np.meshgrid(np.linspace(-size / 2, size / 2, n), np.linspace(-size / 2, size / 2, n)))
    v = np.stack([x, y, 80 - height * (x ** 2 + y ** 2)], axis=1)
    f = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            f += [[a, a + 1, a + n], [a + 1, a + n + 1, a + n]]
    return v, np.array(f)


def _similarity(scale=1000.0, angle=0.3, shift=(5.0, -3.0, 12.0)):
    c, s = np.cos(angle), np.sin(angle)
    m = np.eye(4)
    m[:3, :3] = scale * np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    m[:3, 3] = shift
    return m


MARKS = {"a": 0, "b": 14, "c": 112, "d": 210, "e": 224}


def test_a_similar_copy_is_registered_exactly_with_its_scale_and_correspondence():
    v, f = _dome()
    source = v / 1000.0                                  # "metres"
    sim = _similarity()
    target = source @ sim[:3, :3].T + sim[:3, 3]         # mm, rotated and shifted
    r = register((source, f), (target, f), (MARKS, MARKS))
    assert r.scale == pytest.approx(1000.0, rel=1e-9)
    np.testing.assert_allclose(r.similarity, sim, atol=1e-6)
    np.testing.assert_allclose(r.vertices, target, atol=1e-6)
    assert r.residual.max() < 1e-6 and max(r.landmark_errors.values()) < 1e-6
    # Anything on the target's vertices is read at the source's: a field of displacements too.
    field = np.stack([target[:, 0] * 0.01, np.zeros(len(target)), np.ones(len(target))], axis=1)
    np.testing.assert_allclose(r.on_target(target + field), target + field, atol=1e-6)
    np.testing.assert_allclose(r.on_target(np.stack([target, target + field]))[1] - r.vertices, field, atol=1e-6)


def test_the_matcher_follows_a_bent_target_that_the_similarity_cannot():
    v, f = _dome()
    bent = v.copy()
    bent[:, 2] += 6.0 * np.exp(-((v[:, 0] - 10) ** 2 + v[:, 1] ** 2) / 150.0)    # a 6 mm bump
    similar = register((v, f), (bent, f), (MARKS, MARKS))
    matched = register((v, f), (bent, f), (MARKS, MARKS), levels=2)
    assert similar.residual.mean() > 0.5
    assert matched.residual.mean() < 0.35 * similar.residual.mean()
    assert matched.match is not None and matched.summary()["surface_mm"]["mean"] == pytest.approx(
        matched.residual.mean())


def test_only_the_facing_part_is_matched_and_the_rest_follows_smoothly():
    v, f = _dome()
    far = v.copy()
    far[:, 2] -= 40.0                                     # a second sheet 40 mm behind (a back of the head)
    source_v, source_f = np.concatenate([v, far]), np.concatenate([f, f + len(v)])
    target = v + [0.0, 0.0, 1.5]                          # the face only, 1.5 mm in front
    r = register((source_v, source_f), (target, f), (MARKS, MARKS), levels=1, facing_mm=10.0)
    assert r.part[:len(v)].all() and not r.part[len(v):].any()
    assert np.abs(r.vertices[:len(v)] - target).max() < 0.3
    # The back sheet is not pulled onto the face: it moves with the front, about 1.5 mm.
    assert np.abs(r.vertices[len(v):, 2] - (far[:, 2] + 1.5)).max() < 1.0


def test_bad_landmarks_and_meshes_are_one_line_errors():
    v, f = _dome()
    with pytest.raises(RegistrationError, match=r"^head\.glb: source: landmark 'a': expected a vertex index in "
                                                r"\[0, 225\), found 999$"):
        register((v, f), (v, f), ({"a": 999}, MARKS), where="head.glb")
    with pytest.raises(RegistrationError, match=r"landmarks: expected at least 3 names both meshes have, found \['a'\]"):
        register((v, f), (v, f), ({"a": 0, "x": 1}, {"a": 0, "y": 1}))
    with pytest.raises(RegistrationError, match=r"source: faces: expected a mesh with triangles, found none"):
        register(v, (v, f), (MARKS, MARKS), levels=0)
    with pytest.raises(RegistrationError, match=r"dense correspondence needs a target with faces"):
        register((v, f), v, (MARKS, MARKS)).residual
