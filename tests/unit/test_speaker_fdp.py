"""A built speaker's MPEG-4 layer: feature points from landmarks, the lip contour, an annotation."""

import json

import numpy as np
import pytest

from conformation.phantom.head import make_phantom
from conformation.speaker.fdp import LANDMARK_FDP, annotation_path, read_fdp_annotation, speaker_mpeg4
from conformation.speaker.lips import SessionContour
from conformation.speaker.settings import BuildError
from conformation.registration import vertex_locations


@pytest.fixture(scope="module")
def phantom():
    return make_phantom(1, texture_size=32)


def test_landmarks_name_their_feature_points_and_fapus_are_measured(phantom):
    v, f, lm = phantom.neutral, phantom.faces, phantom.landmarks
    fdp, fapu, sources = speaker_mpeg4(v, f, lm)
    for name, landmark in LANDMARK_FDP.items():
        if landmark in lm:
            assert fdp[name] == lm[landmark] and sources[name] == "landmarks"
    # The eyes' centres lie between their corners; the FAPUs are the Table C.2 distances / 1024.
    for eye, (outer, inner) in (("3.5", ("exocanthion_l", "endocanthion_l")), ("3.6", ("exocanthion_r", "endocanthion_r"))):
        lo, hi = sorted((v[lm[outer], 0], v[lm[inner], 0]))
        assert lo < v[fdp[eye], 0] < hi
    assert fapu["MW"] == pytest.approx((v[lm["cheilion_l"], 0] - v[lm["cheilion_r"], 0]) / 1024)
    assert fapu["ES"] == pytest.approx((v[fdp["3.5"], 0] - v[fdp["3.6"], 0]) / 1024)
    # No inner lip point (the phantom names no stomion): no MNS; no eyelid points: no IRISD.
    assert "2.2" not in fdp and "MNS" not in fapu and "IRISD" not in fapu and fapu["AU"] == 1e-5


def test_the_lip_contour_gives_the_inner_points_and_an_annotation_wins(phantom):
    v, f, lm = phantom.neutral, phantom.faces, phantom.landmarks
    ym = phantom.anatomy["mouth_y"]
    # Contour markers on vertices of the slit: left/right corners and points above / below it.
    slit = np.flatnonzero((np.abs(v[:, 1] - ym) < 2.0) & (np.abs(v[:, 0]) < 20) & (v[:, 2] > v[lm["cheilion_l"], 2]))
    upper = [int(i) for i in slit if v[i, 1] > ym][:6]
    lower = [int(i) for i in slit if v[i, 1] <= ym][:6]
    names = {f"u{k}": i for k, i in enumerate(upper)} | {f"l{k}": i for k, i in enumerate(lower)}
    names |= {"cr": lm["cheilion_r"], "cl": lm["cheilion_l"]}
    places = {s: tuple(x[0] for x in vertex_locations(f, np.array([i]))) for s, i in names.items()}
    contour = SessionContour(corners=("cr", "cl"), upper=[s for s in names if s[0] == "u"],
                             lower=[s for s in names if s[0] == "l"], frame=0, line=v[[lm["cheilion_r"], lm["cheilion_l"]]])
    fdp, fapu, sources = speaker_mpeg4(v, f, lm, contour=contour, places=places)
    assert fdp["2.2"] in upper and fapu["MNS"] == pytest.approx((v[fdp["9.15"], 1] - v[fdp["2.2"], 1]) / 1024)
    fdp, _fapu, sources = speaker_mpeg4(v, f, lm, contour=contour, places=places, annotation={"4.1": 17, "2.2": 3})
    assert fdp["2.4"] == lm["cheilion_l"] and fdp["2.5"] == lm["cheilion_r"]
    assert fdp["2.3"] in lower and fdp["2.8"] in lower and fdp["2.9"] in lower
    assert fdp["2.6"] in upper and fdp["2.7"] in upper
    assert sources["2.6"] == "lip contour"
    for inner, outer in (("2.6", "8.5"), ("2.7", "8.6")):
        assert v[fdp[outer], 1] > v[fdp[inner], 1]
    for inner, outer in (("2.8", "8.7"), ("2.9", "8.8")):
        assert v[fdp[outer], 1] < v[fdp[inner], 1]
    assert fdp["4.1"] == 17 and fdp["2.2"] == 3 and sources["2.2"] == "annotation"


def test_annotation_file_beside_the_landmarks(tmp_path):
    lm = tmp_path / "head.json"
    lm.write_text("{}")
    assert annotation_path(lm) is None
    (tmp_path / "fdp.json").write_text(json.dumps({"fdp": {"4.3": 5}}))
    assert annotation_path(lm) == tmp_path / "fdp.json"
    own = tmp_path / "head.fdp.json"
    own.write_text(json.dumps({"fdp": {"4.3": 5, "4.4": 9}}))
    assert annotation_path(lm) == own and read_fdp_annotation(own, 10) == {"4.3": 5, "4.4": 9}
    own.write_text(json.dumps({"fdp": {"4.3": 50}}))
    with pytest.raises(BuildError, match=r"head.fdp.json: fdp: expected vertex indices in \[0, 10\)"):
        read_fdp_annotation(own, 10)


def test_fap_streams_refuse_a_package_without_feature_points(phantom):
    import dataclasses

    from runtime.errors import InputError
    from talkinghead.cmd_mpeg4 import mpeg4_package

    from conformation.phantom.head import phantom_package

    pkg = phantom_package(1, texture_size=16, n_samples=20)
    bare = dataclasses.replace(pkg, fdp={}, fapu={})
    with pytest.raises(InputError, match="has no MPEG-4 feature points .*talkinghead build"):
        mpeg4_package(bare)
    fdp, fapu, _ = speaker_mpeg4(pkg.mean, pkg.faces, pkg.landmarks)
    with_points = dataclasses.replace(pkg, fdp=fdp, fapu=fapu)
    assert mpeg4_package(with_points) is with_points
