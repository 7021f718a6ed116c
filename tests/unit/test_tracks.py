"""Tracks: file formats with their errors, resampling and clamping, against known answers."""

import json
import math
import warnings

import numpy as np
import pytest

from runtime.package import PARAMETER_NAMES
from runtime.tracks import (
    ClampWarning,
    Track,
    TrackFormatError,
    clamp,
    frame_times,
    read_track,
    resample,
    write_track,
)


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _random_track(seed=0, n=17):
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.01, 0.2, n))
    return Track(times, rng.normal(0, 1.3, (n, len(PARAMETER_NAMES))), PARAMETER_NAMES)


# ---------------------------------------------------------------------------------------- CSV


@pytest.mark.parametrize("suffix", [".csv", ".json"])
def test_round_trip_is_exact(tmp_path, suffix):
    track = _random_track()
    path = tmp_path / f"t{suffix}"
    write_track(track, path)
    back = read_track(path)
    assert back.parameters == PARAMETER_NAMES
    np.testing.assert_array_equal(back.times, track.times)
    np.testing.assert_array_equal(back.values, track.values)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind


def test_missing_parameters_are_zero_and_columns_follow_known_order(tmp_path):
    path = _write(tmp_path, "t.csv", "time,lip_open,jaw_open\n0,1.5,2\n0.5, -1 ,0.25\n")
    track = read_track(path)
    assert track.parameters == PARAMETER_NAMES
    np.testing.assert_array_equal(track.times, [0.0, 0.5])
    expected = np.zeros((2, 6))
    expected[:, PARAMETER_NAMES.index("jaw_open")] = [2, 0.25]
    expected[:, PARAMETER_NAMES.index("lip_open")] = [1.5, -1]
    np.testing.assert_array_equal(track.values, expected)


def test_blank_and_comment_lines_are_skipped_and_line_numbers_stay_physical(tmp_path):
    path = _write(tmp_path, "t.csv", "# made by hand\ntime,jaw_open\n\n0,1\n# note\n0,2\n")
    with pytest.raises(TrackFormatError) as err:
        read_track(path)
    assert err.value.line == 6


def test_unknown_column_is_named(tmp_path):
    path = _write(tmp_path, "t.csv", "time,jaw_open,tongue_tip\n0,1,2\n")
    with pytest.raises(TrackFormatError, match="tongue_tip") as err:
        read_track(path)
    assert err.value.line == 1 and err.value.column == "tongue_tip"
    assert str(path) in str(err.value)


def test_crlf_and_byte_order_mark_are_accepted(tmp_path):
    path = tmp_path / "t.csv"
    path.write_bytes(b"\xef\xbb\xbftime,larynx\r\n0,1\r\n1,2\r\n")
    np.testing.assert_array_equal(read_track(path).column("larynx"), [1, 2])


def test_custom_parameter_set(tmp_path):
    path = _write(tmp_path, "t.csv", "time,a\n0,1\n1,3\n")
    track = read_track(path, parameters=("b", "a"))
    assert track.parameters == ("b", "a")
    np.testing.assert_array_equal(track.values, [[0, 1], [0, 3]])


def test_header_must_start_with_time(tmp_path):
    path = _write(tmp_path, "t.csv", "t,jaw_open\n0,1\n")
    with pytest.raises(TrackFormatError, match="'time'"):
        read_track(path)


def test_repeated_column_is_an_error(tmp_path):
    path = _write(tmp_path, "t.csv", "time,jaw_open,jaw_open\n0,1,2\n")
    with pytest.raises(TrackFormatError, match="twice"):
        read_track(path)


@pytest.mark.parametrize("bad", ["nan", "inf", "-Infinity"])
def test_non_finite_value_names_line_and_column(tmp_path, bad):
    path = _write(tmp_path, "t.csv", f"time,jaw_open,lip_open\n0,0,0\n0.04,0.5,{bad}\n")
    with pytest.raises(TrackFormatError, match="line 3") as err:
        read_track(path)
    assert err.value.line == 3 and err.value.column == "lip_open"
    assert bad in str(err.value)


@pytest.mark.parametrize("times, line", [("0,0.1,0.1", 4), ("0,0.2,0.1", 4), ("0.3,0.2,0.4", 3)])
def test_non_increasing_time_names_line(tmp_path, times, line):
    rows = "".join(f"{t},0\n" for t in times.split(","))
    path = _write(tmp_path, "t.csv", "time,jaw_open\n" + rows)
    with pytest.raises(TrackFormatError, match="increase") as err:
        read_track(path)
    assert err.value.line == line and err.value.column == "time"


