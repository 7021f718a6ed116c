"""The phantom speaker: geometry, atlas, ground-truth motion, linear fit, textures, package."""

from __future__ import annotations

import numpy as np
import pytest

from conformation.phantom.head import KEY_WEIGHTS, fit_linear_model, make_phantom, phantom_package
from conformation.phantom.motion import AMPLITUDES
from conformation.phantom.sdf import NOMINAL_ANATOMY
from conformation.phantom.uv import BODY_V0, cut_mesh

P = 6
NAMES = ("jaw_open", "lip_round", "lip_open", "lip_raise", "jaw_advance", "larynx")


@pytest.fixture(scope="module")
def phantom():
    return make_phantom(0, texture_size=128)


def unit(name, value=1.0):
    alpha = np.zeros(P)
    alpha[NAMES.index(name)] = value
    return alpha


def welded_edges(vertices, faces):
    """Faces with seam copies merged by position, and their directed edges."""
    _, weld = np.unique(np.round(vertices, 6), axis=0, return_inverse=True)
    f = weld.ravel()[faces]
    return f, np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])


# ----------------------------------------------------------------------------- geometry


def test_mesh_size_dtypes_and_finite(phantom):
    v, f = phantom.neutral, phantom.faces
    assert v.shape[0] >= 5000 and v.shape[1] == 3 and v.dtype == np.float64
    assert f.dtype == np.int32 and f.min() >= 0 and f.max() < len(v)
    assert np.all(np.isfinite(v))
    assert phantom.uv.shape == (len(v), 2)


def test_head_has_realistic_size_and_faces_plus_z(phantom):
    v, lm = phantom.neutral, phantom.landmarks
    width = np.ptp(v[v[:, 1] > 0, 0])          # above the ears' lower half: the cranium and ears
    assert 140.0 < width < 185.0
    chin_to_crown = v[lm["vertex"], 1] - v[lm["menton"], 1]
    assert 210.0 < chin_to_crown < 250.0
    # The nose is the most anterior point of the head, on the midline.
    assert lm["pronasale"] == int(np.argmax(np.where(phantom.interior, -np.inf, v[:, 2])))
    assert abs(v[lm["pronasale"], 0]) < 2.5
    # Left landmarks have x > 0 (x toward the subject's left).
    assert v[lm["cheilion_l"], 0] > 10 > -10 > v[lm["cheilion_r"], 0]
    assert v[lm["exocanthion_l"], 0] > 30 > -30 > v[lm["exocanthion_r"], 0]


def test_surface_is_closed_oriented_and_genus_zero(phantom):
    f, directed = welded_edges(phantom.neutral, phantom.faces)
    n_vertices = len(np.unique(f))
    # Every directed edge exactly once (consistent orientation), and its reverse exists.
    keys = directed[:, 0].astype(np.int64) * (n_vertices + 1) + directed[:, 1]
    assert len(np.unique(keys)) == len(keys)
    rev = directed[:, 1].astype(np.int64) * (n_vertices + 1) + directed[:, 0]
    assert np.isin(rev, keys).all()
    n_edges = len(keys) // 2
    assert n_vertices - n_edges + len(f) == 2        # a sphere: the mouth is a pocket
    # Outward: positive enclosed volume, about a head and neck (3 to 6 litres).
    tri = phantom.neutral[phantom.faces]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    assert 3.0e6 < volume < 6.0e6


def test_uv_in_unit_square_without_wrapping_triangles(phantom):
    uv = phantom.uv
    assert np.all((uv >= 0.0) & (uv <= 1.0))
    # Seams are cut: no triangle spans half the atlas in u, except the few at the two poles
    # of the cylindrical projection (crown, bottom of the neck), where u is degenerate.
    wide = np.ptp(uv[phantom.faces, 0], axis=1) >= 0.4
    radius = np.linalg.norm(phantom.neutral[phantom.faces[wide]][..., [0, 2]], axis=-1).min(axis=1)
    assert wide.sum() < 30 and np.all(radius < 10.0)
    # The mouth interior has its own strip below the body chart; the skin is above it.
    assert np.all(uv[phantom.interior, 1] < BODY_V0)
    assert np.all(uv[~phantom.interior, 1] >= BODY_V0 - 1e-12)
    assert 50 < phantom.interior.sum() < 0.2 * len(uv)
    # The face centre is at u = 0.5.
    assert abs(uv[phantom.landmarks["pronasale"], 0] - 0.5) < 0.01


