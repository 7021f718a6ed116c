"""Eyes: the phantom's eyeballs and lids, the eye channels in tracks, streams, .fap, the format, blinks."""

import dataclasses
import warnings

import numpy as np
import pytest

from conformation.organs.clearance import projected_hits
from runtime.organs import organ_vertices, rigid_transform
from runtime.parameters import ParameterWarning
from runtime.pose import EYE_CHANNELS, eye_channels
from runtime.tracks import Track


@pytest.fixture(scope="module")
def phantom():
    from conformation.phantom.fdp import with_mpeg4
    from conformation.phantom.head import phantom_package

    return with_mpeg4(phantom_package(0, texture_size=32, n_samples=40))


def _organs(package, side):
    return {part: package.organ(f"{part}_{side}") for part in ("eye", "upper_lid", "lower_lid")}


def _covered(points, organ, names, eyes):
    """For each point, whether a triangle of ``organ`` (placed at ``eyes``) lies in front of it along +z."""
    vertices = organ_vertices(organ, np.zeros(len(names)), names, eyes)
    triangles = vertices[organ.faces]
    out = np.zeros(len(points), bool)
    for k, p in enumerate(points):
        inside, z, _ = projected_hits(np.repeat(p[None], len(triangles), 0), triangles)
        out[k] = np.any(inside & (z > p[2]))
    return out


@pytest.mark.parametrize("side", "lr")
def test_a_closed_lid_covers_the_eyeballs_front_and_an_open_one_leaves_the_pupil(phantom, side):
    from conformation.phantom.eyes import EYE_RADIUS, PROTRUSION

    names = phantom.parameter_names
    organs = _organs(phantom, side)
    eye, upper, lower = organs["eye"], organs["upper_lid"], organs["lower_lid"]
    centre = np.asarray(eye.motion.pivot)
    # The eyeball's front cap that stands out of the skin (PROTRUSION deep): what the lids must hide.
    front = np.asarray(eye.vertices, np.float64)
    cap = front[front[:, 2] > centre[2] + EYE_RADIUS - PROTRUSION]
    assert len(cap) > 50
    closed = _covered(cap, upper, names, {"blink": 1.0}) | _covered(cap, lower, names, {"blink": 1.0})
    assert closed.all(), f"{(~closed).sum()} of {len(cap)} front points seen past the closed lids"
    pupil = centre + (0.0, 0.0, EYE_RADIUS)
    assert _covered(pupil[None], upper, names, {"blink": 1.0})[0]
    assert not _covered(pupil[None], upper, names, {"blink": 0.0})[0]
    assert not _covered(pupil[None], lower, names, {"blink": 0.0})[0]


def test_gaze_turns_the_eyeballs_axis_by_its_degrees_about_their_centres(phantom):
    names = phantom.parameter_names
    alpha = np.zeros(len(names))
    for side in "lr":
        motion = phantom.organ(f"eye_{side}").motion
        centre = np.asarray(motion.pivot)
        for eyes, want in [({"gaze_yaw": 20.0}, (np.sin(np.radians(20)), 0.0, np.cos(np.radians(20)))),
                           ({"gaze_pitch": 20.0}, (0.0, -np.sin(np.radians(20)), np.cos(np.radians(20)))),
                           ({}, (0.0, 0.0, 1.0))]:
            t = rigid_transform(motion, alpha, names, eyes)
            # Positive yaw: the axis toward +x (the subject's left); positive pitch: down (-y).
            np.testing.assert_allclose(t[:3, :3] @ (0.0, 0.0, 1.0), want, atol=1e-12)
            np.testing.assert_allclose(t[:3, :3] @ centre + t[:3, 3], centre, atol=1e-9)
        # Gaze beyond the orbit's range stops there (50 degrees).
        t = rigid_transform(motion, alpha, names, {"gaze_yaw": 80.0})
        assert np.degrees(np.arccos(t[2, 2])) == pytest.approx(50.0)
        # The lids do not follow gaze, the eyeball not blink.
        assert np.array_equal(rigid_transform(motion, alpha, names, {"blink": 1.0}), np.eye(4))