def test_negative_time_is_an_error(tmp_path):
    path = _write(tmp_path, "t.csv", "time,jaw_open\n-0.1,0\n0,0\n")
    with pytest.raises(TrackFormatError, match=">= 0") as err:
        read_track(path)
    assert err.value.line == 2


def test_wrong_number_of_fields_names_line(tmp_path):
    path = _write(tmp_path, "t.csv", "time,jaw_open,lip_open\n0,0,0\n0.04,1\n")
    with pytest.raises(TrackFormatError, match="expected 3 fields.*found 2") as err:
        read_track(path)
    assert err.value.line == 3


def test_non_number_names_line_and_column(tmp_path):
    path = _write(tmp_path, "t.csv", "time,jaw_open,lip_open\n0,0,0\n0.04,1,wide\n")
    with pytest.raises(TrackFormatError, match="'wide'") as err:
        read_track(path)
    assert (err.value.line, err.value.column) == (3, "lip_open")


def test_header_only_and_empty_file_are_errors(tmp_path):
    with pytest.raises(TrackFormatError, match="at least one sample"):
        read_track(_write(tmp_path, "a.csv", "time,jaw_open\n"))
    with pytest.raises(TrackFormatError, match="header"):
        read_track(_write(tmp_path, "b.csv", ""))


def test_unsupported_extension(tmp_path):
    with pytest.raises(TrackFormatError, match=r"\.txt"):
        read_track(_write(tmp_path, "t.txt", "time\n0\n"))


# --------------------------------------------------------------------------------------- JSON


