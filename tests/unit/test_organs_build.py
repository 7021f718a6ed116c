"""Built speakers get organs on the jaw their fleshpoints show; the phantom's true axis comes back."""

import numpy as np
import pytest

from conformation.organs.build import MAX_PUSH_MM
from conformation.phantom.head import make_phantom
from conformation.phantom.motion import AMPLITUDES


@pytest.fixture(scope="module", params=[0, 3])
def built(request, tmp_path_factory):
    from conformation.phantom.session import write_phantom_session
    from conformation.speaker.generic import load_generic
    from conformation.speaker.pipeline import build_session
    from conformation.speaker.sessions import load_session
    from conformation.speaker.settings import BuildSettings

    seed = request.param
    folder = tmp_path_factory.mktemp(f"session{seed}")
    write_phantom_session(folder, seed, n_frames=60, photos=False)
    session = load_session(folder)
    generic = load_generic(session.generic_mesh, session.generic_landmarks)
    result = build_session(session, generic, settings=BuildSettings(linear=None, levels=0))
    truth = np.load(folder / "truth.npz")
    return seed, result, truth


def test_the_phantoms_jaw_axis_is_recovered_within_2_degrees_and_2_mm(built):
    seed, result, truth = built
    jaw = result.summary["organs"]["jaw"]
    condyle = make_phantom(seed, texture_size=16).rig.condyle          # (y, z) of the true x axis
    axis, pivot = np.array(jaw["axis"]), np.array(jaw["pivot_mm"])
    assert np.degrees(np.arccos(abs(axis[0]))) < 2.0
    assert np.hypot(pivot[1] - condyle[0], pivot[2] - condyle[1]) < 2.0
    # Per SD of the build's own scale: the phantom's degrees per its SD times the frames' SD.
    true_rate = AMPLITUDES["jaw_open_deg"] * truth["alpha"][:, 0].std()
    assert abs(jaw["degrees_per_sd"] - true_rate) < 0.05 * true_rate
    true_advance = AMPLITUDES["jaw_advance_z"] * truth["alpha"][:, 4].std()
    assert abs(jaw["advance_mm_per_sd"][2] - true_advance) < 0.1 * true_advance
    assert jaw["residual_fraction"] < 0.05


def test_a_built_package_has_the_organs_and_keeps_them_through_a_save(built, tmp_path):
    from runtime.package import load_package, save_package

    _, result, _ = built
    package = result.package
    assert [o.name for o in package.organs] == ["upper_teeth", "lower_teeth", "upper_gums", "lower_gums", "tongue",
                                                "mouth_cavity"]
    report = result.summary["organs"]
    # The upper incisors at the depth the landmarks give, moved back at most MAX_PUSH_MM by the
    # sweep (a retracted lip over the upper crowns is reported, not paid for); the lower ones
    # keep behind the lips over the sweep.
    depth = report["placement"]["incisor_depth"]["labial_z_mm"]
    assert depth - MAX_PUSH_MM - 0.05 <= report["placement"]["upper_labial_z_mm"] <= depth + 0.05
    assert report["clearance"]["per_organ_mm"]["lower_teeth"] >= 0.0
    # The teeth meet at the neutral frame's alpha: the jaw is clamped there.
    neutral = result.summary["neutral_alpha"]
    step = package.organ("lower_teeth").motion.steps[0]
    assert step.parameter == "jaw_open" and step.range[0] == pytest.approx(neutral[0])
    save_package(package, tmp_path / "built.cpkg")
    assert [o.name for o in load_package(tmp_path / "built.cpkg").organs] == [o.name for o in package.organs]


def test_a_build_without_jaw_points_gets_no_organs_and_says_why():
    from types import SimpleNamespace

    from conformation.speaker.pipeline import _add_organs

    model = SimpleNamespace(names=["lip_round"], labels=["a"], mean=np.zeros((1, 3)), columns=np.zeros((1, 1, 3)),
                            steps=[], scores=np.zeros((1, 1)))
    session = SimpleNamespace(groups={}, neutral=0, root="sess")
    package = SimpleNamespace(organs=[])
    summary = {}
    _add_organs(package, model, session, summary)
    assert package.organs == [] and "no organs: jaw fit: the model has no jaw_open" in summary["notes"][0]


def test_a_bug_in_the_organs_is_no_note_but_an_error(monkeypatch):
    from types import SimpleNamespace

    import conformation.organs.build as organs_build
    from conformation.speaker.pipeline import _add_organs

    def broken(*args, **kwargs):
        raise ValueError("operands could not be broadcast together")          # what a bug raises

    monkeypatch.setattr(organs_build, "organs_for_build", broken)
    session = SimpleNamespace(groups={}, neutral=0, root="sess")
    model = SimpleNamespace(scores=np.zeros((1, 1)))
    with pytest.raises(ValueError, match="broadcast"):
        _add_organs(SimpleNamespace(organs=[]), model, session, {})
