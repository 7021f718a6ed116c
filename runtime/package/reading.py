"""Reading packages: nothing is trusted before it is checked, and arrays are copied once."""

from __future__ import annotations

import io
import json
import math
import zipfile
import zlib
from pathlib import Path, PurePosixPath

import numpy as np

from runtime.package.calibration import calibration_of
from runtime.package.markers import marker_model
from runtime.package.organs import organs_of
from runtime.package.records import (
    MANIFEST,
    ConformationPackage,
    PackageFormatError,
    Parameter,
    Textures,
)
from runtime.package.validation import validate_manifest, validate_values
from runtime.text import not_a_file

__all__ = ["EXAMPLE", "load_package", "package_file", "read_manifest"]

#: The name that stands for the example speaker shipped in ``runtime/data`` (a file of that name
#: in the current folder is read instead: an existing path always means itself).
EXAMPLE = "example"


def package_file(path):
    """``path`` as a Path, or the shipped example package for the name :data:`EXAMPLE`."""
    path = Path(path)
    if str(path) == EXAMPLE and not path.is_file():
        from importlib.resources import files

        return Path(str(files("runtime") / "data" / "example.cpkg"))
    return path

# A npy header is at most 64 KiB (format 2.0); anything past header + data is foreign content.
_MAX_NPY_HEADER = 65536 + 16
_READ_CHUNK = 1 << 20


def load_package(path):
    """Read and validate a conformation package.

    Parameters
    ----------
    path : str or Path
        A ``.cpkg`` file, or ``"example"`` (see :func:`package_file`).

    Returns
    -------
    ConformationPackage

    Raises
    ------
    PackageFormatError
        For anything that is not a valid format-1 package (the message names file and field).
    FileNotFoundError
        If ``path`` does not exist.
    """
    path = package_file(path)
    kind = not_a_file(path)
    if kind is not None:                 # a folder, a FIFO, /dev/zero: there, but no package
        raise PackageFormatError(path, "file", "a package file (.cpkg)", kind)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such package file")
    with _open_archive(path) as zf:
        names = zf.namelist()
        manifest = _read_manifest(path, zf)
        arrays = {}
        for name, spec in manifest["arrays"].items():
            arrays[name] = _read_array(path, zf, name, spec, names)
    validate_values(path, manifest, arrays)

    textures = None
    if manifest.get("textures") is not None:
        textures = Textures(
            mode=manifest["textures"]["mode"],
            images=arrays["textures"],
            weights=np.asarray(manifest["textures"]["weights"], dtype=np.float64),
        )
    return ConformationPackage(
        speaker=manifest["speaker"],
        mean=arrays["mean"],
        basis=arrays["basis"],
        faces=arrays["faces"],
        uv=arrays["uv"],
        parameters=[Parameter(**p) for p in manifest["parameters"]],
        textures=textures,
        landmarks=dict(manifest.get("landmarks", {})),
        fdp=dict(manifest.get("fdp", {})),
        fapu=dict(manifest.get("fapu", {})),
        fleshpoints=dict(manifest.get("fleshpoints", {})),
        markers=marker_model(manifest, arrays),
        organs=organs_of(manifest, arrays),
        calibration=calibration_of(manifest, arrays),
        provenance=dict(manifest.get("provenance", {})),
        units=manifest["units"],
    )


def read_manifest(path):
    """Only the validated manifest of a package (no arrays are read)."""
    path = package_file(path)
    with _open_archive(path) as zf:
        return _read_manifest(path, zf)


def _open_archive(path):
    """The package's ZIP archive; anything that is not one is a :class:`PackageFormatError`."""
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, NotImplementedError, EOFError, ValueError) as error:
        raise PackageFormatError(path, "archive", "a ZIP file (.cpkg)", f"not a ZIP archive ({error})") from None