def test_the_phantom_follows_the_three_eye_channels_and_a_package_round_trips_them(phantom, tmp_path):
    from runtime.package import load_package, save_package

    assert eye_channels(phantom) == EYE_CHANNELS
    path = tmp_path / "eyes.cpkg"
    save_package(phantom, path)
    back = load_package(path)
    assert eye_channels(back) == EYE_CHANNELS
    names = phantom.parameter_names
    for organ in phantom.organs[6:]:
        np.testing.assert_allclose(organ_vertices(back.organ(organ.name), np.zeros(6), names, {"blink": 0.7}),
                                   organ_vertices(organ, np.zeros(6), names, {"blink": 0.7}), atol=1e-5)


def test_the_format_refuses_a_channel_twice_or_a_parameter_after_a_channel(phantom, tmp_path):
    from runtime.package import PackageFormatError, RigidStep, save_package

    x = np.array([1.0, 0.0, 0.0])
    for steps, message in [([RigidStep("blink", x, 1.0), RigidStep("blink", x, 2.0)], "each channel once"),
                           ([RigidStep("blink", x, 1.0), RigidStep("jaw_open", x, 2.0)], "parameters before channels"),
                           ([RigidStep("wink", x, 1.0)], "channels")]:
        organ = dataclasses.replace(phantom.organs[-1], motion=dataclasses.replace(phantom.organs[-1].motion,
                                                                                   steps=steps))
        bad = dataclasses.replace(phantom, organs=phantom.organs[:-1] + [organ])
        with pytest.raises((PackageFormatError, KeyError, ValueError), match=message):
            save_package(bad, tmp_path / "bad.cpkg")


def _eye_track(names, n=20):
    t = np.arange(n) / 25.0
    eyes = np.column_stack([np.linspace(0, 1, n), np.linspace(-20, 20, n), np.full(n, 7.5)])
    return Track(t, np.column_stack([np.zeros((n, len(names))), eyes]), tuple(names) + EYE_CHANNELS)


def test_tracks_keep_the_eye_channels_on_a_speaker_with_eyes_and_note_them_once_without(phantom):
    from runtime.tracks.mapping import clamp_to_package, map_to_package, on_package

    track = _eye_track(phantom.parameter_names)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mapped = map_to_package(track, phantom)
    assert mapped.parameters[-3:] == EYE_CHANNELS and on_package(mapped, phantom)
    eyeless = dataclasses.replace(phantom, organs=phantom.organs[:6])
    assert not on_package(track, eyeless)
    with pytest.warns(ParameterWarning, match="blink, gaze_yaw, gaze_pitch: not parameters") as caught:
        dropped = map_to_package(track, eyeless)
    assert len(caught) == 1 and dropped.parameters == phantom.parameter_names
    loud = Track(track.times, track.values * 3.0, track.parameters)
    clamped, count = clamp_to_package(map_to_package(loud, phantom), phantom, warn=False)
    assert clamped.column("blink").max() == 1.0 and count > 0


def test_a_csv_track_reads_its_eye_channels(phantom, tmp_path):
    from runtime.tracks import read_any_track, write_track

    path = tmp_path / "eyes.csv"
    write_track(_eye_track(phantom.parameter_names), path)
    back = read_any_track(path, package=phantom)
    np.testing.assert_allclose(back.column("gaze_yaw"), np.linspace(-20, 20, 20), atol=1e-6)


