"""Epic's Live Link Face: its CSV takes and its UDP packets (version 6).

CSV (what the app records, one row per frame)::

    Timecode,BlendShapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,HeadPitch,HeadRoll,
        LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll
    00:00:00:01.000,61,0.062745,...

``Timecode`` is ``HH:MM:SS:FF.mmm`` (frame ``FF`` at the take's rate, ``.mmm`` thousandths of a
frame), ``BlendShapeCount`` 61, the 52 ARKit weights in [0, 1] under Live Link Face's names, then
the head's and each eye's yaw, pitch and roll in radians. The header tells such a file from a
talkinghead track (``time,<parameters>``): :func:`csv_kind`.

UDP (what the app streams to Unreal's Live Link, port 11111 by default), big-endian::

    uint8 version (6) | int32 n, n bytes: device id (UTF-8) | int32 n, n bytes: subject name |
    int32 frame, float32 subframe, int32 rate numerator, int32 rate denominator |
    uint8 count (61) | count float32: the 52 weights, then the 9 rotations of the CSV

Only the standard library and numpy are used (the runtime's layering rule).
"""

from __future__ import annotations

import csv
import io
import math
import re
import struct
from dataclasses import dataclass

import numpy as np

from runtime.atomic import atomic_path
from runtime.errors import InputError
from runtime.rigs.names import ARKIT, LIVELINK_EXTRA, livelink_name
from runtime.text import read_text

__all__ = ["LIVELINK_HEADER", "LIVELINK_PORT", "LiveLinkCapture", "LiveLinkFormatError", "LiveLinkPacket",
           "PACKET_VERSION", "csv_kind", "decode_packet", "encode_packet", "format_timecode", "parse_timecode",
           "read_livelink_csv", "write_livelink_csv"]

LIVELINK_HEADER = ("Timecode", "BlendShapeCount") + tuple(livelink_name(n) for n in ARKIT) + LIVELINK_EXTRA
LIVELINK_PORT = 11111
PACKET_VERSION = 6
_STANDARD_RATES = (24, 25, 30, 48, 50, 60, 120)
_TIMECODE = re.compile(r"^(\d{1,3}):(\d{2}):(\d{2})[:;](\d{1,3})(?:\.(\d{1,3}))?$")
# A weight a hair outside [0, 1] is float noise of the app; more is not an ARKit weight.
_WEIGHT_SLACK = 1e-3


class LiveLinkFormatError(InputError):
    """A Live Link Face CSV or packet that cannot be read; the message names file, line and field."""


@dataclass
class LiveLinkCapture:
    """A Live Link Face take.

    Attributes
    ----------
    times : (N,) float64, seconds from the first frame, strictly increasing
    weights : (N, 52) float64 in [0, 1], columns in :data:`runtime.rigs.names.ARKIT` order
    head : (N, 3) float64, radians: yaw (about +y), pitch (about +x), roll (about +z)
    eyes : (N, 6) float64, radians: left yaw, pitch, roll, right yaw, pitch, roll
    fps : float, the timecode's frame rate
    """

    times: np.ndarray
    weights: np.ndarray
    head: np.ndarray
    eyes: np.ndarray
    fps: float = 30.0

    @property
    def n_frames(self):
        return int(len(self.times))


def csv_kind(path, header):
    """``'track'`` for a talkinghead track's header, ``'livelink'`` for Live Link Face's.

    Parameters
    ----------
    path : str or Path, for the message
    header : list of str, the first non-blank line's fields

    Raises
    ------
    LiveLinkFormatError
        A header that is neither, naming what was found.
    """
    fields = [f.strip() for f in header]
    if fields and fields[0] == "time":
        return "track"
    if fields[:2] == ["Timecode", "BlendShapeCount"]:
        return "livelink"
    shown = ",".join(fields)[:60]
    raise LiveLinkFormatError(f"{path}, line 1: expected a header 'time,<parameter names...>' (a track) or "
                              f"'Timecode,BlendShapeCount,EyeBlinkLeft,...' (Live Link Face), found {shown!r}")


def parse_timecode(text):
    """``HH:MM:SS:FF.mmm`` -> (seconds of the whole part, frame + fraction of a frame); None if not one."""
    m = _TIMECODE.match(text.strip())
    if m is None:
        return None
    h, mi, s, ff, sub = m.groups()
    if int(mi) > 59 or int(s) > 59:
        return None
    fraction = int(sub.ljust(3, "0")) / 1000.0 if sub else 0.0
    return 3600 * int(h) + 60 * int(mi) + int(s), int(ff) + fraction


