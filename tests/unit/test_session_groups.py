"""A session whose groups do not name the recipe's DOFs is refused, naming file, group, DOF."""

import numpy as np
import pytest

from conformation.speaker.articulation import DofSpec, RecipeError, guided_pca
from conformation.speaker.sessions import SessionError, load_session
from runtime.errors import InputError


def _frames(t=20, seed=0):
    rng = np.random.default_rng(seed)
    labels = ["jaw_a", "jaw_b", "lip_u", "lip_l"]
    mean = np.array([[0, -90, 80], [20, -85, 70], [0, -55, 100], [0, -65, 100]], float)
    return mean + rng.normal(size=(t, 4, 3)), labels


def test_a_dof_whose_groups_are_absent_is_a_recipe_error_naming_file_and_groups():
    frames, labels = _frames()
    groups = {"mandible": ["jaw_a", "jaw_b"], "lips": ["lip_u", "lip_l"]}
    recipe = [DofSpec("jaw_open", ("jaw", "chin"), "-y", coords="y")]
    with pytest.raises(RecipeError, match=r"^s\.toml: groups: DOF 'jaw_open': expected model points .* in groups "
                                          r"\['jaw', 'chin'\] .*found none; groups present: \['lips', 'mandible'\]"):
        guided_pca(frames, labels, groups, recipe=recipe, where="s.toml")
    assert issubclass(RecipeError, InputError)


def test_a_part_with_no_points_and_still_points_are_recipe_errors():
    frames, labels = _frames()
    groups = {"lips": ["lip_u", "lip_l"], "jaw": ["jaw_a", "jaw_b"]}
    # The mouth line is the lips' mean height (no corners named); the jaw's points all lie below
    # it, so the upper part of the jaw has no points.
    above_none = [DofSpec("lip_raise", ("jaw",), "+y", part="upper", coords="y")]
    with pytest.raises(RecipeError, match=r"^s\.toml: groups: DOF 'lip_raise'.*part 'upper'"):
        guided_pca(frames, labels, groups, recipe=above_none, where="s.toml")
    still = frames.copy()
    still[:, :2] = frames[0, :2]
    with pytest.raises(RecipeError, match=r"^s\.toml: DOF 'jaw_open': expected its points .* to move"):
        guided_pca(still, labels, groups, recipe=[DofSpec("jaw_open", ("jaw",), "-y")], where="s.toml")


@pytest.fixture
def session_folder(small_phantom_session):
    return small_phantom_session


def _renamed(folder, tmp_path, *edits, append=""):
    text = (folder / "session.toml").read_text()
    for old, new in edits:
        assert old in text
        text = text.replace(old, new)
    out = tmp_path / "session"
    out.mkdir()
    for f in folder.iterdir():
        (out / f.name).symlink_to(f)
    (out / "session.toml").unlink()
    (out / "session.toml").write_text(text + append)
    return out


def test_the_phantom_session_with_its_groups_names_loads(session_folder):
    session = load_session(session_folder)
    assert {"jaw", "chin", "lips", "lip_contour", "throat"} <= set(session.groups)
    assert session.description == str(session_folder / "session.toml")


def test_misnamed_jaw_groups_are_refused_when_the_session_is_read(session_folder, tmp_path):
    folder = _renamed(session_folder, tmp_path, ("\nchin = [", "\nmandible_tip = ["), ("\njaw = [", "\nmandible = ["))
    with pytest.raises(SessionError) as info:
        load_session(folder)
    message = str(info.value)
    assert message.startswith(f"{folder / 'session.toml'}: groups: DOF 'jaw_open' expected points")
    assert "['jaw', 'chin']" in message and "'mandible'" in message and "'mandible_tip'" in message
    assert "\n" not in message


def test_a_recipe_naming_only_skull_markers_is_refused(session_folder, tmp_path):
    recipe = '\n[[recipe]]\nname = "jaw_open"\ngroups = ["skull"]\nsign = "-y"\n'
    folder = _renamed(session_folder, tmp_path, append=recipe)
    with pytest.raises(SessionError, match=r"groups: DOF 'jaw_open' expected points \(not skull markers\) in "
                                           r"groups \['skull'\], found only skull markers in \['skull'\]"):
        load_session(folder)


def test_a_session_without_throat_points_still_loads(session_folder, tmp_path):
    # larynx is optional: the build skips it with a note rather than refusing the session.
    folder = _renamed(session_folder, tmp_path, ("\nthroat = [", "\nneck = ["))
    assert "throat" not in load_session(folder).groups