def test_faps_19_to_26_carry_blink_and_gaze_both_ways(phantom, tmp_path):
    from runtime.mpeg4.basis import faps_to_track, track_to_faps
    from runtime.mpeg4.eyes import EyeFapWarning, eye_channels_of
    from runtime.mpeg4.fap_files import read_fap, write_fap

    track = _eye_track(phantom.parameter_names)
    stream = track_to_faps(track, phantom)
    # Blink 1 is a top lid down by the iris diameter, 1024 IRISD; 20 degrees are 349,066 AU.
    assert stream.values[-1, 18] == stream.values[-1, 19] == 1024
    assert stream.values[-1, 22] == stream.values[-1, 23] == round(np.radians(20) / 1e-5)
    assert stream.values[0, 24] == round(np.radians(7.5) / 1e-5) and not stream.mask[:, 20:22].any()
    write_fap(stream, tmp_path / "eyes.fap")
    back = faps_to_track(read_fap(tmp_path / "eyes.fap"), phantom)
    for name in EYE_CHANNELS:
        np.testing.assert_allclose(back.column(name), track.column(name), atol=2e-3)
    # Bottom lids close too: blink is the lids' closure over the iris diameter; thrust and
    # dilation have no channel and are said once.
    values, mask = stream.values.copy(), stream.mask.copy()
    values[:, 18:22] = 256
    mask[:, 18:22] = True
    mask[:, 28] = True
    with pytest.warns(EyeFapWarning, match="FAPs 29"):
        eyes = eye_channels_of(dataclasses.replace(stream, values=values, mask=mask))
    np.testing.assert_allclose(eyes["blink"], 0.5)


def test_a_stream_line_moves_the_eyes_of_a_speaker_that_has_them():
    from runtime.live.player import LineParser

    parser = LineParser(("jaw_open",), [-3.0], [3.0], eyes=EYE_CHANNELS, centre=(0.0, 0.0, 0.0))
    parser.parse(1, "t,jaw_open,blink,gaze_yaw")
    sample = parser.parse(2, "0,1,0.5,70")
    assert sample.eyes == {"blink": 0.5, "gaze_yaw": 50.0} and sample.alpha.tolist() == [1.0]
    eyeless = LineParser(("jaw_open",), [-3.0], [3.0])
    with pytest.warns(ParameterWarning, match="blink: not a parameter"):
        sample = eyeless.parse(1, '{"t": 0, "alpha": {"jaw_open": 1, "blink": 1}}')
    assert sample.eyes is None


def test_blinks_are_seeded_timed_as_people_blink_and_closed_at_a_sample():
    from runtime.lipsync.blinks import BLINK_DURATION_S, eye_motion, with_eye_motion

    t = np.arange(0, 60.0, 0.01)
    motion = eye_motion(t, seed=3)
    assert np.array_equal(motion["blink"], eye_motion(t, seed=3)["blink"])
    assert not np.array_equal(motion["blink"], eye_motion(t, seed=4)["blink"])
    closed = np.flatnonzero(motion["blink"] == 1.0)
    gaps = np.diff(t[closed])
    assert 12 <= len(closed) <= 20 and gaps.min() >= 3.0 - 0.01 and gaps.max() <= 5.0 + 0.01
    # Each blink's length (lids more than half closed) within the 100-300 ms of a blink, in part.
    half = np.diff((motion["blink"] > 0.5).astype(int))
    widths = (np.flatnonzero(half == -1) - np.flatnonzero(half == 1)) * 0.01
    assert widths.min() > 0.3 * BLINK_DURATION_S[0] and widths.max() < BLINK_DURATION_S[1]
    assert 0.5 < np.abs(motion["gaze_yaw"]).max() <= 8.0 and np.abs(motion["gaze_pitch"]).max() <= 5.0
    # Pauses bring more blinks: a pause every 1.5 s.
    more = eye_motion(t, pauses=np.arange(1.0, 60.0, 1.5), seed=3)
    assert np.sum(more["blink"] == 1.0) > len(closed) + 5
    # A 5 s track at 25 fps blinks at least once, closed on a frame.
    track = with_eye_motion(Track(np.arange(126) / 25.0, np.zeros((126, 1)), ("jaw_open",)), seed=0)
    assert track.parameters == ("jaw_open",) + EYE_CHANNELS and track.column("blink").max() == 1.0