def test_cut_mesh_splits_a_triangle_on_the_seam():
    v = np.array([[-1.0, 0, 0], [1.0, 0, 0], [1.0, 1, 0]])
    cut = cut_mesh(v, np.array([[0, 1, 2]]), v[:, 0], np.array([True]))
    # Known answer: crossings at x = 0 on edges 0-1 (y = 0) and 0-2 (y = 0.5), two copies each.
    assert len(cut.faces) == 3 and len(cut.vertices) == 7
    new = cut.vertices[3:]
    assert np.allclose(new[:, 0], 0.0)
    assert sorted(np.round(new[:, 1], 12)) == [0.0, 0.0, 0.5, 0.5]
    # No triangle mixes sides, and the total area is unchanged.
    assert np.all(cut.side[cut.faces].all(axis=1) | ~cut.side[cut.faces].any(axis=1))
    t = cut.vertices[cut.faces]
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()
    assert area == pytest.approx(1.0)


# ----------------------------------------------------------------------------- motion


def test_neutral_and_still_regions(phantom):
    n, lm = phantom.neutral, phantom.landmarks
    assert np.array_equal(phantom.shape(np.zeros(P)), n)
    for name in NAMES:
        for value in (-3.0, 3.0):
            moved = phantom.shape(unit(name, value))
            for still in ("glabella", "nasion", "vertex", "exocanthion_l", "exocanthion_r"):
                assert np.abs(moved[lm[still]] - n[lm[still]]).max() < 1e-9, (name, still)


def test_each_articulation_moves_the_right_way(phantom):
    n, lm = phantom.neutral, phantom.landmarks

    def delta(name, landmark):
        return phantom.shape(unit(name))[lm[landmark]] - n[lm[landmark]]

    assert delta("jaw_open", "pogonion")[1] < -3.0          # chin down
    assert delta("jaw_open", "labrale_inferius")[1] < -2.0
    assert abs(delta("jaw_open", "labrale_superius")[1]) < 0.05
    assert delta("jaw_advance", "pogonion")[2] > 1.0        # forward
    for lip in ("labrale_superius", "labrale_inferius"):
        assert delta("lip_round", lip)[2] > 1.0             # protrusion
        assert delta("lip_round", lip)[2] > 0 > phantom.shape(unit("lip_round", -1))[lm[lip], 2] - n[lm[lip], 2]
    width = lambda s: s[lm["cheilion_l"], 0] - s[lm["cheilion_r"], 0]
    assert width(phantom.shape(unit("lip_round"))) < width(n) - 1.0      # narrower
    assert width(phantom.shape(unit("lip_round", -1))) > width(n) + 1.0  # spread
    gap = lambda s: s[lm["labrale_superius"], 1] - s[lm["labrale_inferius"], 1]
    assert gap(phantom.shape(unit("lip_open"))) > gap(n) + 1.0
    assert gap(phantom.shape(unit("jaw_open"))) > gap(n) + 2.0
    assert delta("lip_raise", "labrale_superius")[1] > 0.8
    assert abs(delta("lip_raise", "labrale_inferius")[1]) < 0.1
    assert delta("larynx", "laryngeal_prominence")[1] > 2.0
    assert np.abs(delta("larynx", "pogonion")).max() < 1e-9


def test_jaw_is_a_rotation_about_the_condyle_axis(phantom):
    n, lm = phantom.neutral, phantom.landmarks
    axis = np.array([phantom.anatomy["condyle_y"], phantom.anatomy["condyle_z"]])
    chin = lm["pogonion"]
    for a in (1.0, 2.5, -2.0):
        moved = phantom.shape(unit("jaw_open", a))[chin]
        before, after = n[chin, 1:] - axis, moved[1:] - axis
        assert moved[0] == pytest.approx(n[chin, 0], abs=1e-12)
        assert np.linalg.norm(after) == pytest.approx(np.linalg.norm(before), abs=1e-9)
        # Known angle: AMPLITUDES degrees per SD, chin turning down (clockwise seen from +x).
        turn = np.arctan2(before[0], before[1]) - np.arctan2(after[0], after[1])
        assert turn == pytest.approx(np.deg2rad(AMPLITUDES["jaw_open_deg"] * a), abs=1e-9)
    # Nonlinear in alpha: doubling alpha does not double the displacement.
    d1 = phantom.shape(unit("jaw_open", 1.5))[chin] - n[chin]
    d2 = phantom.shape(unit("jaw_open", 3.0))[chin] - n[chin]
    assert np.linalg.norm(d2 - 2.0 * d1) > 0.2
    # ...while the purely translational motions are exactly linear.
    for name in ("lip_round", "lip_open", "lip_raise", "jaw_advance", "larynx"):
        e1 = phantom.shape(unit(name, 1.5)) - n
        e2 = phantom.shape(unit(name, 3.0)) - n
        assert np.abs(e2 - 2.0 * e1).max() < 1e-9, name