def test_json_fps_variant(tmp_path):
    doc = {"fps": 25, "parameters": ["lip_round", "jaw_open"], "frames": [[1, 2], [3, 4], [5, 6]]}
    track = read_track(_write(tmp_path, "t.json", json.dumps(doc)))
    np.testing.assert_allclose(track.times, [0.0, 0.04, 0.08], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(track.column("lip_round"), [1, 3, 5])
    np.testing.assert_array_equal(track.column("jaw_open"), [2, 4, 6])
    np.testing.assert_array_equal(track.column("larynx"), [0, 0, 0])


def test_json_fps_variant_with_start(tmp_path):
    doc = {"fps": 10, "start": 1.0, "parameters": ["larynx"], "frames": [[1], [2]]}
    track = read_track(_write(tmp_path, "t.json", json.dumps(doc)))
    np.testing.assert_allclose(track.times, [1.0, 1.1])


def test_json_times_variant(tmp_path):
    doc = {"times": [0, 0.5, 2], "parameters": ["jaw_advance"], "frames": [[0.1], [0.2], [0.3]]}
    track = read_track(_write(tmp_path, "t.json", json.dumps(doc)))
    np.testing.assert_array_equal(track.times, [0, 0.5, 2])
    np.testing.assert_array_equal(track.column("jaw_advance"), [0.1, 0.2, 0.3])


@pytest.mark.parametrize(
    "doc, match",
    [
        ({"fps": 25, "times": [0], "parameters": [], "frames": [[]]}, "exactly one"),
        ({"parameters": ["jaw_open"], "frames": [[1]]}, "exactly one"),
        ({"fps": 0, "parameters": ["jaw_open"], "frames": [[1]]}, "'fps'"),
        ({"fps": 25, "parameters": ["jaw_open", "nose"], "frames": [[1, 2]]}, "'nose'"),
        ({"fps": 25, "parameters": ["jaw_open"], "frames": [[1], [1, 2]]}, r"frames\[1\]"),
        ({"fps": 25, "parameters": ["jaw_open"], "frames": [[1], ["x"]]}, r"frames\[1\]\[0\]"),
        ({"fps": 25, "parameters": ["jaw_open"], "frames": [[1], [True]]}, r"frames\[1\]\[0\]"),
        ({"times": [0, 0], "parameters": ["jaw_open"], "frames": [[1], [2]]}, r"times\[1\].*increase"),
        ({"times": [0], "parameters": ["jaw_open"], "frames": [[1], [2]]}, "one per frame"),
        ({"fps": 25, "parameters": ["jaw_open"], "frames": [[1]], "fsp": 3}, "'fsp'"),
    ],
)
def test_json_errors_name_the_field(tmp_path, doc, match):
    with pytest.raises(TrackFormatError, match=match):
        read_track(_write(tmp_path, "t.json", json.dumps(doc)))


def test_json_nan_is_an_error_naming_the_frame(tmp_path):
    # Python's json accepts the NaN literal; the track reader must not.
    text = '{"fps": 25, "parameters": ["jaw_open", "lip_open"], "frames": [[0, 0], [0, NaN]]}'
    with pytest.raises(TrackFormatError, match=r"frames\[1\]\[1\].*lip_open.*nan") as err:
        read_track(_write(tmp_path, "t.json", text))
    assert err.value.column == "frames[1][1]"


def test_invalid_json_names_line(tmp_path):
    with pytest.raises(TrackFormatError) as err:
        read_track(_write(tmp_path, "t.json", '{"fps": 25,\n "frames": [[1],,]}'))
    assert err.value.line == 2


# ------------------------------------------------------------------------------ Track object


def test_track_rejects_nan_and_unordered_times():
    with pytest.raises(ValueError, match="finite"):
        Track([0, 1], [[0.0], [np.nan]], ("jaw_open",))
    with pytest.raises(ValueError, match="increase"):
        Track([0, 1, 1], np.zeros((3, 1)), ("jaw_open",))


def test_with_parameters_reorders_fills_and_refuses_to_drop():
    track = Track([0, 1], [[1, 2], [3, 4]], ("lip_open", "jaw_open"))
    out = track.with_parameters(("jaw_open", "larynx", "lip_open"))
    np.testing.assert_array_equal(out.values, [[2, 0, 1], [4, 0, 3]])
    with pytest.raises(ValueError, match="lip_open"):
        track.with_parameters(("jaw_open",))


# ------------------------------------------------------------------------------- Resampling


def test_frame_times_count():
    assert frame_times(4.0, 25).size == 101
    assert frame_times(0.999, 25).size == 25
    np.testing.assert_allclose(frame_times(0.1, 10), [0, 0.1])


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_resample_is_exact_on_linear_data(method):
    rng = np.random.default_rng(1)
    times = np.concatenate([[0.0], np.sort(rng.uniform(0.05, 2.95, 12)), [3.0]])
    slope, offset = rng.normal(size=6), rng.normal(size=6)
    track = Track(times, offset + np.outer(times, slope), PARAMETER_NAMES)
    out = resample(track, 25, method=method)
    assert out.n_samples == 76
    np.testing.assert_allclose(out.values, offset + np.outer(out.times, slope), atol=1e-12)


def test_resample_holds_values_outside_the_track():
    track = Track([0.5, 1.0], [[1.0], [3.0]], ("jaw_open",))
    for method in ("linear", "cubic"):
        out = resample(track, 10, method=method, duration=1.5)
        np.testing.assert_allclose(
            out.values[:, 0], [1, 1, 1, 1, 1, 1, 1.4, 1.8, 2.2, 2.6, 3, 3, 3, 3, 3, 3], atol=1e-12
        )


def test_resample_single_sample_is_constant():
    out = resample(Track([0.0], [[2.0, -1.0]], ("a", "b")), 25, duration=1.0, method="cubic")
    assert out.n_samples == 26
    np.testing.assert_array_equal(out.values, np.tile([2.0, -1.0], (26, 1)))


def test_cubic_does_not_overshoot_steps():
    # Steps up and down with plateaus and uneven spacing: a natural spline would ring.
    times = np.array([0.0, 0.1, 0.15, 0.5, 0.55, 0.6, 1.2, 1.3, 2.0])
    y = np.array([0.0, 0.0, 2.0, 2.0, -1.0, -1.0, -1.0, 3.0, 3.0])
    track = Track(times, y[:, None], ("jaw_open",))
    out = resample(track, 1000, method="cubic").values[:, 0]
    x = frame_times(2.0, 1000)
    # On each interval the curve stays between the two knot values.
    for i in range(len(times) - 1):
        inside = (x >= times[i]) & (x <= times[i + 1])
        lo, hi = sorted((y[i], y[i + 1]))
        assert out[inside].min() >= lo - 1e-12 and out[inside].max() <= hi + 1e-12
    # It is smoother than linear (not just linear): some value differs from the linear one.
    linear = resample(track, 1000, method="linear").values[:, 0]
    assert np.abs(out - linear).max() > 0.05


def test_cubic_is_monotone_on_monotone_data():
    rng = np.random.default_rng(2)
    times = np.cumsum(rng.uniform(0.01, 0.5, 30))
    y = np.cumsum(rng.exponential(1.0, (30, 3)) * (rng.uniform(size=(30, 3)) < 0.6), axis=0)
    out = resample(Track(times, y, ("a", "b", "c")), 500, method="cubic")
    inside = out.times >= times[0]
    assert np.all(np.diff(out.values[inside], axis=0) >= -1e-12)


def test_cubic_passes_through_knots():
    rng = np.random.default_rng(3)
    times = np.arange(20) * 0.04  # knots on the frame grid
    y = rng.normal(size=(20, 6))
    out = resample(Track(times, y, PARAMETER_NAMES), 25, method="cubic")
    np.testing.assert_allclose(out.values, y, atol=1e-12)
    # and between knots it is not piecewise linear
    fine = resample(Track(times, y, PARAMETER_NAMES), 100, method="cubic")
    linear = resample(Track(times, y, PARAMETER_NAMES), 100, method="linear")
    assert np.abs(fine.values - linear.values).max() > 1e-3


def test_cubic_has_continuous_slope_on_smooth_data():
    times = np.linspace(0, 2 * math.pi, 40)
    track = Track(times, np.sin(times)[:, None], ("a",))
    out = resample(track, 200, method="cubic")
    np.testing.assert_allclose(out.values[:, 0], np.sin(out.times), atol=2e-3)


def test_resample_rejects_bad_arguments():
    track = _random_track()
    with pytest.raises(ValueError, match="method"):
        resample(track, 25, method="spline")
    with pytest.raises(ValueError, match="fps"):
        resample(track, 0)


# --------------------------------------------------------------------------------- Clamping


def test_clamp_counts_and_warns_once():
    values = np.array([[-4.0, 0.0], [0.5, 3.5], [2.0, 9.0], [-3.0, 3.0]])
    track = Track([0, 1, 2, 3], values, ("jaw_open", "lip_open"))
    with pytest.warns(ClampWarning, match=r"clamped 3 of 8.*jaw_open 1, lip_open 2") as record:
        out, n = clamp(track, -3.0, 3.0)
    assert n == 3 and len(record) == 1
    np.testing.assert_array_equal(out.values, [[-3, 0], [0.5, 3], [2, 3], [-3, 3]])


def test_clamp_per_parameter_bounds_and_silent_mode():
    track = Track([0, 1], [[1.0, 1.0], [-1.0, -1.0]], ("a", "b"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out, n = clamp(track, [-2.0, -0.5], [0.5, 2.0], warn=False)
    assert n == 2
    np.testing.assert_array_equal(out.values, [[0.5, 1.0], [-1.0, -0.5]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, n = clamp(track, -3, 3)  # nothing to clamp: no warning
    assert n == 0


# ----------------------------------------------------------------------- Tracks on packages


class _Speaker:
    """What map_to_package reads of a package: its parameter names and its name."""

    def __init__(self, names, speaker="five"):
        self.parameter_names = tuple(names)
        self.speaker = speaker


def test_a_standard_channel_the_speaker_lacks_is_left_out_with_one_note(tmp_path):
    from runtime.parameters import ParameterWarning
    from runtime.tracks import map_to_package

    path = _write(tmp_path, "t.csv", "time,jaw_open,larynx,lip_open\n0,1,2,3\n0.5,4,5,6\n")
    five = _Speaker(PARAMETER_NAMES[:5], "facecap-session")
    track = read_track(path, parameters=five.parameter_names)
    assert track.parameters == PARAMETER_NAMES[:5] + ("larynx",)  # read as in the file
    with pytest.warns(ParameterWarning) as record:
        mapped = map_to_package(track, five)
    assert [str(w.message) for w in record] == ["larynx: not a parameter of speaker 'facecap-session'; ignored"]
    assert mapped.parameters == PARAMETER_NAMES[:5]
    np.testing.assert_array_equal(mapped.values, [[1, 0, 3, 0, 0], [4, 0, 6, 0, 0]])


def test_strict_refuses_what_the_lenient_mapping_ignores(tmp_path):
    from runtime.parameters import ParameterError
    from runtime.tracks import map_to_package, read_any_track

    path = _write(tmp_path, "t.csv", "time,jaw_open,larynx\n0,1,2\n")
    five = _Speaker(PARAMETER_NAMES[:5])
    with pytest.raises(ParameterError, match="t.csv: 'larynx' is not a parameter of speaker 'five'"):
        read_any_track(path, package=five, strict=True)
    with pytest.raises(ParameterError, match="larynx"):
        map_to_package(read_track(path), five, strict=True)


def test_a_five_parameter_track_on_six_parameters_keeps_the_sixth_at_zero(tmp_path):
    from runtime.tracks import read_any_track

    path = _write(tmp_path, "t.json", json.dumps({"fps": 10, "parameters": list(PARAMETER_NAMES[:5]),
                                                  "frames": [[1, 2, 3, 4, 5]]}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing to say
        track = read_any_track(path, package=_Speaker(PARAMETER_NAMES, "six"))
    assert track.parameters == PARAMETER_NAMES
    np.testing.assert_array_equal(track.values, [[1, 2, 3, 4, 5, 0]])


def test_a_misspelt_column_is_still_refused_with_the_known_names(tmp_path):
    from runtime.tracks import read_any_track

    path = _write(tmp_path, "t.csv", "time,jaw_open,larnyx\n0,1,2\n")
    with pytest.raises(TrackFormatError, match="unknown parameter 'larnyx': expected one of jaw_open") as err:
        read_any_track(path, package=_Speaker(PARAMETER_NAMES[:5]))
    assert err.value.line == 1 and err.value.column == "larnyx"


def test_head_channels_ride_along_and_split_off(tmp_path):
    from runtime.tracks import map_to_package, split_head_pose

    path = _write(tmp_path, "t.csv", "time,head_yaw,jaw_open,head_z\n0,10,1,-5\n1,20,2,5\n")
    track = map_to_package(read_track(path), _Speaker(PARAMETER_NAMES[:2]))
    assert track.parameters == ("jaw_open", "lip_round", "head_yaw", "head_z")
    articulation, pose = split_head_pose(track)
    assert articulation.parameters == ("jaw_open", "lip_round")
    np.testing.assert_array_equal(articulation.values, [[1, 0], [2, 0]])
    np.testing.assert_array_equal(pose, [[0, 10, 0, 0, 0, -5], [0, 20, 0, 0, 0, 5]])
    assert split_head_pose(articulation)[1] is None
    # written and read back with its head channels
    write_track(track, tmp_path / "back.csv")
    assert read_track(tmp_path / "back.csv").parameters == PARAMETER_NAMES + ("head_yaw", "head_z")


def test_read_any_track_dispatches_on_the_extension(tmp_path):
    from runtime.tracks import read_any_track

    text = "0.0 0.2 m\n0.2 0.5 aa\n"
    track = read_any_track(_write(tmp_path, "p.tsv", text), fps=25)
    assert track.parameters == PARAMETER_NAMES and track.n_samples > 10
    with pytest.raises(TrackFormatError, match="through a package"):
        read_any_track(_write(tmp_path, "s.fap", "2.1 x 25 1\n"))
    with pytest.raises(TrackFormatError, match="unsupported input '.xyz'"):
        read_any_track(_write(tmp_path, "s.xyz", ""))


def test_a_channel_at_zero_throughout_is_left_out_silently_even_when_strict(tmp_path):
    from runtime.tracks import map_to_package

    path = _write(tmp_path, "t.csv", "time,jaw_open\n0,1\n")
    track = read_track(path)  # the other five standard parameters filled with 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mapped = map_to_package(track, _Speaker(PARAMETER_NAMES[:2]), strict=True)
    assert mapped.parameters == PARAMETER_NAMES[:2]
    with pytest.raises(ValueError, match="unknown parameter 'smile'"):
        map_to_package(Track([0.0], [[0.0]], ("smile",)), _Speaker(PARAMETER_NAMES))


def test_head_pose_channels_invert_the_head_pose():
    from runtime.tracks import head_pose_channels, head_pose_matrices

    rng = np.random.default_rng(2)
    centre = np.array([3.0, -40.0, 12.0])
    truth = np.concatenate([rng.uniform(-80, 80, (30, 3)), rng.normal(0, 20, (30, 3))], axis=1)
    poses = head_pose_matrices(truth, centre)           # the renderer's pose_matrix of each row
    np.testing.assert_allclose(head_pose_channels(poses[:, :3, :3], poses[:, :3, 3], centre), truth, atol=1e-9)


def test_head_pose_centre_is_the_middle_of_the_articulation_bounds():
    from runtime.tracks import head_pose_centre

    class Box:
        mean = np.array([[0, 0, 0], [10, 20, 30]], np.float32)
        basis = np.array([[[0, 0, 0], [5, 0, 0]]], np.float32)  # +-2 SD: x spans -0..20

    np.testing.assert_allclose(head_pose_centre(Box), [10, 10, 15])


def test_a_csv_track_from_a_named_pipe_is_read_whole(tmp_path):
    """Telling a Live Link Face take from a track must not eat the pipe the track reader reads."""
    import os
    import threading

    from runtime.tracks import read_any_track

    pipe = tmp_path / "made.csv"
    os.mkfifo(pipe)
    writer = threading.Thread(target=lambda: pipe.write_text("time,jaw_open\n0.0,0.0\n0.5,1.5\n"))
    writer.start()
    try:
        track = read_any_track(pipe)
    finally:
        writer.join(timeout=10)
    assert track.parameters[0] == "jaw_open" and list(track.column("jaw_open")) == [0.0, 1.5]
