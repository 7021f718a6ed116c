"""Golden images of the phantom on each backend, and proof that the comparison can fail."""

import numpy as np
import pytest

from render.compare import FAIL, compare_images
from runtime.renderer import Renderer

pytestmark = [pytest.mark.render, pytest.mark.gl]

SCENES = {
    # name: (camera, {parameter: value})
    "neutral-front": ("front", {}),
    "jaw_open+2-three_quarter": ("three_quarter", {"jaw_open": 2.0}),
    "lip_round+2-profile": ("profile", {"lip_round": 2.0}),
    # Rounded-open key texture mixed with spread-open: a convex blend of two key textures.
    "convex-blend-front": ("front", {"lip_round": 0.4, "lip_open": 2.0, "jaw_open": 1.0}),
    # The eyes: both lids closed; the eyeballs turned toward the subject's left and down.
    "blink-front": ("front", {}, {"blink": 1.0}),
    "gaze_yaw+20-three_quarter": ("three_quarter", {}, {"gaze_yaw": 20.0, "gaze_pitch": 8.0}),
}


def render_scene(package, backend, camera, values, size=(256, 256), eyes=None):
    with Renderer(package, size=size, camera=camera, background=(1.0, 1.0, 1.0), backend=backend) as renderer:
        return renderer.render(package.alpha_vector(values), eyes=eyes)


@pytest.mark.parametrize("name", list(SCENES))
def test_scene_matches_its_golden(phantom, backend, golden, name):
    camera, values, *eyes = SCENES[name]
    golden(name, render_scene(phantom, backend, camera, values, eyes=eyes[0] if eyes else None), backend)


def test_convex_blend_scene_really_mixes_two_key_textures(phantom):
    from runtime.geometry.model import texture_weights

    _, values = SCENES["convex-blend-front"]
    w = texture_weights(phantom.textures.weights, phantom.alpha_vector(values), phantom.textures.mode)
    assert np.count_nonzero(w > 0.05) >= 2


def test_a_one_pixel_change_fails_the_golden_comparison(phantom, backend):
    image = render_scene(phantom, backend, "front", {})
    changed = image.copy()
    y, x = np.argwhere(image.sum(axis=2) < 600)[len(image) // 2]  # a pixel on the head
    changed[y, x] = 255 - changed[y, x]
    assert compare_images(image, image.copy()).max_error == 0
    result = compare_images(image, changed)
    assert result.status == FAIL and result.max_pixel[:2] == (x, y)


def test_backends_agree_within_the_thresholds(phantom):
    from runtime.platforms import get_platform
    from runtime.platforms.base import BackendUnavailableError

    images = {}
    for backend in ("egl", "osmesa"):
        try:
            get_platform(backend).release(get_platform(backend).create_context())
        except BackendUnavailableError as exc:
            pytest.skip(str(exc))
        images[backend] = render_scene(phantom, backend, "three_quarter", {"jaw_open": 1.0})
    result = compare_images(images["egl"], images["osmesa"])
    assert result.status != FAIL, result.line()
