"""The rooms of the runtime and the CLI: runtime's top level stays small, the head pose and the
range clamp live once, a track is put on its package once, and batch imports no command module."""

import ast
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


class _Speaker:
    def __init__(self, names, speaker="s"):
        self.parameter_names = tuple(names)
        self.speaker = speaker


def test_runtime_keeps_at_most_eight_modules_beside_its_rooms():
    modules = sorted(p.stem for p in (ROOT / "runtime").glob("*.py") if p.name != "__init__.py")
    assert len(modules) <= 8, modules
    assert "pose" in modules


def test_the_command_registry_is_alone_and_small():
    text = (ROOT / "talkinghead" / "commands.py").read_text()
    assert len(text.splitlines()) < 200
    tree = ast.parse(text)
    # Only the registry's helpers: no command's parser or handler is written here.
    assert {n.name for n in tree.body if isinstance(n, ast.FunctionDef)} == {"version", "_lazy"}


def test_batch_imports_no_command_module():
    offenders = []
    for path in (ROOT / "talkinghead" / "batch").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""] + [alias.name for alias in node.names]
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                continue
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[-1].startswith("cmd_")]
    assert offenders == []


def test_clamp_values_clips_and_says_which_moved():
    from runtime.tracks.timeline import clamp_values

    clamped, outside = clamp_values([[-3.0, 0.5, 9.0]], [-2.0, -1.0, -1.0], [2.0, 1.0, 1.0])
    np.testing.assert_array_equal(clamped, [[-2.0, 0.5, 1.0]])
    np.testing.assert_array_equal(outside, [[True, False, True]])


def test_split_head_values_separates_one_sample():
    from runtime.pose import split_head_values

    rest, head = split_head_values({"jaw_open": 1.0, "head_yaw": 20.0, "head_x": -3.0})
    assert rest == {"jaw_open": 1.0}
    assert head == {"head_yaw": 20.0, "head_x": -3.0}
    values = {"jaw_open": 1.0}
    assert split_head_values(values) == (values, {})


def test_the_pose_centre_is_the_middle_of_the_bounds():
    from runtime.pose import bounds_centre

    np.testing.assert_array_equal(bounds_centre(([-2.0, 0.0, 10.0], [4.0, 2.0, 30.0])), [1.0, 1.0, 20.0])


def test_a_mapped_track_is_on_its_package_and_a_raw_one_is_not():
    from runtime.tracks import Track, map_to_package
    from runtime.tracks.mapping import on_package

    speaker = _Speaker(("jaw_open", "lip_open"))
    raw = Track(np.array([0.0, 1.0]), np.array([[1.0, 5.0, 2.0], [3.0, 6.0, 4.0]]),
                ("lip_open", "head_yaw", "jaw_open"))
    assert not on_package(raw, speaker)
    mapped = map_to_package(raw, speaker)
    assert mapped.parameters == ("jaw_open", "lip_open", "head_yaw")
    assert on_package(mapped, speaker)
    # Head channels out of HEAD_CHANNELS order are not what map_to_package leaves.
    swapped = Track(mapped.times, np.zeros((2, 4)), ("jaw_open", "lip_open", "head_x", "head_yaw"))
    assert not on_package(swapped, speaker)


def test_playback_maps_a_track_the_reader_mapped_no_second_time(tmp_path, monkeypatch):
    """`play` reads onto the package; play_on must not map again (it would warn twice)."""
    import runtime.tracks.mapping as mapping
    from runtime.tracks import Track, map_to_package

    speaker = _Speaker(("jaw_open",))
    mapped = map_to_package(Track(np.array([0.0]), np.array([[1.0]]), ("jaw_open",)), speaker)
    calls = []

    class _Stop(Exception):
        pass

    def clamp_stops(track, package, **kwargs):
        calls.append(("clamp", track.parameters))
        raise _Stop

    monkeypatch.setattr(mapping, "map_to_package", lambda *a, **k: calls.append(("map", a)))
    monkeypatch.setattr(mapping, "clamp_to_package", clamp_stops)
    from talkinghead import playback

    class _Renderer:
        components = 3
        size = (2, 2)

    with pytest.raises(_Stop):            # the step after the mapping: stop there
        playback.play_on(_Renderer(), speaker, mapped, tmp_path / "x.mp4")
    assert calls == [("clamp", ("jaw_open",))]


def test_the_registry_reads_every_suffix_it_names():
    from runtime.tracks import FORMATS, PHONEME_SUFFIXES, TRACK_SUFFIXES

    assert set(FORMATS) == set(TRACK_SUFFIXES) | set(PHONEME_SUFFIXES) | {".fap"}


def test_the_paths_outside_tools_import_stay():
    """The measurement tools beside the project (teeth_check.py, adapt_eval.py) and users' scripts
    import these names: a regrouping must keep them where they are."""
    from runtime.organs import organ_vertices, rigid_transform
    from runtime.package import load_package
    from runtime.renderer import Renderer
    from runtime.tracks import map_to_package, read_any_track

    assert all(callable(f) for f in (organ_vertices, rigid_transform, load_package, Renderer, map_to_package,
                                     read_any_track))
