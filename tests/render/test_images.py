"""Image files through OpenImageIO: exact round trips, pixel types, atomic writes, sequences."""

import numpy as np
import pytest

from render.images import ImageOutputError, ImageSequenceWriter, read_image, write_image

pytestmark = pytest.mark.render


def _rgb(h=13, w=17, c=3, seed=0):
    # Odd sizes and random values: a transposed or flipped read cannot pass.
    return np.random.default_rng(seed).integers(0, 256, (h, w, c), dtype=np.uint8)


@pytest.mark.parametrize("suffix", [".png", ".tif"])
@pytest.mark.parametrize("channels", [1, 3, 4])
def test_uint8_round_trip_is_exact(tmp_path, suffix, channels):
    image = _rgb(c=channels)
    path = tmp_path / f"a{suffix}"
    write_image(path, image)
    back = read_image(path)
    assert back.dtype == np.uint8 and back.shape == image.shape
    np.testing.assert_array_equal(back, image)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_two_dimensional_image_is_one_channel(tmp_path):
    image = _rgb(c=1)[:, :, 0]
    write_image(tmp_path / "g.png", image)
    np.testing.assert_array_equal(read_image(tmp_path / "g.png")[:, :, 0], image)


def test_uint16_png_round_trip_is_exact(tmp_path):
    image = np.random.default_rng(1).integers(0, 65536, (9, 11, 3), dtype=np.uint16)
    write_image(tmp_path / "a.png", image)
    back = read_image(tmp_path / "a.png")
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(back, image)


def test_exr_half_within_half_precision(tmp_path):
    image = np.random.default_rng(2).uniform(-2.0, 8.0, (10, 12, 4)).astype(np.float32)
    write_image(tmp_path / "a.exr", image)
    back = read_image(tmp_path / "a.exr")
    assert back.dtype == np.float32 and back.shape == image.shape
    np.testing.assert_array_equal(back, image.astype(np.float16).astype(np.float32))


def test_exr_float_and_float_tiff_are_exact(tmp_path):
    image = np.random.default_rng(3).normal(size=(7, 5, 3)).astype(np.float32)
    write_image(tmp_path / "a.exr", image, dtype="float")
    np.testing.assert_array_equal(read_image(tmp_path / "a.exr"), image)
    write_image(tmp_path / "a.tif", image)  # float input -> float TIFF by default
    np.testing.assert_array_equal(read_image(tmp_path / "a.tif"), image)


def test_float_to_png_is_quantised(tmp_path):
    image = np.array([[[0.0, 0.5, 1.0], [1.5, -0.5, 0.25]]], dtype=np.float32)
    write_image(tmp_path / "a.png", image)
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), [[[0, 128, 255], [255, 0, 64]]])


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((4, 4, 2), np.uint8), "shape"),
        (np.zeros((4,), np.uint8), "shape"),
        (np.zeros((4, 4, 3), np.int32), "dtype"),
        (np.full((4, 4, 3), np.nan, np.float32), "NaN"),
    ],
)
def test_bad_image_leaves_no_file(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match):
        write_image(tmp_path / "a.png", bad)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.png"
    old = _rgb(seed=5)
    write_image(path, old)
    with pytest.raises(ValueError):
        write_image(path, np.zeros((3, 3, 3), np.int64))
    with pytest.raises(ValueError, match="dtype must be one of"):
        write_image(path, _rgb(), dtype="int7")
    np.testing.assert_array_equal(read_image(path), old)
    assert [p.name for p in tmp_path.iterdir()] == ["a.png"]


def test_unknown_extension_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match=r"\.xyz"):
        write_image(tmp_path / "a.xyz", _rgb())
    with pytest.raises(FileNotFoundError, match="missing.png"):
        read_image(tmp_path / "missing.png")
    (tmp_path / "junk.png").write_bytes(b"not a png at all")
    with pytest.raises(OSError, match="junk.png"):
        read_image(tmp_path / "junk.png")


def test_sequence_writer_numbers_frames(tmp_path):
    frames = [_rgb(seed=k) for k in range(3)]
    with ImageSequenceWriter(tmp_path / "out" / "frame_%05d.png", start=1, quiet=True) as seq:
        for f in frames:
            seq.write(f)
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == ["frame_00001.png", "frame_00002.png", "frame_00003.png"]
    for k, f in enumerate(frames):
        np.testing.assert_array_equal(read_image(tmp_path / "out" / f"frame_{k + 1:05d}.png"), f)


@pytest.mark.parametrize("pattern", ["frame.png", "f_%d_%d.png", "f_%s.png", "f_%05d%%.png"])
def test_sequence_pattern_needs_one_integer_field(tmp_path, pattern):
    with pytest.raises(ValueError, match="exactly one integer field"):
        ImageSequenceWriter(tmp_path / pattern)


def test_an_srgb_image_goes_to_exr_as_linear_light_premultiplied(tmp_path):
    # 0, 128 and 255 of 255 in sRGB are 0, 0.2158605 and 1 in linear light (IEC 61966-2-1).
    image = np.array([[[0, 128, 255, 255], [255, 255, 255, 128]]], dtype=np.uint8)
    write_image(tmp_path / "a.exr", image)
    back = read_image(tmp_path / "a.exr")
    expected = np.array([[[0.0, 0.2158605, 1.0, 1.0], [128 / 255, 128 / 255, 128 / 255, 128 / 255]]])
    np.testing.assert_allclose(back, expected, atol=1e-3)
    write_image(tmp_path / "a.png", image)       # PNG keeps the encoded, straight values
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), image)


def test_rgba_into_a_format_without_alpha_is_refused(tmp_path):
    with pytest.raises(ImageOutputError, match="has no alpha channel"):
        write_image(tmp_path / "a.jpg", np.zeros((4, 4, 4), dtype=np.uint8))
    assert list(tmp_path.iterdir()) == []