def test_motion_is_smooth_no_tearing(phantom):
    """Strong combined motion stretches skin edges by a bounded factor; nothing jumps.

    Closing beyond neutral is tested only to a bilabial closure (jaw -0.5, lips -1.5 SD): the
    neutral slit is ~3 mm, and stronger closing pushes the lower lip into the upper one.
    """
    f = phantom.faces
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    rest = np.linalg.norm(np.diff(phantom.neutral[edges], axis=1)[:, 0], axis=1)
    skin = ~phantom.interior[edges].any(axis=1) & (rest > 1.0)   # ratios of slivers are noise
    for alpha in (np.full(P, 3.0), np.array([-0.5, -3.0, -1.5, -3.0, -3.0, -3.0]),
                  np.array([3.0, -3.0, 3.0, 0, 0, 0])):
        s = phantom.shape(alpha)
        assert np.all(np.isfinite(s))
        ratio = np.linalg.norm(np.diff(s[edges], axis=1)[:, 0], axis=1) / np.maximum(rest, 1.0)
        # Under the jaw line the skin bunches up as the chin swings back (down to ~0.16).
        assert ratio[skin].max() < 4.0 and ratio[skin].min() > 0.1
        assert ratio.max() < 10.0             # inside the mouth, the corners stretch most
        # Largest vertex motion stays plausible for +-3 SD (a few cm at most).
        assert np.linalg.norm(s - phantom.neutral, axis=1).max() < 30.0


def test_shape_validates_alpha(phantom):
    with pytest.raises(ValueError, match=r"\(6,\)"):
        phantom.shape(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        phantom.shape(np.full(6, np.nan))
    assert phantom.shape(np.zeros((4, 6))).shape == (4,) + phantom.neutral.shape


# ----------------------------------------------------------------------------- linear fit


def test_linear_fit_reproduces_the_ground_truth(phantom):
    fit = fit_linear_model(phantom, n_samples=200)
    assert fit.mean.shape == phantom.neutral.shape and fit.basis.shape == (P,) + phantom.neutral.shape
    rng = np.random.default_rng(123)
    alpha = np.clip(rng.standard_normal((20, P)), -3, 3)
    pred = fit.mean + np.einsum("nk,kvc->nvc", alpha, fit.basis)
    err = np.linalg.norm(pred - phantom.shape(alpha), axis=-1)
    # Tolerance: only the jaw rotation is nonlinear (r (1 - cos t) ~ 1.5 mm at 3 SD, chin).
    assert err.max() < 2.0
    assert np.sqrt(np.mean(err ** 2)) < 0.2
    assert 0.0 < fit.rms_mm < 0.2 and fit.max_mm < 2.5
    # The linear motions' columns are recovered (up to the jaw's leakage in a finite sample).
    for k in range(1, P):
        truth = phantom.shape(unit(NAMES[k])) - phantom.neutral
        assert np.abs(fit.basis[k] - truth).max() < 0.15, NAMES[k]


# ----------------------------------------------------------------------------- seeds


def test_seeds_vary_the_anatomy_and_seed_zero_is_nominal(phantom):
    other = make_phantom(5, texture_size=32)
    for key, value in NOMINAL_ANATOMY.items():
        assert phantom.anatomy[key] == value
    changed = [k for k in NOMINAL_ANATOMY if abs(other.anatomy[k] - phantom.anatomy[k]) > 1e-6]
    assert len(changed) == len(NOMINAL_ANATOMY)
    n0, n5 = phantom.neutral, other.neutral
    assert abs(np.ptp(n0[:, 0]) - np.ptp(n5[:, 0])) > 0.5 or abs(np.ptp(n0[:, 1]) - np.ptp(n5[:, 1])) > 0.5


def test_same_seed_same_phantom(phantom):
    a, b = phantom, make_phantom(0, texture_size=phantom.texture_size)
    assert np.array_equal(a.neutral, b.neutral) and np.array_equal(a.faces, b.faces)
    assert np.array_equal(a.uv, b.uv) and a.landmarks == b.landmarks
    assert np.array_equal(a.key_textures(), b.key_textures())
    assert np.array_equal(a.shape(np.ones(P)), b.shape(np.ones(P)))


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="seed"):
        make_phantom(-1)
    with pytest.raises(ValueError, match="texture_size"):
        make_phantom(0, texture_size=4)


# ----------------------------------------------------------------------------- textures


