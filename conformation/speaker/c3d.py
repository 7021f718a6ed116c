"""A strict C3D reader: every size and offset is checked against the file before it is used.

C3D (c3d.org, "The C3D File Format User Guide") is three sections of 512-byte blocks:

- **header** (block 1): byte 1 the parameter section's first block, byte 2 the key 0x50;
  16-bit words 2 points per frame, 3 analog measurements per frame, 4 first frame, 5 last
  frame; words 7-8 the scale factor (a float: negative means float point data); word 9 the data
  section's first block; words 11-12 the frame rate (float).
- **parameters**: a 4-byte header (byte 3 the number of parameter blocks, byte 4 the processor:
  84 Intel, 85 DEC, 86 MIPS, which fixes the byte order and float format of the whole file),
  then records: name length (int8, negative when locked), id (int8: negative a group, positive
  a parameter of that group), the name, a 16-bit offset to the next record (0 ends), and for a
  parameter its element size (-1 char, 1 byte, 2 int16, 4 float), its dimensions and data.
- **data**: per frame, per point ``x, y, z, residual`` (float, or int16 times the scale), then
  the analog samples. A negative residual means the point was not seen.

ezc3d, which writes our files, crashes or loops forever on some damaged files; this reader
never trusts a number it has not checked against the file's size, so a damaged file is a
:class:`~conformation.speaker.mocap.MocapFormatError` naming the field.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["C3DContents", "read_c3d_file"]

_BLOCK = 512
_KEY = 0x50
_PROCESSORS = {84: "intel", 85: "dec", 86: "mips"}


class C3DContents:
    """What :func:`read_c3d_file` returns: points and the POINT parameters that matter.

    Attributes
    ----------
    labels : list of str, the N point labels (``POINT:LABELS``, ``LABELS2``, ...)
    points : (T, N, 3) float64, in the file's units, NaN where the residual is negative
    units : str (``POINT:UNITS``, default ``"mm"``)
    rate : float or None (``POINT:RATE``, else the header's rate)
    """

    def __init__(self, labels, points, units, rate):
        self.labels, self.points, self.units, self.rate = labels, points, units, rate


def read_c3d_file(path, error):
    """Read a C3D file's points.

    Parameters
    ----------
    path : str or Path
    error : callable, ``error(message)`` returns the exception to raise (the caller's format
        error, which names the file)

    Returns
    -------
    C3DContents
    """
    data = Path(path).read_bytes()
    if len(data) < _BLOCK:
        raise error(f"expected a C3D header block of {_BLOCK} bytes, found a file of {len(data)} bytes")
    if data[1] != _KEY:
        raise error(f"header byte 2: expected the C3D key 0x50, found 0x{data[1]:02x}: not a C3D file")
    param_block = data[0]
    if param_block < 2 or param_block * _BLOCK > len(data):
        raise error(f"header: parameter section at block {param_block}, outside the file's "
                    f"{len(data) // _BLOCK} blocks")
    start = (param_block - 1) * _BLOCK
    processor = _PROCESSORS.get(data[start + 3])
    if processor is None:
        raise error(f"parameter section byte 4: expected processor 84, 85 or 86, found {data[start + 3]}")
    order = ">" if processor == "mips" else "<"
    numbers = _Numbers(order, processor)
    header = np.frombuffer(data[:_BLOCK], dtype=f"{order}u2")
    n_points, n_analog, first, last = (int(v) for v in header[1:5])
    scale = numbers.float32(data[12:16])
    data_block = int(header[8])
    header_rate = numbers.float32(data[20:24])
    groups = _parameters(data, start, numbers, error)
    point = groups.get("POINT", {})
    if "USED" in point:
        n_points = int(_number(point, "USED", error, integer=True, minimum=0))
    if "SCALE" in point:
        scale = _number(point, "SCALE", error)
    if "DATA_START" in point:
        data_block = int(_number(point, "DATA_START", error, integer=True, minimum=1))
    n_frames = last - first + 1
    if "FRAMES" in point and last == 65535:        # more frames than a 16-bit word holds
        n_frames = int(_number(point, "FRAMES", error, integer=True, minimum=0))
    if n_frames < 1:
        raise error(f"header: first frame {first}, last frame {last}: no frames")
    labels = []
    k = 1
    while (key := "LABELS" if k == 1 else f"LABELS{k}") in point:
        labels += [str(v) for v in point[key]]
        k += 1
    labels = labels[:n_points]
    if len(labels) != n_points:
        raise error(f"POINT:LABELS: expected {n_points} labels (POINT:USED), found {len(labels)}")
    units = str(point["UNITS"][0]) if "UNITS" in point and len(point["UNITS"]) else "mm"
    rate = _number(point, "RATE", error) if "RATE" in point and len(point["RATE"]) else header_rate
    rate = rate if np.isfinite(rate) and rate > 0 else None
    analog_per_frame = n_analog
    is_float = scale < 0
    item = 4 if is_float else 2
    frame_bytes = (4 * n_points + analog_per_frame) * item
    offset = (data_block - 1) * _BLOCK
    if data_block < 2 or offset > len(data):
        raise error(f"header: data section at block {data_block}, outside the file")
    need = n_frames * frame_bytes
    if offset + need > len(data):
        have = (len(data) - offset) // frame_bytes if frame_bytes else 0
        raise error(f"data: expected {n_frames} frames (first to last frame) of {frame_bytes} bytes, found "
                    f"{have} whole frames in the file: it is truncated or damaged")
    raw = data[offset:offset + need]
    with np.errstate(all="ignore"):         # damaged numbers become NaN, then gaps
        return C3DContents(labels, _points(raw, n_frames, n_points, is_float, scale, numbers), units, rate)


def _number(point, name, error, *, integer=False, minimum=None):
    """The first value of the numeric parameter ``POINT:name``, checked.

    A parameter the file names but leaves empty, stores as text, or fills with a value out of
    range is ``error("POINT:name: expected ..., found ...")``.
    """
    values = point[name]
    kind = "an integer" if integer else "a number"
    if minimum is not None:
        kind += f" >= {minimum}"
    if len(values) == 0:
        raise error(f"POINT:{name}: expected {kind}, found no value")
    if isinstance(values, list):
        raise error(f"POINT:{name}: expected {kind}, found text {values[0][:20]!r}")
    value = float(values[0])
    if (not np.isfinite(value) or (integer and value != int(value))
            or (minimum is not None and value < minimum)):
        raise error(f"POINT:{name}: expected {kind}, found {value:g}")
    return value


def _points(raw, n_frames, n_points, is_float, scale, numbers):
    """(T, N, 3) float64 from the data section; NaN where the residual is negative."""
    if is_float:
        values = numbers.float32_array(raw).reshape(n_frames, -1)
    else:
        values = np.frombuffer(raw, dtype=f"{numbers.order}i2").astype(np.float64).reshape(n_frames, -1)
    values = values[:, : 4 * n_points].reshape(n_frames, n_points, 4)
    xyz = values[..., :3] * (1.0 if is_float else abs(scale))
    residual = values[..., 3]
    points = np.where((residual < 0)[..., None], np.nan, xyz)
    points[~np.isfinite(points).all(axis=2)] = np.nan
    return points


class _Numbers:
    """The file's numbers: byte order and float format (DEC floats are IEEE times 4, words swapped)."""

    def __init__(self, order, processor):
        self.order, self.dec = order, processor == "dec"

    def float32_array(self, raw):
        with np.errstate(all="ignore"):
            return self._float32_array(raw)

    def _float32_array(self, raw):
        if not self.dec:
            return np.frombuffer(raw, dtype=f"{self.order}f4").astype(np.float64)
        words = np.frombuffer(raw, dtype="<u2").reshape(-1, 2)[:, ::-1].copy()
        return words.view("<f4").reshape(-1).astype(np.float64) / 4.0

    def float32(self, raw):
        return float(self.float32_array(raw)[0])


def _parameters(data, start, numbers, error):
    """Group name -> {parameter name -> values}: char arrays as lists of strings, numbers as arrays."""
    n_blocks = data[start + 2]
    end = min(start + max(n_blocks, 1) * _BLOCK, len(data))
    pos = start + 4
    groups, names = {}, {}
    pending = []
    while pos + 2 <= end:
        length, ident = np.frombuffer(data[pos:pos + 2], dtype="i1")
        length = abs(int(length))
        if length == 0:
            break
        name_end = pos + 2 + length
        if name_end + 2 > end:
            raise error(f"parameter section: a record at byte {pos} runs past the section")
        name = data[pos + 2:name_end].decode("ascii", errors="replace").strip().upper()
        step = int(np.frombuffer(data[name_end:name_end + 2], dtype=f"{numbers.order}i2")[0])
        body = name_end + 2
        nxt = body - 2 + step
        if step == 0:
            nxt = end
        elif step < 0 or nxt > end:
            raise error(f"parameter {name!r}: offset to the next record {step} points outside the section")
        if ident < 0:
            names[-int(ident)] = name
            groups.setdefault(name, {})
        else:
            pending.append((int(ident), name, _values(data, body, nxt, name, numbers, error)))
        if nxt <= pos:
            break
        pos = nxt
    for ident, name, values in pending:
        group = names.get(ident)
        if group is not None:
            groups[group][name] = values
    return groups


def _values(data, pos, end, name, numbers, error):
    if pos + 2 > end:
        raise error(f"parameter {name!r}: its type and dimensions run past the record")
    size, n_dims = (int(v) for v in np.frombuffer(data[pos:pos + 2], dtype="i1"))
    if size not in (-1, 1, 2, 4) or not 0 <= n_dims <= 7:
        raise error(f"parameter {name!r}: expected element size -1, 1, 2 or 4 and at most 7 dimensions, "
                    f"found {size} and {n_dims}")
    dims = [int(v) for v in data[pos + 2:pos + 2 + n_dims]]
    if len(dims) != n_dims:
        raise error(f"parameter {name!r}: its dimensions run past the record")
    count = int(np.prod(dims)) if dims else 1
    body = pos + 2 + n_dims
    nbytes = count * abs(size)
    if body + nbytes > end:
        raise error(f"parameter {name!r}: {nbytes} bytes of data run past its record")
    raw = data[body:body + nbytes]
    if size == -1:
        if n_dims <= 1:
            return [raw.decode("latin-1").strip()]
        width = dims[0]
        if width == 0:
            return [""] * int(np.prod(dims[1:]))
        return [raw[i:i + width].decode("latin-1").strip() for i in range(0, len(raw), width)]
    if size == 4:
        return numbers.float32_array(raw)
    return np.frombuffer(raw, dtype=f"{numbers.order}{'i2' if size == 2 else 'u1'}").astype(np.float64)
