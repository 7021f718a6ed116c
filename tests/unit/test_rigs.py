"""runtime.rigs: the name sets, Live Link Face's CSV and UDP packets, bounded least squares."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from runtime.errors import InputError
from runtime.rigs import livelink as llf
from runtime.rigs.names import (
    ARKIT,
    OCULUS_VISEMES,
    VRM_PRESETS,
    arkit_name,
    canonical_names,
    facecap_name,
    livelink_name,
    scheme_of,
)
from runtime.rigs.solve import bounded_least_squares


def test_arkit_has_52_names_in_live_link_order():
    assert len(ARKIT) == len(set(ARKIT)) == 52
    assert ARKIT[0] == "eyeBlinkLeft" and ARKIT[17] == "jawOpen" and ARKIT[-1] == "tongueOut"


@pytest.mark.parametrize("spelling", ["eyeBlinkLeft", "EyeBlinkLeft", "eyeBlink_L"])
def test_three_spellings_of_one_arkit_name(spelling):
    assert arkit_name(spelling) == "eyeBlinkLeft"


def test_spellings_round_trip_and_unknown_names():
    for name in ARKIT:
        assert arkit_name(livelink_name(name)) == name == arkit_name(facecap_name(name))
    assert facecap_name("mouthSmileRight") == "mouthSmile_R" and livelink_name("jawOpen") == "JawOpen"
    assert arkit_name("blink") is None


def test_scheme_of_names():
    assert scheme_of([facecap_name(n) for n in ARKIT]) == "arkit"
    assert scheme_of(["viseme_" + v for v in OCULUS_VISEMES]) == "oculus"
    assert scheme_of(OCULUS_VISEMES) == "oculus"
    assert scheme_of(list(VRM_PRESETS) + ["blink"]) == "vrm"
    assert scheme_of(["smile", "frown"]) == "custom"
    assert canonical_names(["viseme_PP", "other"], "oculus") == ["PP", "other"]


def _capture(n=4, fps=30.0):
    rng = np.random.default_rng(1)
    return llf.LiveLinkCapture(times=np.arange(n) / fps, weights=rng.uniform(0, 1, (n, 52)),
                               head=rng.normal(0, 0.1, (n, 3)), eyes=rng.normal(0, 0.1, (n, 6)), fps=fps)


def test_timecodes():
    assert llf.format_timecode(0.0, 30) == "00:00:00:00.000"
    assert llf.format_timecode(61.5, 30) == "00:01:01:15.000"
    assert llf.format_timecode(1 / 60, 30) == "00:00:00:00.500"
    assert llf.parse_timecode("01:02:03:04.500") == (3723, 4.5)
    assert llf.parse_timecode("1:2:3") is None


def test_csv_round_trip_in_live_link_layout(tmp_path):
    capture = _capture(75)
    path = tmp_path / "take.csv"
    llf.write_livelink_csv(capture, path)
    lines = path.read_text().splitlines()
    assert lines[0].split(",")[:4] == ["Timecode", "BlendShapeCount", "EyeBlinkLeft", "EyeLookDownLeft"]
    assert lines[0].split(",")[-9:] == ["HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch",
                                        "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll"]
    assert len(lines[0].split(",")) == 63 and lines[31].startswith("00:00:01:00.000,61,")
    back = llf.read_livelink_csv(path)
    assert back.fps == 30 and back.n_frames == 75
    np.testing.assert_allclose(back.times, capture.times, atol=1e-9)
    np.testing.assert_allclose(back.weights, capture.weights, atol=5e-7)
    np.testing.assert_allclose(back.head, capture.head, atol=5e-7)


def test_columns_in_another_order_and_without_eye_curves(tmp_path):
    names = [livelink_name(n) for n in ARKIT][::-1]
    row = ",".join(f"{(k % 10) / 10}" for k in range(52))
    path = tmp_path / "take.csv"
    path.write_text("Timecode,BlendShapeCount," + ",".join(names) + "\n"
                    f"10:00:00:00.000,52,{row}\n10:00:00:01.000,52,{row}\n")
    back = llf.read_livelink_csv(path, fps=60)
    assert back.weights[0, ARKIT.index("tongueOut")] == 0.0 and back.weights[0, ARKIT.index("eyeBlinkLeft")] == 0.1
    assert back.times.tolist() == [0.0, 1 / 60] and not back.eyes.any()


@pytest.mark.parametrize("header, row, message", [
    ("time,jaw_open", "0,1", r"expected Live Link Face's header"),
    ("Timecode,BlendShapeCount,EyeBlinkLeft", "00:00:00:00.000,1,0.5", r"expected the 52 ARKit columns.*found no EyeLookDownLeft"),
    (None, "00:00:00:00.000,61," + ",".join(["0.1"] * 61), None),
])
def test_bad_live_link_csv(tmp_path, header, row, message):
    path = tmp_path / "bad.csv"
    full = ",".join(llf.LIVELINK_HEADER)
    path.write_text(f"{header or full}\n{row}\n")
    if message is None:
        assert llf.read_livelink_csv(path).n_frames == 1
        return
    with pytest.raises(llf.LiveLinkFormatError, match=message):
        llf.read_livelink_csv(path)


@pytest.mark.parametrize("edit, message", [
    (lambda f: f.__setitem__(0, "00:00:61:00.000"), r"line 3, column 'Timecode': expected HH:MM:SS:FF.mmm"),
    (lambda f: f.__setitem__(5, "1.5"), r"line 3, column 'EyeLookOutLeft': expected a weight in \[0, 1\], found '1.5'"),
    (lambda f: f.__setitem__(60, "nan"), r"line 3, column 'RightEyeYaw': expected a finite number"),
    (lambda f: f.pop(), r"line 3: expected 63 fields"),
    (lambda f: f.__setitem__(0, "00:00:00:00.000"), r"line 3, column 'Timecode': expected a time after the previous"),
])
def test_bad_live_link_rows_name_line_and_column(tmp_path, edit, message):
    path = tmp_path / "bad.csv"
    llf.write_livelink_csv(_capture(2), path)
    lines = path.read_text().splitlines()
    fields = lines[2].split(",")
    edit(fields)
    lines[2] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(llf.LiveLinkFormatError, match=message) as info:
        llf.read_livelink_csv(path)
    assert isinstance(info.value, InputError) and str(path) in str(info.value)


def test_header_kinds():
    assert llf.csv_kind("a.csv", ["time", "jaw_open"]) == "track"
    assert llf.csv_kind("a.csv", ["Timecode", "BlendShapeCount", "EyeBlinkLeft"]) == "livelink"
    with pytest.raises(llf.LiveLinkFormatError, match=r"a\.csv, line 1: expected a header 'time,<parameter names...>' "
                                                      r"\(a track\) or 'Timecode,BlendShapeCount,.*found 'frame,value'"):
        llf.csv_kind("a.csv", ["frame", "value"])


def test_udp_packet_is_unreals_version_6_layout():
    values = np.arange(61, dtype=np.float32) / 61
    packet = llf.LiveLinkPacket("$device", "iPhone", 120, 0.5, (60, 1), values)
    data = llf.encode_packet(packet)
    # uint8 6 | int32 7 "$device" | int32 6 "iPhone" | frame time | uint8 61 | 61 big-endian floats
    assert data[0] == 6 and data[1:5] == struct.pack(">i", 7) and data[5:12] == b"$device"
    assert data[12:16] == struct.pack(">i", 6) and data[16:22] == b"iPhone"
    assert struct.unpack(">ifii", data[22:38]) == (120, 0.5, 60, 1) and data[38] == 61
    assert len(data) == 39 + 61 * 4
    np.testing.assert_array_equal(np.frombuffer(data[39:], ">f4"), values)
    back = llf.decode_packet(data)
    assert (back.device_id, back.subject, back.frame, back.subframe, back.rate) == ("$device", "iPhone", 120, 0.5, (60, 1))
    np.testing.assert_array_equal(back.values, values)


@pytest.mark.parametrize("cut, message", [
    (lambda d: b"\x05" + d[1:], r"version: expected 6, found 5"),
    (lambda d: d[:20], r"frame time: expected 16 more bytes, found 8"),
    (lambda d: d + b"\0", r"length: expected 273 bytes, found 274"),
    (lambda d: d[:28] + b"\x34" + d[29:], r"value count: expected 61, found 52"),
])
def test_bad_packets(cut, message):
    data = llf.encode_packet(llf.LiveLinkPacket("$d", "s", 0, 0.0, (30, 1), np.zeros(61)))
    with pytest.raises(llf.LiveLinkFormatError, match=message):
        llf.decode_packet(cut(data))


def test_bounded_least_squares_matches_the_box_optimum():
    rng = np.random.default_rng(0)
    for _ in range(50):
        d = rng.normal(size=(40, 8)) * rng.uniform(0.05, 3, 8)
        y = rng.normal(size=40) * 2
        w = bounded_least_squares(d.T @ d, d.T @ y)
        assert w.min() >= 0 and w.max() <= 1
        grad = d.T @ (d @ w - y)
        # KKT: zero gradient inside the box, pushing outward at a bound
        inside = (w > 1e-9) & (w < 1 - 1e-9)
        assert np.abs(grad[inside]).max(initial=0) < 1e-8
        assert (grad[w <= 1e-9] >= -1e-8).all() and (grad[w >= 1 - 1e-9] <= 1e-8).all()


def test_bounded_least_squares_inside_the_box_is_plain_least_squares():
    g = np.array([[2.0, 0.5], [0.5, 1.0]])
    w = np.array([0.3, 0.6])
    np.testing.assert_allclose(bounded_least_squares(g, g @ w), w, atol=1e-12)
    np.testing.assert_allclose(bounded_least_squares(g, g @ np.array([2.0, -1.0])), [1.0, 0.0], atol=1e-12)


def test_a_warm_start_gives_the_same_answer():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(60, 12))
    g = d.T @ d
    for _ in range(30):
        y1, y2 = rng.normal(size=60), rng.normal(size=60)
        first = bounded_least_squares(g, d.T @ y1)
        np.testing.assert_allclose(bounded_least_squares(g, d.T @ (y1 + 0.1 * y2), start=first),
                                   bounded_least_squares(g, d.T @ (y1 + 0.1 * y2)), atol=1e-9)
        np.testing.assert_allclose(bounded_least_squares(g, d.T @ y2, start=first), bounded_least_squares(g, d.T @ y2),
                                   atol=1e-9)
