"""Still images and image sequences through OpenImageIO (PNG, EXR, TIFF and the rest).

Images are numpy arrays ``(H, W, C)`` with row 0 at the TOP of the picture (the file
convention; an OpenGL framebuffer read back bottom-up must be flipped first) and C in
{1, 3, 4} (a 2-D ``(H, W)`` array is one channel). Integer images are display-encoded (sRGB,
as PNG stores them and as the renderer makes them); float images are written as given (EXR and
float TIFF keep values outside 0..1). A fourth channel is alpha.

EXR holds linear light with premultiplied alpha by convention, so an integer image written to
``.exr`` is decoded from sRGB to linear and its colour multiplied by alpha: a compositor shows
it as a viewer shows the PNG. Everywhere else, and for float input, pixels go to the file as
given (PNG and TIFF store straight alpha, never premultiplied or divided here).

Pixel types written, when ``dtype`` is not given:

=============  =====================  ===========================================
input          .exr                   .png / .tif / others
=============  =====================  ===========================================
uint8          half (linear)          uint8
uint16         half (linear)          uint16
float16/32/64  half                   float for TIFF, uint8 otherwise (clamped)
=============  =====================  ===========================================

Every write goes to a temporary file in the destination folder and is renamed over the
destination only once complete, so an error never leaves a half-written image.
"""

from __future__ import annotations

import contextlib
import re
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from runtime import atomic
from runtime.atomic import atomic_path, ensure_space
from runtime.errors import InputError, OutputError

from .progress import progress_bar

__all__ = ["IMAGE_DTYPES", "ImageOutputError", "ImageSequenceWriter", "read_image", "write_image"]

IMAGE_DTYPES = ("uint8", "uint16", "half", "float")

_FLOAT_FILE_FORMATS = {"openexr": "half", "tiff": "float"}


class ImageOutputError(InputError):
    """An image output that cannot be made as asked: an unknown extension, a bad sequence pattern."""


def _as_image(image):
    """Check shape, dtype and finiteness; return ``(H, W, C)`` array."""
    image = np.asarray(image)
    if image.ndim == 2:
        image = image[:, :, None]
    if image.ndim != 3 or image.shape[2] not in (1, 3, 4) or image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f"image must be (H, W), (H, W, 1), (H, W, 3) or (H, W, 4), got shape {image.shape}")
    if image.dtype.kind == "f":
        if not np.all(np.isfinite(image)):
            raise ValueError("image has NaN or infinite values")
        # OpenImageIO takes float16/float32 buffers; float64 is narrowed here once.
        if image.dtype == np.float64:
            image = image.astype(np.float32)
    elif image.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"image dtype must be uint8, uint16 or float, got {image.dtype}")
    return np.ascontiguousarray(image)


def _file_dtype(image, format_name, dtype):
    if dtype is not None:
        if dtype not in IMAGE_DTYPES:
            raise ValueError(f"dtype must be one of {IMAGE_DTYPES}, got {dtype!r}")
        return dtype
    if format_name == "openexr":
        return "half"
    if image.dtype.kind == "f":
        return _FLOAT_FILE_FORMATS.get(format_name, "uint8")
    return str(image.dtype)


def write_image(path, image, *, dtype=None):
    """Write one image, atomically.

    Parameters
    ----------
    path : str or Path
        Destination; the extension picks the format (``.png``, ``.exr``, ``.tif`` ...).
    image : (H, W) or (H, W, C) uint8, uint16 or float array
        C in {1, 3, 4}; row 0 is the top. Float values must be finite.
    dtype : {'uint8', 'uint16', 'half', 'float'}, optional
        Pixel type in the file; default from the table in the module docstring. Float data
        written as an integer type is clamped to [0, 1] and scaled.

    Raises
    ------
    ValueError
        Bad shape, dtype or values.
    ImageOutputError
        An extension OpenImageIO cannot write.
    runtime.errors.OutputError
        The file could not be written whole (a full disk, a read-only folder; OpenImageIO's
        message is included); nothing is left under ``path``.
    """
    path = Path(path)
    image = _as_image(image)
    out = _writer(path)
    # The temporary keeps the extension so OpenImageIO picks the right format.
    with atomic_path(path) as tmp:
        _encode(out, tmp, path, image, dtype)


