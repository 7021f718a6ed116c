"""Image-diff testing through OpenImageIO's compare, with idiff's verdicts and exit codes.

One documented set of thresholds serves every render test and ``talkinghead diff``
(:data:`DEFAULT_THRESHOLDS`, the values OpenImageIO's own test suite uses). Errors are absolute
differences of channel values normalised to [0, 1] (uint8: value / 255).

Verdicts, as idiff decides them:

- **fail** (2): more than ``failpercent`` % of the pixels have an error above ``fail``, or any
  error is above ``hardfail``;
- **warn** (1): otherwise, more than ``warnpercent`` % above ``warn``, or any above ``hardwarn``;
- **pass** (0): otherwise.

Images of different width, height or channel count are a **size mismatch** (3) before any pixel
is compared: OpenImageIO pads mismatched images with black and can pass them. An image that
cannot be read is a **file error** (4).

A one-pixel change of more than ``hardfail`` (3/255 in an 8-bit image) fails by construction,
while a few pixels of MSAA edge noise below it pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

PASS, WARN, FAIL, SIZE_MISMATCH, FILE_ERROR = 0, 1, 2, 3, 4
VERDICTS = {PASS: "PASS", WARN: "WARNING", FAIL: "FAILURE", SIZE_MISMATCH: "SIZE MISMATCH", FILE_ERROR: "FILE ERROR"}


@dataclass(frozen=True)
class Thresholds:
    """Image-diff thresholds (errors in [0, 1] channel units, percentages of pixels)."""

    fail: float = 0.004
    failpercent: float = 0.02
    hardfail: float = 0.012
    warn: float = 0.002
    warnpercent: float = 0.02
    hardwarn: float = math.inf


#: The project's one set of thresholds (OpenImageIO's testsuite: fail 0.004, failpercent
#: 0.02 %, hardfail 0.012); warn flags anything above half the fail threshold.
DEFAULT_THRESHOLDS = Thresholds()


@dataclass(frozen=True)
class Comparison:
    """The outcome of comparing image A with image B.

    Attributes
    ----------
    status : int
        PASS, WARN, FAIL, SIZE_MISMATCH or FILE_ERROR (idiff's exit codes).
    mean, rms, psnr, max_error : float
        Error statistics over all channels; PSNR in dB (inf for identical images).
    max_pixel : (int, int, int)
        (x, y, channel) of the largest error; y counts from the top row.
    n_warn, n_fail, n_pixels : int
        Pixels above the warn and fail thresholds, and pixels compared.
    message : str
        Set for SIZE_MISMATCH and FILE_ERROR.
    """

    status: int
    mean: float = 0.0
    rms: float = 0.0
    psnr: float = math.inf
    max_error: float = 0.0
    max_pixel: tuple = (0, 0, 0)
    n_warn: int = 0
    n_fail: int = 0
    n_pixels: int = 0
    message: str = ""

    @property
    def verdict(self):
        return VERDICTS[self.status]

    def line(self):
        """One report line, e.g. for a test failure or ``talkinghead diff``."""
        if self.status in (SIZE_MISMATCH, FILE_ERROR):
            return f"{self.verdict}: {self.message}"
        x, y, c = self.max_pixel
        pct = lambda n: 100.0 * n / max(self.n_pixels, 1)  # noqa: E731
        return (
            f"{self.verdict}: mean {self.mean:.6f}, RMS {self.rms:.6f}, PSNR {self.psnr:.2f} dB, "
            f"max {self.max_error:.6f} at ({x}, {y}) channel {c}; "
            f"{self.n_fail} pixels ({pct(self.n_fail):.4f} %) over fail, {self.n_warn} ({pct(self.n_warn):.4f} %) over warn"
        )


def _buffer(image):
    image = np.asarray(image)
    if image.ndim == 2:
        image = image[:, :, None]
    if image.ndim != 3:
        raise ValueError(f"image must be (H, W) or (H, W, C), got shape {image.shape}")
    if image.dtype not in (np.uint8, np.uint16):
        image = image.astype(np.float32)
    return oiio.ImageBuf(np.ascontiguousarray(image))


def compare_images(a, b, *, thresholds=DEFAULT_THRESHOLDS):
    """Compare two images given as arrays.

    Parameters
    ----------
    a, b : (H, W, C) or (H, W) uint8, uint16 or float arrays
    thresholds : Thresholds

    Returns
    -------
    Comparison
    """
    a, b = np.asarray(a), np.asarray(b)
    shape_a = a.shape if a.ndim == 3 else a.shape + (1,)
    shape_b = b.shape if b.ndim == 3 else b.shape + (1,)
    if shape_a != shape_b:
        return Comparison(
            SIZE_MISMATCH,
            message=f"A is {shape_a[1]}x{shape_a[0]} with {shape_a[2]} channels, B is {shape_b[1]}x{shape_b[0]} with {shape_b[2]} channels",
        )
    t = thresholds
    result = oiio.ImageBufAlgo.compare(_buffer(a), _buffer(b), t.fail, t.warn)
    n_pixels = shape_a[0] * shape_a[1]
    if result.nfail > t.failpercent / 100.0 * n_pixels or result.maxerror > t.hardfail:
        status = FAIL
    elif result.nwarn > t.warnpercent / 100.0 * n_pixels or result.maxerror > t.hardwarn:
        status = WARN
    else:
        status = PASS
    return Comparison(
        status=status,
        mean=float(result.meanerror),
        rms=float(result.rms_error),
        psnr=float(result.PSNR),
        max_error=float(result.maxerror),
        max_pixel=(int(result.maxx), int(result.maxy), int(result.maxc)),
        n_warn=int(result.nwarn),
        n_fail=int(result.nfail),
        n_pixels=n_pixels,
    )


def diff_image(a, b, *, scale=None):
    """A picture of where two images differ: ``|a - b|`` per channel, brightened.

    Parameters
    ----------
    a, b : (H, W, C) arrays of one shape
    scale : float, optional
        Gain on the absolute difference; default: the largest difference maps to white.

    Returns
    -------
    (H, W, C) uint8 array
    """
    fa = _normalised(a)
    fb = _normalised(b)
    diff = np.abs(fa - fb)
    if scale is None:
        peak = float(diff.max())
        scale = 1.0 / peak if peak > 0 else 1.0
    return np.round(np.clip(diff * scale, 0.0, 1.0) * 255.0).astype(np.uint8)


def _normalised(image):
    image = np.asarray(image)
    if image.dtype == np.uint8:
        return image.astype(np.float32) / 255.0
    if image.dtype == np.uint16:
        return image.astype(np.float32) / 65535.0
    return image.astype(np.float32)


def compare_files(path_a, path_b, *, thresholds=DEFAULT_THRESHOLDS, diff_path=None):
    """Compare two image files, optionally writing a diff image when they are not identical.

    Returns
    -------
    Comparison
        FILE_ERROR (with the reader's message) when either file cannot be read.
    """
    from .images import read_image, write_image

    images = []
    for name, path in (("A", path_a), ("B", path_b)):
        try:
            images.append(read_image(path))
        except (OSError, ValueError) as error:
            return Comparison(FILE_ERROR, message=f"{name} ({path}): {error}")
    comparison = compare_images(*images, thresholds=thresholds)
    if diff_path is not None and comparison.status not in (SIZE_MISMATCH, FILE_ERROR) and comparison.max_error > 0:
        write_image(Path(diff_path), diff_image(*images))
    return comparison


def with_overrides(thresholds=DEFAULT_THRESHOLDS, **values):
    """``thresholds`` with the given fields replaced (None values are ignored)."""
    return replace(thresholds, **{k: v for k, v in values.items() if v is not None})
