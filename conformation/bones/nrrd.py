"""NRRD volumes: attached (.nrrd) and detached (.nhdr) headers, slice-stack data files, writing."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

from conformation.bones.volume import (
    _NRRD_SPACES,
    _NRRD_TYPES,
    Volume,
    VolumeError,
    _floats,
    _read_block,
    _vectors,
    read_slices,
)

__all__ = ["read_nrrd", "write_nrrd"]


def read_nrrd(path, *, quiet=True):
    """Read an NRRD volume (``.nrrd`` attached or ``.nhdr`` detached header).

    Supports dimension 3, the usual scalar types, raw / gzip / bzip2 / ascii encodings,
    ``spacings`` or ``space directions`` + ``space origin``, ``byte skip``, ``line skip``, and
    the three forms of ``data file``: one file, ``LIST`` (file names on the following lines)
    and a format ``name.%d min max step`` (one slice per file, as VTK's headsq).

    Raises
    ------
    VolumeError
    """
    path = Path(path)
    if not path.is_file():
        raise VolumeError(f"{path}: no such file")
    with open(path, "rb") as fh:
        magic = fh.readline()
        if not magic.startswith(b"NRRD000"):
            raise VolumeError(f"{path}: expected an NRRD file starting 'NRRD000', found "
                              f"{magic[:12]!r}")
        fields, keys, list_files = {}, {}, None
        offset = None
        while True:
            line = fh.readline()
            if not line:
                break
            text = line.decode("latin-1").rstrip("\r\n")
            if list_files is not None:
                if text.strip():
                    list_files.append(text.strip())
                continue
            if not text.strip():
                offset = fh.tell()          # attached data starts after the blank line
                break
            if text.startswith("#"):
                continue
            if ":=" in text:
                k, v = text.split(":=", 1)
                keys[k] = v
                continue
            if ": " not in text:
                raise VolumeError(f"{path}: header line {text!r}: expected 'field: value'")
            k, v = text.split(": ", 1)
            k = k.strip().lower()
            fields[k] = v.strip()
            if k in ("data file", "datafile") and v.strip().upper().startswith("LIST"):
                list_files = []
    dim = _whole(fields, ("dimension",), path)
    if dim != 3:
        raise VolumeError(f"{path}: field 'dimension': expected 3, found {dim}")
    size = [int(round(v)) for v in _floats(fields.get("sizes", ""), 3, path, "sizes")]
    type_name = fields.get("type", "").lower()
    if type_name not in _NRRD_TYPES:
        raise VolumeError(f"{path}: field 'type': expected a scalar type such as short or "
                          f"float, found {type_name!r}")
    dt = np.dtype(_NRRD_TYPES[type_name])
    endian = fields.get("endian", "little").lower()
    if dt.itemsize > 1:
        if endian not in ("little", "big"):
            raise VolumeError(f"{path}: field 'endian': expected little or big, found "
                              f"{endian!r}")
        dt = dt.newbyteorder("<" if endian == "little" else ">")
    encoding = fields.get("encoding", "raw").lower()
    origin, directions = np.zeros(3), np.eye(3)
    if "space directions" in fields:
        vecs = _vectors(fields["space directions"], path, "space directions")
        if len(vecs) != 3 or any(v is None for v in vecs):
            raise VolumeError(f"{path}: field 'space directions': expected three vectors, "
                              f"found {fields['space directions']!r}")
        d = np.array(vecs, dtype=np.float64).T
        spacing = np.linalg.norm(d, axis=0)
        if np.any(spacing <= 0):
            raise VolumeError(f"{path}: field 'space directions': a zero vector")
        directions = d / spacing
        if "space origin" in fields:
            origin = np.array(_floats(fields["space origin"], 3, path, "space origin"))
    elif "spacings" in fields:
        spacing = np.array(_floats(fields["spacings"], 3, path, "spacings"))
    else:
        raise VolumeError(f"{path}: no 'spacings' or 'space directions': the voxel size in mm "
                          f"is unknown")
    space = _NRRD_SPACES.get(fields.get("space", "").lower())
    byte_skip = _whole(fields, ("byte skip", "byteskip"), path)
    line_skip = _whole(fields, ("line skip", "lineskip"), path)
    total = size[0] * size[1] * size[2]
    data_file = fields.get("data file", fields.get("datafile"))
    if data_file is None:
        if offset is None:
            raise VolumeError(f"{path}: no attached data after the header and no 'data file'")
        flat = _read_block(path, total, dt, encoding=encoding, skip=byte_skip,
                           line_skip=line_skip, offset=offset)
        data = flat.reshape(size[2], size[1], size[0]).transpose(2, 1, 0)
        return Volume(np.ascontiguousarray(data.astype(dt.newbyteorder("="))), spacing,
                      origin, directions, space, str(path))
    parts = data_file.split()
    if parts[0].upper() == "LIST":
        names = list_files or []
    elif len(parts) >= 4 and "%" in parts[0]:
        try:
            lo, hi, step = int(parts[1]), int(parts[2]), int(parts[3])
            names = [parts[0] % n for n in range(lo, hi + (1 if step > 0 else -1), step)]
        except (ValueError, TypeError) as exc:
            raise VolumeError(f"{path}: field 'data file': expected 'format min max step', "
                              f"found {data_file!r}") from exc
    else:
        names = [data_file]
    files = [f if Path(f).is_absolute() else path.parent / f for f in names]
    missing = [str(f) for f in files if not Path(f).is_file()]
    if missing:
        raise VolumeError(f"{path}: field 'data file': {len(missing)} of {len(files)} files "
                          f"missing, first {missing[0]}")
    if encoding == "raw" and byte_skip in (0, -1) and line_skip == 0:
        vol = read_slices(files, size=size, dtype=dt.newbyteorder("="), spacing=spacing,
                          endian=endian, quiet=quiet, space=space)
        data = vol.data
    else:
        if total % len(files):
            raise VolumeError(f"{path}: {len(files)} data files cannot split {total} voxels")
        blocks = [_read_block(f, total // len(files), dt, encoding=encoding, skip=byte_skip,
                              line_skip=line_skip) for f in files]
        data = np.concatenate(blocks).reshape(size[2], size[1], size[0]).transpose(2, 1, 0)
        data = np.ascontiguousarray(data.astype(dt.newbyteorder("=")))
    return Volume(data, spacing, origin, directions, space, str(path))


def write_nrrd(path, volume, *, dtype="int16"):
    """Write ``volume`` as an attached gzip NRRD (atomic), values rounded to ``dtype``.

    Parameters
    ----------
    path : path ending .nrrd
    volume : Volume
    dtype : {'int16', 'uint8', 'float32'}
    """
    from runtime.atomic import atomic_path

    names = {"int16": "short", "uint8": "uchar", "float32": "float"}
    if dtype not in names:
        raise ValueError(f"dtype: expected one of {sorted(names)}, found {dtype!r}")
    data = volume.data
    if np.dtype(dtype).kind in "iu":
        info = np.iinfo(dtype)
        data = np.clip(np.rint(data), info.min, info.max)
    payload = np.ascontiguousarray(data.astype(np.dtype(dtype).newbyteorder("<"))
                                   .transpose(2, 1, 0)).tobytes()
    d = volume.directions * volume.spacing[None, :]
    space = {"LPS": "left-posterior-superior", "RAS": "right-anterior-superior"}.get(
        volume.space, None)
    lines = ["NRRD0005", "# written by talkinghead (conformation.bones.nrrd)", "dimension: 3",
             f"type: {names[dtype]}", "sizes: " + " ".join(str(s) for s in volume.shape),
             "endian: little", "encoding: gzip"]
    if space:
        lines.append(f"space: {space}")
    else:
        lines.append("space dimension: 3")
    lines.append("space directions: " + " ".join(
        "(" + ",".join(f"{x:.10g}" for x in d[:, c]) + ")" for c in range(3)))
    lines.append("space origin: (" + ",".join(f"{x:.10g}" for x in volume.origin) + ")")
    header = ("\n".join(lines) + "\n\n").encode("latin-1")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header)
            fh.write(gzip.compress(payload, compresslevel=6))


def _whole(fields, names, path):
    """The integer header field called any of ``names`` (0 when absent); VolumeError otherwise."""
    for name in names:
        if name in fields:
            try:
                return int(fields[name])
            except ValueError:
                raise VolumeError(f"{path}: field {name!r}: expected an integer, found {fields[name]!r}") from None
    return 0