def _read_manifest(path, zf):
    """Check every member name, then read, parse and validate ``manifest.json``."""
    names = zf.namelist()
    for name in names:
        _check_member_name(path, name)
    if MANIFEST not in names:
        raise PackageFormatError(path, MANIFEST, "a manifest.json member", "no such member")
    try:
        manifest = json.loads(_read_member(path, zf, MANIFEST, limit=64 * 2**20).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise PackageFormatError(path, MANIFEST, "a JSON document", f"invalid JSON ({error})") from None
    validate_manifest(path, manifest)
    return manifest


def _check_member_name(path, name):
    pure = PurePosixPath(name.replace("\\", "/"))
    if pure.is_absolute() or ".." in pure.parts or (len(name) > 1 and name[1] == ":"):
        raise PackageFormatError(path, f"member {name!r}", "a path inside the archive", "a path escaping the archive root")


def _read_member(path, zf, name, *, limit):
    """Read at most ``limit`` bytes of a member; more is an error, as is a corrupt member."""
    info = zf.getinfo(name)
    if info.file_size > limit:
        raise PackageFormatError(path, name, f"at most {limit} bytes", f"{info.file_size} bytes (larger than declared)")
    try:
        with zf.open(info) as stream:
            data = stream.read(limit + 1)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, zlib.error, NotImplementedError, RuntimeError) as error:
        raise PackageFormatError(path, name, "an intact archive member", f"a corrupt or truncated member ({error})") from None
    if len(data) > limit:
        raise PackageFormatError(path, name, f"at most {limit} bytes", "more (larger than declared)")
    return data


def _read_member_into(path, zf, name, *, limit):
    """Like :func:`_read_member`, but decompressed straight into one preallocated buffer.

    ``ZipFile.read`` concatenates decompressed chunks (peaking near three times a texture's
    size); reading into a buffer of the declared size keeps the one copy the array will use.
    """
    info = zf.getinfo(name)
    if info.file_size > limit:
        raise PackageFormatError(path, name, f"at most {limit} bytes", f"{info.file_size} bytes (larger than declared)")
    buffer = bytearray(info.file_size)
    view = memoryview(buffer)
    filled = 0
    try:
        with zf.open(info) as stream:
            while filled < len(buffer):
                # Bounded reads: ZipExtFile builds each read's result before copying it.
                got = stream.readinto(view[filled : filled + _READ_CHUNK])
                if not got:
                    break
                filled += got
            extra = stream.read(1)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, zlib.error, NotImplementedError, RuntimeError) as error:
        raise PackageFormatError(path, name, "an intact archive member", f"a corrupt or truncated member ({error})") from None
    if extra:
        raise PackageFormatError(path, name, f"at most {limit} bytes", "more (larger than declared)")
    return view[:filled]


def _read_array(path, zf, name, spec, names):
    member = spec["member"]
    _check_member_name(path, member)
    if member not in names:
        raise PackageFormatError(path, f"arrays.{name}.member", f"member {member!r} in the archive", "no such member")
    dtype = np.dtype(spec["dtype"])
    shape = tuple(spec["shape"])
    data_bytes = math.prod(shape) * dtype.itemsize
    raw = _read_member_into(path, zf, member, limit=data_bytes + _MAX_NPY_HEADER)
    # Only the header is parsed through a stream (BytesIO copies what it is given).
    stream = io.BytesIO(raw[:_MAX_NPY_HEADER])
    try:
        version = np.lib.format.read_magic(stream)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        header = read_header(stream, max_header_size=_MAX_NPY_HEADER)
    except (ValueError, SyntaxError, TypeError) as error:
        raise PackageFormatError(path, member, "a .npy array", f"an unreadable npy header ({error})") from None
    file_shape, fortran, file_dtype = header
    if file_dtype.hasobject:
        raise PackageFormatError(path, member, "a plain numeric array", "an object array (pickles are refused)")
    if tuple(file_shape) != shape or file_dtype != dtype:
        raise PackageFormatError(
            path, member, f"shape {list(shape)} {dtype} (as declared in the manifest)", f"shape {list(file_shape)} {file_dtype}"
        )
    payload = len(raw) - stream.tell()
    if payload > data_bytes:
        raise PackageFormatError(path, member, f"{data_bytes} data bytes", f"{payload} bytes (larger than declared)")
    if payload < data_bytes:
        raise PackageFormatError(path, member, f"{data_bytes} data bytes", f"{payload} bytes (truncated)")
    # frombuffer shares the bytes we already hold: the array is not copied again.
    array = np.frombuffer(raw, dtype=dtype, count=math.prod(shape), offset=stream.tell())
    array = array.reshape(shape[::-1]).transpose() if fortran else array.reshape(shape)
    return array