def format_timecode(t, fps):
    """Seconds -> ``HH:MM:SS:FF.mmm`` at ``fps`` frames per second (``.mmm``: thousandths of a frame)."""
    frames = t * fps
    whole = int(math.floor(frames + 1e-9))
    sub = int(round((frames - whole) * 1000.0))
    if sub >= 1000:
        whole, sub = whole + 1, 0
    rate = int(round(fps))
    seconds, ff = divmod(whole, rate)
    h, rest = divmod(seconds, 3600)
    mi, s = divmod(rest, 60)
    return f"{h:02d}:{mi:02d}:{s:02d}:{ff:02d}.{sub:03d}"


def read_livelink_csv(path, *, fps=None):
    """Read a Live Link Face CSV take.

    Parameters
    ----------
    path : str or Path
    fps : float, optional
        The take's frame rate (the CSV does not say it). Default: for a take that passes a
        whole second, the smallest standard rate (24, 25, 30, 48, 50, 60, 120) above every frame
        number its timecodes hold; a shorter take reads at 60, Live Link Face's own rate.

    Returns
    -------
    LiveLinkCapture

    Raises
    ------
    LiveLinkFormatError
        A header without the 52 ARKit columns, a bad timecode, a field that is not a finite
        number, a weight outside [0, 1], a row of the wrong length, times that do not increase.
    """
    text = read_text(path, lambda where, message: LiveLinkFormatError(f"{where}: {message}"), newline="")
    reader = csv.reader(io.StringIO(text))
    header, rows = None, []
    try:
        for fields in reader:
            if not fields or all(not f.strip() for f in fields):
                continue
            fields = [f.strip() for f in fields]
            if header is None:
                header = fields
                if csv_kind(path, header) != "livelink":
                    raise LiveLinkFormatError(f"{path}, line {reader.line_num}: expected Live Link Face's header "
                                              f"'Timecode,BlendShapeCount,...', found {','.join(fields)[:60]!r}")
                continue
            rows.append((reader.line_num, fields))
    except csv.Error as exc:
        raise LiveLinkFormatError(f"{path}, line {reader.line_num}: unreadable CSV ({exc})") from None
    if header is None:
        raise LiveLinkFormatError(f"{path}: expected Live Link Face's header 'Timecode,BlendShapeCount,...', found an empty file")
    # A trailing comma (some exporters) makes one empty last column.
    while header and header[-1] == "":
        header.pop()
    index = {}
    for j, name in enumerate(header[2:], start=2):
        if name in index:
            raise LiveLinkFormatError(f"{path}, line 1, column {name!r}: expected each curve once, found it twice")
        index[name] = j
    wanted = LIVELINK_HEADER[2:]
    missing = [n for n in wanted[:52] if n not in index]
    if missing:
        raise LiveLinkFormatError(f"{path}, line 1: expected the 52 ARKit columns of Live Link Face, "
                                  f"found no {', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}")
    if not rows:
        raise LiveLinkFormatError(f"{path}: expected at least one frame after the header, found none")
    values = np.zeros((len(rows), len(wanted)))
    stamps = []
    for i, (line, fields) in enumerate(rows):
        while len(fields) > len(header) and fields[-1] == "":
            fields.pop()
        if len(fields) != len(header):
            raise LiveLinkFormatError(f"{path}, line {line}: expected {len(header)} fields (as in the header), "
                                      f"found {len(fields)}")
        stamp = parse_timecode(fields[0])
        if stamp is None:
            raise LiveLinkFormatError(f"{path}, line {line}, column 'Timecode': expected HH:MM:SS:FF.mmm, "
                                      f"found {fields[0]!r}")
        stamps.append((line, stamp))
        for k, name in enumerate(wanted):
            if name not in index:
                continue
            field = fields[index[name]]
            try:
                value = float(field)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise LiveLinkFormatError(f"{path}, line {line}, column {name!r}: expected a finite number, found {field!r}")
            if k < 52 and not -_WEIGHT_SLACK <= value <= 1 + _WEIGHT_SLACK:
                raise LiveLinkFormatError(f"{path}, line {line}, column {name!r}: expected a weight in [0, 1], "
                                          f"found {field!r}")
            values[i, k] = value
    if fps is None:
        top = max(frame for _, (_, frame) in stamps)
        if len({whole for _, (whole, _) in stamps}) > 1:
            fps = next((r for r in _STANDARD_RATES if r > top), int(math.floor(top)) + 1)
        else:
            fps = max(60, int(math.floor(top)) + 1)
    # Relative to the first frame before dividing, so times keep their precision at any hour.
    first_whole, first_frame = stamps[0][1]
    times = np.array([(whole - first_whole) + (frame - first_frame) / fps for _, (whole, frame) in stamps])
    for i in range(1, len(times)):
        if not times[i] > times[i - 1]:
            raise LiveLinkFormatError(f"{path}, line {stamps[i][0]}, column 'Timecode': expected a time after the "
                                      f"previous frame's, found {rows[i][1][0]!r}")
    return LiveLinkCapture(times=times, weights=np.clip(values[:, :52], 0.0, 1.0), head=values[:, 52:55].copy(),
                           eyes=values[:, 55:61].copy(), fps=float(fps))


