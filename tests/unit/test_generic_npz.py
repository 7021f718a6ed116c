"""A generic .npz is checked whole: each malformed array is a BuildError naming file and field."""

import json

import numpy as np
import pytest

from conformation.speaker.generic import load_generic
from conformation.speaker.settings import BuildError

SQUARE = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])


def arrays(**changes):
    """A valid generic: a square of two faces with uv and two convex key textures; ``changes``
    replace arrays (None drops one)."""
    out = {"vertices": SQUARE, "faces": np.array([[0, 1, 2], [1, 3, 2]]), "uv": SQUARE[:, :2],
           "textures": np.zeros((2, 4, 4, 3), np.uint8), "texture_weights": np.array([[1.0, 0.5], [0.0, -0.5]]),
           "texture_mode": np.array("convex")}
    out.update(changes)
    return {k: v for k, v in out.items() if v is not None}


def write(tmp_path, landmarks=None, **changes):
    np.savez(tmp_path / "g.npz", **arrays(**changes))
    (tmp_path / "g.json").write_text(json.dumps({"landmarks": landmarks or {"a": 0, "b": 3}}))
    return tmp_path / "g.npz", tmp_path / "g.json"


def test_a_valid_generic_reads_whole(tmp_path):
    generic = load_generic(*write(tmp_path))
    np.testing.assert_array_equal(generic.vertices, SQUARE)
    assert generic.faces.tolist() == [[0, 1, 2], [1, 3, 2]] and generic.landmarks == {"a": 0, "b": 3}
    assert generic.textures.mode == "convex" and generic.textures.weights.shape == (2, 2)
    # A single static image needs no weights.
    one = load_generic(*write(tmp_path, textures=np.zeros((1, 4, 4, 3), np.uint8), texture_weights=None))
    assert one.textures.weights is None and one.textures.images.shape == (1, 4, 4, 3)


@pytest.mark.parametrize("changes, message", [
    ({"faces": np.array([[0, 1, 2], [1, 4, 2]])}, r"faces: expected vertex indices in \[0, 4\), found 4"),
    ({"faces": np.array([[0, 1, 2], [-1, 3, 2]])}, r"faces: expected vertex indices in \[0, 4\), found -1"),
    ({"faces": np.array([[0.0, 1, 2], [1, 3, 2]])}, r"faces: expected a \(n, 3\) array of integers, found float64"),
    ({"faces": np.array([0, 1, 2])}, r"faces: expected a \(n, 3\) array of integers, found int64 of shape \(3,\)"),
    ({"faces": np.zeros((0, 3), np.int64)}, r"expected at least 3 vertices and 1 face, found 4 and 0"),
    ({"vertices": SQUARE[:, :2]}, r"vertices: expected a \(n, 3\) array of numbers, found float64 of shape \(4, 2\)"),
    ({"vertices": SQUARE * np.nan}, r"vertices: expected finite values"),
    ({"faces": None}, r"faces: expected an array, found none"),
    ({"uv": SQUARE[:3, :2]}, r"uv: expected one per vertex \(4\), found 3"),
    ({"texture_weights": None}, r"texture_weights: expected a \(2, P \+ 1\) array for the 2 textures, found none"),
    ({"texture_weights": np.ones((3, 2))}, r"texture_weights: expected \(2, P \+ 1\), one row per texture, found "
                                           r"shape \(3, 2\)"),
    ({"textures": np.zeros((2, 4, 4), np.uint8)}, r"textures: expected a \(K, H, W, 3\|4\) uint8 or float16 array"),
    ({"textures": np.zeros((2, 4, 4, 3), np.int32)}, r"textures: expected .* uint8 or float16 array, found int32"),
    ({"texture_mode": np.array("blend")}, r"texture_mode: expected 'convex' or 'linear', found 'blend'"),
], ids=["face-past-end", "face-negative", "float-faces", "flat-faces", "no-faces", "2d-vertices", "nan-vertices",
        "faces-missing", "short-uv", "weights-missing", "weights-rows", "textures-3d", "textures-int32", "mode"])
def test_each_malformed_array_is_named(tmp_path, changes, message):
    mesh, landmarks = write(tmp_path, **changes)
    with pytest.raises(BuildError, match=rf"^{mesh}: {message}"):
        load_generic(mesh, landmarks)


def test_a_landmark_on_a_vertex_no_face_uses_is_refused(tmp_path):
    five = np.r_[SQUARE, [[5.0, 5, 5]]]
    mesh, landmarks = write(tmp_path, landmarks={"a": 0, "stray": 4}, vertices=five, uv=five[:, :2])
    with pytest.raises(BuildError, match=rf"^{landmarks}: landmarks: expected vertices a face of g.npz uses, "
                                         r"found \{'stray': 4\} on vertices no face uses$"):
        load_generic(mesh, landmarks)


def test_files_that_are_not_npz_archives(tmp_path):
    _, landmarks = write(tmp_path)
    (tmp_path / "text.npz").write_text("not an archive")
    with pytest.raises(BuildError, match=r"text\.npz: expected a \.npz archive of arrays, cannot read it"):
        load_generic(tmp_path / "text.npz", landmarks)
    np.save(tmp_path / "single.npy", SQUARE)
    (tmp_path / "single.npy").rename(tmp_path / "single.npz")
    with pytest.raises(BuildError, match=r"single\.npz: expected a \.npz archive of arrays, found a single \.npy"):
        load_generic(tmp_path / "single.npz", landmarks)
    np.savez(tmp_path / "objects.npz", vertices=np.array([SQUARE, None], dtype=object), faces=np.zeros((1, 3), int))
    with pytest.raises(BuildError, match=r"objects\.npz: expected a \.npz archive of arrays, cannot read it"):
        load_generic(tmp_path / "objects.npz", landmarks)
    data = (tmp_path / "g.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(BuildError, match=r"cut\.npz: expected a \.npz archive of arrays, cannot read it"):
        load_generic(tmp_path / "cut.npz", landmarks)