def test_key_textures_differ_around_the_lips(phantom):
    tex = phantom.key_textures()
    size = phantom.texture_size
    assert tex.shape == (3, size, size, 3) and tex.dtype == np.uint8
    # Lip region in texels: the UV box of the skin vertices that lip rounding moves.
    lips = (phantom.rig.w_round > 0.3) & ~phantom.interior
    u, v = phantom.uv[lips, 0], phantom.uv[lips, 1]
    cols = slice(int(u.min() * size), int(np.ceil(u.max() * size)) + 1)
    rows = slice(int((1 - v.max()) * size), int(np.ceil((1 - v.min()) * size)) + 1)
    region = np.zeros((size, size), bool)
    region[rows, cols] = True
    body = np.zeros((size, size), bool)
    body[: int((1 - BODY_V0) * size) - 1] = True            # leave out the mouth-interior strip
    for i, j in ((0, 1), (0, 2), (1, 2)):
        diff = np.abs(tex[i].astype(float) - tex[j].astype(float)).mean(axis=-1)
        inside, outside = diff[region & body].mean(), diff[~region & body].mean()
        assert inside > 3.0 and inside > 20.0 * outside, (i, j, inside, outside)
    # Lips are redder than the surrounding skin (visible lips), the eyes hold white and dark.
    lm = phantom.landmarks
    def texel(index):
        uu, vv = phantom.uv[index]
        return tex[0, min(int((1 - vv) * size), size - 1), min(int(uu * size), size - 1)].astype(int)
    lip, skin = texel(lm["labrale_inferius"]), texel(lm["glabella"])
    assert lip[0] - lip[1] > skin[0] - skin[1] + 20


def test_texture_convex_weights_pick_the_right_key():
    from runtime.geometry.model import texture_weights

    rounded_closed = np.array([0, 2.0, -2.0, 0, 0, 0])
    rounded_open = np.array([0, 2.0, 2.0, 0, 0, 0])
    spread_open = np.array([0, -2.0, 2.0, 0, 0, 0])
    for alpha, key in ((rounded_closed, 0), (rounded_open, 1), (spread_open, 2)):
        w = texture_weights(KEY_WEIGHTS, alpha, "convex")
        assert int(np.argmax(w)) == key and w[key] > 0.6
    assert np.allclose(texture_weights(KEY_WEIGHTS, np.zeros(P), "convex"), 1 / 3)


# ----------------------------------------------------------------------------- package


def test_phantom_package_round_trips(phantom, tmp_path):
    from runtime.package import PARAMETER_NAMES, load_package, save_package

    pkg = phantom_package(0, texture_size=32, n_samples=60)
    assert pkg.parameter_names == PARAMETER_NAMES
    assert pkg.mean.dtype == np.float32 and pkg.basis.shape == (P, pkg.n_vertices, 3)
    assert pkg.textures.mode == "convex" and pkg.textures.images.shape == (3, 32, 32, 3)
    assert pkg.textures.weights.shape == (3, P + 1)
    assert all(p.mean == 0 and p.sd == 1 and p.min == -3 and p.max == 3 for p in pkg.parameters)
    prov = pkg.provenance
    assert prov["generator"] == "conformation.phantom.head" and prov["seed"] == 0
    assert 0.0 < prov["fit"]["residual_rms_mm"] < 0.3
    assert set(prov["anatomy"]) >= set(NOMINAL_ANATOMY)
    for name in ("pronasale", "subnasale", "nasion", "pogonion", "gnathion", "labrale_superius",
                 "labrale_inferius", "cheilion_l", "cheilion_r", "exocanthion_l",
                 "exocanthion_r", "glabella"):
        assert 0 <= pkg.landmarks[name] < pkg.n_vertices
    path = tmp_path / "phantom.cpkg"
    save_package(pkg, path)
    back = load_package(path)
    assert np.array_equal(back.mean, pkg.mean) and np.array_equal(back.faces, pkg.faces)
    assert back.provenance["fit"] == prov["fit"]
    # The package's linear model at alpha follows the phantom's ground truth.
    # Its faces are the phantom's but for part of its carved mouth inside, which its organs
    # replace: every face dropped lies wholly on the dark interior chart, every skin face stays.
    kept = {tuple(f) for f in pkg.faces}
    assert kept <= {tuple(f) for f in phantom.faces}
    dropped = np.array([f for f in phantom.faces if tuple(f) not in kept])
    assert 100 < len(dropped) < phantom.interior[phantom.faces].all(axis=1).sum()
    assert phantom.interior[dropped].all()
    assert all(tuple(f) in kept for f in phantom.faces[~phantom.interior[phantom.faces].any(axis=1)])
    truth = phantom.shape(np.array([1.0, 0.5, -0.5, 0.3, 0.2, -1.0]))
    model = back.articulate(np.array([1.0, 0.5, -0.5, 0.3, 0.2, -1.0]))
    assert np.linalg.norm(model - truth, axis=1).max() < 1.0
