"""The mouth cavity stays behind the lips: seen from the side and at three-quarters, no part of
it shows in front of the lips' inner surface (an independent projection, not the builder's
own limit map)."""

import numpy as np
import pytest

from conformation.organs.cavity import front_limits
from runtime.organs import organ_vertices

VIEWS = {                         # direction toward the eye (the renderer's presets, and mirrored)
    "profile": (1.0, 0.0, 0.0),
    "profile_right": (-1.0, 0.0, 0.0),
    "three_quarter": (np.sqrt(0.5), 0.0, np.sqrt(0.5)),
    "three_quarter_right": (-np.sqrt(0.5), 0.0, np.sqrt(0.5)),
}


def view_frame(direction):
    """Rows: right, up, toward the eye (a rotation taking the eye's direction to +z)."""
    back = np.asarray(direction, dtype=np.float64)
    up = np.array([0.0, 1.0, 0.0])
    right = np.cross(up, back)
    return np.stack([right, up, back])


def unhidden(points, face, faces, direction):
    """Which points no face triangle hides from an eye far along ``direction`` (orthographic)."""
    r = view_frame(direction)
    p, v = points @ r.T, face @ r.T
    tri = v[faces]
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    out = np.ones(len(p), bool)
    for i, q in enumerate(p):
        near = np.flatnonzero((lo[:, 0] <= q[0]) & (hi[:, 0] >= q[0]) & (lo[:, 1] <= q[1]) & (hi[:, 1] >= q[1])
                              & (hi[:, 2] > q[2]))
        if not len(near):
            continue
        a, b, c = tri[near, 0], tri[near, 1], tri[near, 2]
        d = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
        d = np.where(np.abs(d) > 1e-12, d, np.nan)
        w0 = ((b[:, 1] - c[:, 1]) * (q[0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (q[1] - c[:, 1])) / d
        w1 = ((c[:, 1] - a[:, 1]) * (q[0] - c[:, 0]) + (a[:, 0] - c[:, 0]) * (q[1] - c[:, 1])) / d
        w2 = 1.0 - w0 - w1
        z = w0 * a[:, 2] + w1 * b[:, 2] + w2 * c[:, 2]
        out[i] = not np.any((w0 >= 0) & (w1 >= 0) & (w2 >= 0) & (z > q[2] + 1e-6))
    return out


def lips_inner_z(face, faces, stomion, width):
    """The frontmost inner surface of the lips on the midline at this pose (mm): on lines along
    z through the stomion's x, an inner surface (n_z < 0) behind skin (n_z > 0) within half a
    mouth width of the stomion."""
    xs = stomion[0] + np.array([-1.0, 0.0, 1.0])
    ys = stomion[1] + np.arange(-20.0, 20.5, 0.5)
    tri = face[faces]
    best = -np.inf
    for x in xs:
        for y in ys:
            a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
            d = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
            d = np.where(np.abs(d) > 1e-12, d, np.nan)
            w0 = ((b[:, 1] - c[:, 1]) * (x - c[:, 0]) + (c[:, 0] - b[:, 0]) * (y - c[:, 1])) / d
            w1 = ((c[:, 1] - a[:, 1]) * (x - c[:, 0]) + (a[:, 0] - c[:, 0]) * (y - c[:, 1])) / d
            w2 = 1.0 - w0 - w1
            hit = (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
            z = (w0 * a[:, 2] + w1 * b[:, 2] + w2 * c[:, 2])[hit]
            nz = ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))[hit]
            band = z > stomion[2] - 0.5 * width
            skin = z[band & (nz > 0)]
            inner = z[band & (nz < 0)]
            if len(skin) and len(inner[inner < skin.max()]):
                best = max(best, float(inner[inner < skin.max()].max()))
    return best


def cavity_points(package, alpha):
    """The cavity's vertices and its triangles' centroids at alpha (mm)."""
    organ = package.organ("mouth_cavity")
    v = organ_vertices(organ, alpha, package.parameter_names)
    return np.concatenate([v, v[organ.faces].mean(axis=1)])


def worst_protrusion(package, poses):
    """The largest distance (mm) any cavity point that the face leaves unhidden, in any of the
    views, stands in front of the lips' inner surface, over the poses; and where."""
    report = package.provenance["organs"]["placement"]
    stomion, width = np.asarray(report["stomion_mm"]), report["mouth_width_mm"]
    faces = np.asarray(package.faces)
    worst = (-np.inf, None)
    for alpha in poses:
        face = package.articulate(alpha).astype(np.float64)
        inner = lips_inner_z(face, faces, stomion, width)
        points = cavity_points(package, alpha)
        # Only the faces near the mouth can hide the cavity (the rest of the head is beside it).
        near = np.all(np.abs(face[faces] - stomion).max(axis=1) < 120.0, axis=1)
        for name, direction in VIEWS.items():
            seen = unhidden(points, face, faces[near], direction)
            if seen.any():
                value = float(points[seen, 2].max() - inner)
                if value > worst[0]:
                    worst = (value, (name, [float(a) for a in alpha]))
    return worst


def speech_poses(package, names_values):
    occlusion = np.asarray(package.provenance["organs"]["occlusion_alpha"])
    poses = [occlusion]
    for values in names_values:
        alpha = occlusion.copy()
        for name, value in values.items():
            alpha[package.parameter_names.index(name)] = value
        poses.append(alpha)
    return poses


@pytest.fixture(scope="module")
def phantom():
    from conformation.phantom.head import phantom_package

    return phantom_package(0, texture_size=16)


@pytest.fixture(scope="module")
def facecap_package():
    from pathlib import Path

    shared = Path(__file__).resolve().parents[2].parent / "shared" / "data"
    if not (shared / "facecap-session").is_dir():
        pytest.skip(f"shared data folder {shared} is absent (CI provides it)")
    from conformation.speaker.generic import load_generic
    from conformation.speaker.pipeline import build_session
    from conformation.speaker.sessions import load_session

    lee = shared / "leeperrysmith"
    session = load_session(shared / "facecap-session", generic=lee / "LeePerrySmith.glb",
                           landmarks=lee / "landmarks.json")
    generic = load_generic(session.generic_mesh, session.generic_landmarks)
    return build_session(session, generic).package


POSES = [{"jaw_open": 2.5}, {"jaw_open": 1.5, "lip_round": -2.0}, {"lip_round": 2.0}, {"jaw_open": 1.0, "lip_open": 2.0}]


def test_the_projection_sees_a_cavity_put_in_front_of_the_lips(phantom):
    import dataclasses

    from runtime.package import LinearMotion

    # The check can fail: the same cavity moved 12 mm forward shows in front of the lips.
    cavity = phantom.organ("mouth_cavity")
    moved = dataclasses.replace(cavity, vertices=cavity.vertices + np.float32([0.0, 0.0, 12.0]),
                                motion=LinearMotion(basis=cavity.motion.basis))
    forward = dataclasses.replace(phantom, organs=[o if o.name != "mouth_cavity" else moved for o in phantom.organs])
    assert worst_protrusion(forward, speech_poses(forward, POSES[:1]))[0] > 5.0


def test_the_phantoms_cavity_never_shows_in_front_of_its_lips(phantom):
    value, where = worst_protrusion(phantom, speech_poses(phantom, POSES))
    assert value <= 0.5, where


@pytest.mark.data
def test_a_built_speakers_cavity_never_shows_in_front_of_its_lips(facecap_package):
    # Poses within the session's range (its frames reach jaw_open +1.83, lip_open +2.4).
    poses = [{"jaw_open": 1.0}, {"jaw_open": 1.8}, {"jaw_open": 1.5, "lip_open": 1.5}, {"lip_round": 1.5}]
    value, where = worst_protrusion(facecap_package, speech_poses(facecap_package, poses))
    assert value <= 0.5, where


def test_front_limits_known_answers():
    """A lip (skin in front, its inner surface 8 mm behind), a gap, and a cheek (skin alone)."""
    def quad(x0, x1, y0, y1, z, facing):
        v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)
        f = np.array([[0, 1, 2], [0, 2, 3]]) if facing > 0 else np.array([[0, 2, 1], [0, 3, 2]])
        return v, f

    parts = [quad(-10, 10, 2, 10, 10.0, +1), quad(-10, 10, 2, 10, 2.0, -1),      # upper lip
             quad(-10, 10, -10, -2, 10.0, +1), quad(-10, 10, -10, -2, 4.0, -1),  # lower lip
             quad(10, 20, -10, 10, 6.0, +1)]                                     # a cheek
    vertices = np.concatenate([p[0] for p in parts])
    faces = np.concatenate([p[1] + 4 * k for k, p in enumerate(parts)])
    xs, ys = np.arange(-9.5, 19.6, 1.0), np.arange(-9.5, 9.6, 1.0)
    limits = front_limits(vertices, faces, xs, ys, z_min=-50.0)
    column = lambda x: limits.z[:, int(np.flatnonzero(xs == x)[0])]  # noqa: E731
    np.testing.assert_allclose(column(0.5)[ys > 2], 2.0)                # behind the upper lip's inner surface
    np.testing.assert_allclose(column(0.5)[ys < -2], 4.0)
    np.testing.assert_allclose(column(0.5)[np.abs(ys) < 2], 2.0)        # the gap: the deeper of the two
    np.testing.assert_allclose(column(15.5), 6.0)                        # the cheek's skin
