"""Image diffs: idiff's verdicts on known differences, and ``talkinghead diff``'s exit codes."""

import numpy as np
import pytest

from render.compare import (
    DEFAULT_THRESHOLDS, FAIL, FILE_ERROR, PASS, SIZE_MISMATCH, WARN, compare_files, compare_images, diff_image,
)
from render.images import write_image
from talkinghead.cli import main

pytestmark = pytest.mark.render


@pytest.fixture
def image():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, size=(128, 160, 3), dtype=np.uint8)


def test_identical_images_pass_with_infinite_psnr(image):
    result = compare_images(image, image.copy())
    assert result.status == PASS and result.max_error == 0 and result.psnr == np.inf


def test_one_pixel_change_over_hardfail_fails_and_is_located(image):
    changed = image.copy()
    changed[17, 33, 1] = (int(changed[17, 33, 1]) + 128) % 256
    result = compare_images(image, changed)
    assert result.status == FAIL
    assert result.max_pixel == (33, 17, 1) and result.n_fail == 1
    assert "FAILURE" in result.line() and "(33, 17)" in result.line()


def test_small_noise_below_fail_threshold_passes(image):
    # +1/255 everywhere is 0.0039 < fail (0.004): the allowance for rounding differences.
    assert compare_images(image, np.clip(image.astype(int) + 1, 0, 255).astype(np.uint8)).status in (PASS, WARN)
    few = image.copy()
    few[0, :2] = np.clip(few[0, :2].astype(int) + 2, 0, 255)
    assert compare_images(image, few).status == PASS


def test_many_pixels_over_warn_but_under_fail_warn():
    a = np.full((100, 100, 3), 0.5, np.float32)
    b = a.copy()
    b[:10, :10] += 0.003  # 1 % of the pixels, between warn (0.002) and fail (0.004)
    assert compare_images(a, b).status == WARN


def test_widespread_small_failure_fails_without_any_hardfail():
    a = np.full((100, 100, 3), 0.5, np.float32)
    b = a.copy()
    b[:10, :10] += 0.008  # over fail, under hardfail, on 1 % > 0.02 % of the pixels
    result = compare_images(a, b)
    assert result.status == FAIL and result.max_error < DEFAULT_THRESHOLDS.hardfail


def test_size_mismatch_is_explicit(image):
    assert compare_images(image, image[:-1]).status == SIZE_MISMATCH
    assert compare_images(image, image[..., :2]).status == SIZE_MISMATCH


def test_diff_image_highlights_the_change(image):
    changed = image.copy()
    changed[5, 6] = 255 - changed[5, 6]
    picture = diff_image(image, changed)
    assert picture.shape == image.shape and picture[5, 6].max() == 255
    assert np.count_nonzero(picture.sum(axis=2)) == 1


def test_files_and_cli_exit_codes(tmp_path, image, capsys):
    a, b, small, missing = (tmp_path / n for n in ("a.png", "b.png", "small.png", "nope.png"))
    write_image(a, image)
    changed = image.copy()
    changed[3, 4] = 255 - changed[3, 4]
    write_image(b, changed)
    write_image(small, image[:64])
    diff = tmp_path / "diff.png"
    assert main(["diff", str(a), str(a)]) == 0
    assert main(["diff", str(a), str(b), "-o", str(diff)]) == 2 and diff.is_file()
    assert main(["diff", str(a), str(b), "--hardfail", "1", "--failpercent", "1"]) == 0
    assert main(["diff", str(a), str(b), "--hardfail", "1", "--failpercent", "1", "--warnpercent", "0"]) == 1
    assert main(["diff", str(a), str(small)]) == 3
    assert main(["diff", str(a), str(missing)]) == 4
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("PASS") and out[1].startswith("FAILURE") and out[-2].startswith("SIZE MISMATCH")
    assert out[-1].startswith("FILE ERROR") and "nope.png" in out[-1]
    assert compare_files(a, missing).status == FILE_ERROR
