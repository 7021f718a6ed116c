"""The organs in renders: goldens, teeth in the open mouth, and never the inside of the head."""

from pathlib import Path

import numpy as np
import pytest

from render.mouth import mouth_box, teeth_pixels
from runtime.renderer import Renderer

pytestmark = [pytest.mark.render, pytest.mark.gl]

SCENES = {
    # name: (camera, {parameter: value}), black background
    "organs-jaw_open+2.5-front": ("front", {"jaw_open": 2.5}),
    "organs-open-smile-three_quarter": ("three_quarter", {"jaw_open": 1.5, "lip_round": -2.0, "lip_raise": 2.0}),
}
SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"
MARKER = (0.0, 0.0, 1.0)          # a background no surface has: pure blue


@pytest.mark.parametrize("name", list(SCENES))
def test_organ_scene_matches_its_golden(phantom, backend, golden, name):
    camera, values = SCENES[name]
    with Renderer(phantom, size=(256, 256), camera=camera, background=(0.0, 0.0, 0.0), backend=backend) as r:
        golden(name, r.render(phantom.alpha_vector(values)), backend)


def test_teeth_appear_in_the_phantoms_open_mouth(phantom):
    counts = {}
    for organs in (True, False):
        with Renderer(phantom, size=(512, 512), background=(0.0, 0.0, 0.0), organs=organs) as r:
            counts[organs] = [teeth_pixels(r, phantom, phantom.alpha_vector({"jaw_open": a}))[0] for a in (0.0, 2.5)]
    assert counts[False] == [0, 0]                       # the check can fail: no teeth, no near-white
    # Off-white enamel, shaded darker toward the back (conformation.organs.shading): the lit front
    # crowns are what reads near-white.
    assert counts[True][1] - counts[True][0] >= 60, counts


def background_in_mouth(package, values, camera, *, organs=True):
    """Background pixels in the mouth's box that the head encloses (seen through the head,
    not beside it: not joined to the image's border by background)."""
    from scipy import ndimage

    with Renderer(package, size=(512, 512), camera=camera, background=MARKER, organs=organs) as r:
        alpha = package.alpha_vector(values)
        image = r.render(alpha)
        r0, r1, c0, c1 = mouth_box(r, package, alpha)
    background = np.all(image.astype(int) == [0, 0, 255], axis=-1)
    label, _ = ndimage.label(background)
    outside = np.unique(np.concatenate([label[0], label[-1], label[:, 0], label[:, -1]]))
    enclosed = background & ~np.isin(label, outside)
    return int(enclosed[r0:r1, c0:c1].sum())


@pytest.mark.parametrize("camera", ["front", "three_quarter"])
def test_the_mouth_cavity_closes_a_mouth_open_onto_the_inside_of_the_head(phantom, camera):
    import dataclasses

    from conformation.phantom.head import make_phantom

    # The phantom without its own mouth inside: an open mouth onto the back of the head.
    interior = make_phantom(0, texture_size=16).interior
    holed = dataclasses.replace(phantom, faces=phantom.faces[~interior[phantom.faces].any(axis=1)])
    assert background_in_mouth(holed, {"jaw_open": 2.5}, camera, organs=False) > 0
    for values in ({"jaw_open": 2.5}, {"jaw_open": 3.0, "lip_open": 3.0}, {"jaw_open": 1.0, "lip_round": -3.0}):
        assert background_in_mouth(holed, values, camera) == 0, values
        assert background_in_mouth(phantom, values, camera) == 0, values


@pytest.fixture(scope="module")
def facecap():
    if not (SHARED / "facecap-session").is_dir():
        pytest.skip(f"shared data folder {SHARED} is absent (CI provides it)")
    from conformation.speaker.generic import load_generic
    from conformation.speaker.pipeline import build_session
    from conformation.speaker.sessions import load_session

    lee = SHARED / "leeperrysmith"
    session = load_session(SHARED / "facecap-session", generic=lee / "LeePerrySmith.glb",
                           landmarks=lee / "landmarks.json")
    generic = load_generic(session.generic_mesh, session.generic_landmarks, texture=lee / "Map-COL.jpg",
                           flip_texture_v=True)
    return build_session(session, generic).package


@pytest.mark.data
@pytest.mark.parametrize("camera", ["front", "three_quarter"])
def test_a_built_speakers_mouth_shows_organs_not_the_inside_of_the_scan(facecap, camera):
    assert [o.name for o in facecap.organs][-1] == "mouth_cavity"
    # Poses within the session's range (its frames reach jaw_open +1.83, lip_open +2.4).
    for values in ({"jaw_open": 1.0}, {"jaw_open": 1.8}, {"jaw_open": 1.5, "lip_open": 1.5}):
        assert background_in_mouth(facecap, values, camera) == 0, values