def write_livelink_csv(capture, path):
    """Write a :class:`LiveLinkCapture` as Live Link Face's CSV, atomically (6 decimals, as the app)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(LIVELINK_HEADER)
    rows = np.concatenate([np.clip(capture.weights, 0.0, 1.0), capture.head, capture.eyes], axis=1)
    for t, row in zip(np.asarray(capture.times, dtype=np.float64), rows):
        writer.writerow([format_timecode(float(t), capture.fps), 61] + [f"{v:.6f}" for v in row])
    with atomic_path(path, suffix=".tmp") as tmp:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            f.write(buf.getvalue())


@dataclass
class LiveLinkPacket:
    """One Live Link Face UDP packet.

    Attributes
    ----------
    device_id, subject : str
    frame : int, subframe : float, the frame time at ``rate`` = numerator / denominator
    values : (61,) float32: the 52 ARKit weights (ARKIT order), head yaw/pitch/roll, left and
        right eye yaw/pitch/roll (radians)
    """

    device_id: str
    subject: str
    frame: int
    subframe: float
    rate: tuple
    values: np.ndarray


def _string(text):
    data = text.encode("utf-8")
    return struct.pack(">i", len(data)) + data


def encode_packet(packet):
    """The bytes of a :class:`LiveLinkPacket` (version 6, big-endian)."""
    values = np.asarray(packet.values, dtype=">f4").ravel()
    if values.shape != (61,):
        raise ValueError(f"a Live Link Face packet carries 61 values, got {values.shape}")
    return (struct.pack(">B", PACKET_VERSION) + _string(packet.device_id) + _string(packet.subject)
            + struct.pack(">ifii", int(packet.frame), float(packet.subframe), int(packet.rate[0]), int(packet.rate[1]))
            + struct.pack(">B", 61) + values.tobytes())


def decode_packet(data, *, where="packet"):
    """A :class:`LiveLinkPacket` from bytes; :class:`LiveLinkFormatError` for anything else."""
    data = bytes(data)
    at = 0

    def take(n, field):
        nonlocal at
        if at + n > len(data):
            raise LiveLinkFormatError(f"{where}: {field}: expected {n} more bytes, found {len(data) - at}")
        chunk = data[at:at + n]
        at += n
        return chunk

    version = take(1, "version")[0]
    if version != PACKET_VERSION:
        raise LiveLinkFormatError(f"{where}: version: expected {PACKET_VERSION}, found {version}")
    strings = []
    for field in ("device id", "subject name"):
        (n,) = struct.unpack(">i", take(4, f"{field} length"))
        if not 0 <= n <= 1024:
            raise LiveLinkFormatError(f"{where}: {field} length: expected 0 to 1024, found {n}")
        try:
            strings.append(take(n, field).decode("utf-8"))
        except UnicodeDecodeError:
            raise LiveLinkFormatError(f"{where}: {field}: expected UTF-8, found other bytes") from None
    frame, subframe, numerator, denominator = struct.unpack(">ifii", take(16, "frame time"))
    count = take(1, "value count")[0]
    if count != 61:
        raise LiveLinkFormatError(f"{where}: value count: expected 61, found {count}")
    values = np.frombuffer(take(4 * count, "values"), dtype=">f4").astype(np.float32)
    if at != len(data):
        raise LiveLinkFormatError(f"{where}: length: expected {at} bytes, found {len(data)}")
    return LiveLinkPacket(strings[0], strings[1], frame, subframe, (numerator, denominator), values)
