"""The phantom's FDP points are read off strips placed from the mouth's centre, not from x = 0."""

import numpy as np
import pytest

from conformation.phantom.fdp import MOUTH_FDP, fdp_from_geometry
from conformation.phantom.head import make_phantom


@pytest.fixture(scope="module")
def phantom():
    return make_phantom(0, texture_size=32)


@pytest.mark.parametrize("shift", [(10.0, 0.0, 0.0), (-7.0, 3.0, -2.0), (25.0, -40.0, 5.0)])
def test_translating_the_face_translates_its_feature_points(phantom, shift):
    v, lm = phantom.neutral, phantom.landmarks
    here = fdp_from_geometry(v, lm)
    moved = fdp_from_geometry(v + np.asarray(shift, dtype=v.dtype), lm)
    assert set(here) == set(MOUTH_FDP)
    # The same vertices, hence the same points moved by the shift.
    assert moved == here


def test_the_side_strips_sit_symmetrically_about_the_mouth_centre(phantom):
    # Shifted 10 mm to the left, the points a quarter-width to each side still straddle the
    # mouth's centre (with x = 0 as the midline, all of them would fall on one side of it).
    v = phantom.neutral + np.array([10.0, 0.0, 0.0], dtype=phantom.neutral.dtype)
    lm = phantom.landmarks
    fdp = fdp_from_geometry(v, lm)
    cx = 0.5 * (v[lm["cheilion_l"], 0] + v[lm["cheilion_r"], 0])
    w = v[lm["cheilion_l"], 0] - v[lm["cheilion_r"], 0]
    for left, right in (("2.6", "2.7"), ("2.8", "2.9"), ("8.5", "8.6"), ("8.7", "8.8")):
        assert v[fdp[left], 0] - cx == pytest.approx(0.25 * w, abs=0.06 * w)
        assert cx - v[fdp[right], 0] == pytest.approx(0.25 * w, abs=0.06 * w)
    for mid in ("2.2", "2.3", "8.1", "8.2", "9.15", "2.10", "2.1"):
        assert abs(v[fdp[mid], 0] - cx) < 0.06 * w


@pytest.mark.parametrize("seed", [0, 3])
def test_the_inner_lip_midpoints_sit_one_above_the_other_on_the_midline(seed):
    # Their sideways offset would stay in every bilabial contact (runtime.contacts keeps it).
    from conformation.phantom.head import phantom_package

    package = phantom_package(seed, texture_size=16, organs=False)
    fdp = fdp_from_geometry(package.mean, package.landmarks)
    centre = 0.5 * (package.mean[package.landmarks["cheilion_l"]] + package.mean[package.landmarks["cheilion_r"]])
    up, down = package.mean[fdp["2.2"]], package.mean[fdp["2.3"]]
    assert abs(up[0] - down[0]) < 1.0 and abs(0.5 * (up[0] + down[0]) - centre[0]) < 2.5
    assert up[1] > down[1] and abs(up[2] - down[2]) < 3.0