def _srgb_to_linear(encoded):
    """sRGB-encoded values in [0, 1] to linear light (IEC 61966-2-1's piecewise curve)."""
    encoded = np.asarray(encoded, dtype=np.float32)
    return np.where(encoded <= 0.04045, encoded / 12.92, ((encoded + 0.055) / 1.055) ** 2.4).astype(np.float32)


def _linear_premultiplied(image):
    """(H, W, C) integer sRGB image -> float32 linear light, colour times alpha when C == 4."""
    values = image.astype(np.float32) / np.float32(np.iinfo(image.dtype).max)
    colour = 1 if image.shape[2] == 1 else 3
    values[..., :colour] = _srgb_to_linear(values[..., :colour])
    if image.shape[2] == 4:
        values[..., :3] *= values[..., 3:]
    return values


def _writer(path):
    # The writer is chosen by the extension alone: the name itself may hold bytes that are not
    # UTF-8 (a lone surrogate in Python), which OpenImageIO's str arguments cannot take.
    try:
        path.suffix.encode("utf-8")
    except UnicodeEncodeError:
        raise ImageOutputError(f"{path}: no image writer for extension {path.suffix!r}: not UTF-8") from None
    out = oiio.ImageOutput.create(f"image{path.suffix}")
    if out is None:
        raise ImageOutputError(f"{path}: no image writer for extension {path.suffix!r}: {oiio.geterror()}")
    return out


def _encode(out, tmp, path, image, dtype):
    """Encode ``image`` into the temporary file ``tmp`` with the writer ``out``; check it is whole."""
    h, w, c = image.shape
    if c == 4 and not out.supports("alpha"):
        # The writer would drop alpha and keep the colour behind it (black where transparent).
        raise ImageOutputError(f"{path}: {out.format_name()} has no alpha channel: expected an image without "
                               "transparency, found RGBA (write .png, .exr or .tif to keep it)")
    if out.format_name() == "openexr" and image.dtype.kind == "u":
        image = _linear_premultiplied(image)
    spec = oiio.ImageSpec(w, h, c, _file_dtype(image, out.format_name(), dtype))
    # Pixels go to the file as given: without this OpenImageIO takes 4-channel data as
    # premultiplied and divides by alpha when writing PNG.
    spec.attribute("oiio:UnassociatedAlpha", 1)
    # The worst case of any format we write is under twice the raw pixels (half floats of
    # 8-bit input included) plus headers: claimed up front, a full disk fails here.
    ensure_space(tmp, 2 * image.size * max(image.itemsize, 2) + 65536, path)
    if not out.open(str(tmp), spec):
        raise OutputError(f"{path}: cannot open for writing: {out.geterror()}")
    ok = out.write_image(image)
    error = out.geterror()
    closed = out.close()
    if not ok or not closed:
        raise OutputError(f"{path}: write failed: {error or out.geterror()}")
    _check_written(tmp, path, out.format_name())


# Formats whose files end in a fixed marker: a file without it was cut short.
_TRAILERS = {"png": b"IEND\xaeB`\x82", "jpeg": b"\xff\xd9"}


def _check_written(tmp, path, format_name):
    """The encoder's file is whole: not empty, and ending in its format's end marker."""
    size = Path(tmp).stat().st_size
    trailer = _TRAILERS.get(format_name)
    if size == 0:
        raise OutputError(f"{path}: write failed: the encoder wrote nothing")
    if trailer is not None:
        with open(tmp, "rb") as fh:
            fh.seek(max(size - len(trailer), 0))
            if fh.read() != trailer:
                raise OutputError(f"{path}: write failed: the {format_name.upper()} file was cut short "
                                  f"after {size} bytes (disk full?)")


