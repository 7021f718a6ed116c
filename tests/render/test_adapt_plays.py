"""An adapted package plays as any package: one track moves the adapted head as it moves the speaker."""

import numpy as np
import pytest

from render.images import read_image
from talkinghead.cli import main

pytestmark = [pytest.mark.render, pytest.mark.gl]


@pytest.fixture(scope="module")
def adapted(tmp_path_factory):
    from conformation.adapt.build import adapt_package
    from conformation.adapt.evaluation import phantom_head
    from conformation.phantom.head import make_phantom, phantom_package
    from runtime.package import save_package

    path = tmp_path_factory.mktemp("adapt") / "adapted.cpkg"
    save_package(adapt_package(phantom_package(0, texture_size=64), phantom_head(make_phantom(3, texture_size=64)))
                 .package, path)
    return path


def test_a_track_plays_on_the_adapted_head_and_opens_its_mouth(tmp_path, adapted, backend):
    track = tmp_path / "t.csv"
    track.write_text("time,jaw_open,lip_open\n0.0,0,0\n0.08,2.5,1.5\n")
    out = tmp_path / "frames"
    out.mkdir()
    assert main(["play", str(adapted), str(track), "-o", str(out / "%03d.png"), "--size", "96x96", "--samples", "0",
                 "--backend", backend, "-q"]) == 0
    frames = [np.asarray(read_image(p), dtype=np.float64) for p in sorted(out.glob("*.png"))]
    assert len(frames) == 3
    changed = np.abs(frames[-1] - frames[0]).max(axis=-1) > 0.1
    rows = np.flatnonzero(changed.any(axis=1))
    # The jaw opens: pixels change around the mouth and chin only (rows 43-67 of 96 measured; the
    # front camera frames the head and neck, the mouth a little below the middle).
    assert changed.sum() > 100 and rows.min() > 96 * 0.4 and rows.max() < 96 * 0.8