def read_image(path):
    """Read the first subimage of a file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    (H, W, C) array
        uint8 or uint16 for integer files (as stored), float32 for half and float files;
        row 0 is the top.

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    OSError
        OpenImageIO cannot read it (its message is included).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "image file not found", str(path))
    config = oiio.ImageSpec()
    # Return alpha as stored; by default OpenImageIO premultiplies straight-alpha files.
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    if inp is None:
        raise OSError(f"{path}: cannot read image: {oiio.geterror()}")
    try:
        spec = inp.spec()
        stored = str(spec.format)
        native = stored if stored in ("uint8", "uint16", "float") else "float"
        pixels = inp.read_image(oiio.TypeDesc(native))
        if pixels is None:
            raise OSError(f"{path}: cannot read pixels: {inp.geterror()}")
    finally:
        inp.close()
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    return pixels


_FIELD = re.compile(r"%0?\d*d")


class ImageSequenceWriter:
    """Write numbered images, e.g. ``out/frame_%05d.png`` -> ``out/frame_00000.png``, ...

    The sequence appears whole or not at all: frames go to temporary files beside their final
    names and are renamed into place when the ``with`` block ends without an error, after which
    frames of an earlier, longer sequence with the same pattern are removed (and said so in a
    warning). An error or an interruption removes the temporary frames and leaves whatever was
    there before untouched, so a reader never takes a partial sequence for a whole one.

    Parameters
    ----------
    pattern : str or Path
        Path with exactly one printf integer field (``%d``, ``%05d``). Its folder is created
        if missing (and removed again if the sequence is abandoned and it is empty).
    start : int
        Number of the first image.
    dtype : str, optional
        Passed to :func:`write_image`.
    total : int, optional
        Expected number of images, for the progress bar.
    quiet : bool
        No progress bar. Otherwise a bar is shown when stderr is a terminal.

    Raises
    ------
    ImageOutputError
        A pattern without exactly one integer field, or an extension with no image writer.

    Examples
    --------
    >>> with ImageSequenceWriter(tmp / "f_%03d.png") as seq:  # doctest: +SKIP
    ...     for frame in frames:
    ...         seq.write(frame)
    """

    def __init__(self, pattern, *, start=0, dtype=None, total=None, quiet=False):
        pattern = str(pattern)
        fields = _FIELD.findall(pattern)
        if len(fields) != 1 or pattern.count("%") != 1:
            raise ImageOutputError(
                f"{pattern}: an image sequence pattern must contain exactly one integer field like %05d"
            )
        if not _FIELD.search(Path(pattern).name):
            raise ImageOutputError(
                f"{pattern}: the frame number field must be in the file name, found it in the folder"
            )
        self.pattern = pattern
        self.dtype = dtype
        self.paths = []
        self._pending = []              # (temporary, final) pairs, renamed at the end
        self._next = int(start)
        self._total = total
        self._quiet = quiet
        self._bar = None
        self._created = None            # the folder this writer made, if any
        self.removed_stale = 0
        _writer(Path(pattern % self._next))        # an unknown extension fails before any frame

    def __enter__(self):
        self._bar = progress_bar(total=self._total, desc="images", unit="img", quiet=self._quiet)
        return self

    def write(self, image):
        """Write the next image (to its temporary file until the sequence is committed); returns
        its final Path."""
        path = Path(self.pattern % self._next)
        if not path.parent.is_dir():
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as error:
                raise atomic.output_error(error, path) from error
            self._created = self._created or path.parent
        image = _as_image(image)
        tmp = atomic.reserve(path)
        self._pending.append((tmp, path))
        _encode(_writer(path), tmp, path, image, self.dtype)
        self._next += 1
        self.paths.append(path)
        if self._bar is not None:
            self._bar.update(1)
        return path

    def commit(self):
        """Rename every frame into place and remove stale frames of an earlier sequence."""
        for tmp, path in self._pending:
            atomic.commit(tmp, path)
        self._pending = []
        self.removed_stale = self._remove_stale()
        if self.removed_stale:
            import warnings

            warnings.warn(f"{self.pattern}: removed {self.removed_stale} frames left by an earlier, longer sequence",
                          stacklevel=2)

    def _remove_stale(self):
        # An earlier, longer sequence left the frames that follow this one's last, numbered on
        # without a gap and formatted by the same pattern. Only that run goes: any other file
        # (another width, a number after a gap, a name the pattern does not make) is the user's.
        removed = 0
        number = self._next
        while Path(self.pattern % number).is_file():
            Path(self.pattern % number).unlink()
            removed += 1
            number += 1
        return removed

    def abort(self):
        """Remove the temporary frames; what was there before stays as it was."""
        for tmp, _ in self._pending:
            atomic.discard(tmp)
        self._pending = []
        self.paths = []
        if self._created is not None:
            with contextlib.suppress(OSError):
                self._created.rmdir()      # only if empty
            self._created = None

    def close(self):
        """Close the progress bar."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is None:
                self.commit()
        finally:
            if self._pending:
                self.abort()
            self.close()
        return False
