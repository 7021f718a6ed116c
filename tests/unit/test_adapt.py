"""`adapt`: a phantom speaker carried onto phantom heads (known answers), the CLI and its bad inputs."""

import json

import numpy as np
import pytest

from conformation.adapt.evaluation import phantom_onto_phantom
from conformation.adapt.head import AdaptError, load_head
from talkinghead.cli import main


def _onto(source, target):
    from conformation.phantom.head import make_phantom, phantom_package

    return phantom_onto_phantom(phantom_package(source, texture_size=64, organs=False),
                                make_phantom(target, texture_size=64))


@pytest.fixture(scope="module")
def onto_itself():
    return _onto(1, 1)


@pytest.fixture(scope="module")
def onto_another():
    return _onto(0, 3)


def test_a_speaker_adapted_onto_its_own_head_moves_as_it_does(onto_itself):
    # Same mesh, same landmarks: the registration is the identity and the columns are the speaker's,
    # but for the mouth's inside, which moves with the fitted jaw by design.
    from conformation.adapt.evaluation import sweep_alphas
    from conformation.adapt.transfer import mouth_inside
    from conformation.phantom.head import make_phantom, phantom_package

    r = onto_itself
    assert r["result"].summary["transfer"]["anatomy_scale"]["lateral"] == pytest.approx(1.0, abs=1e-6)
    phantom = make_phantom(1, texture_size=16)
    pkg = r["result"].package
    alphas = sweep_alphas(pkg.n_parameters)
    truth = phantom.shape(alphas)
    outside = ~mouth_inside(phantom.neutral, phantom.faces, phantom.landmarks)
    moving = (np.linalg.norm(truth - phantom.neutral, axis=-1) > 0.5).any(axis=0) & outside
    err = np.linalg.norm(pkg.articulate(alphas) - truth, axis=-1)[:, moving]
    own = np.linalg.norm(phantom_package(1, texture_size=16, organs=False).articulate(alphas) - truth, axis=-1)
    # The speaker's own linear model misses the true jaw rotation by about 0.1 mm here; the
    # smoothing and the jaw-driven inside near the lips add under 0.1 mm.
    assert err.mean() < own[:, moving].mean() + 0.1 and r["moving"]["still"]["mean_mm"] > 1.5
    assert 0 < (~outside).sum() < 0.1 * len(outside)


def test_another_seed_s_head_follows_its_own_articulation(onto_another):
    r = onto_another
    m = r["moving"]
    # Measured 0.17 / 0.75 mm against a still head's 1.66 / 9.5 (benchmarks/adapt.py); 0.26 / 1.05
    # with the head's inside held still and lip sides over the whole lower face.
    assert m["adapted"]["mean_mm"] < 0.2 and m["adapted"]["p95_mm"] < 0.85
    assert m["adapted"]["mean_mm"] < 0.25 * m["still"]["mean_mm"]
    assert m["per_parameter"]["jaw_open"] < 0.6


def test_the_package_is_the_head_and_keeps_the_speaker_s_parameters(onto_another):
    from conformation.phantom.head import make_phantom, phantom_package

    pkg = onto_another["result"].package
    head = make_phantom(3, texture_size=64)
    speaker = phantom_package(0, texture_size=64, organs=False)
    neutral = np.asarray(onto_another["result"].summary["neutral_alpha"])
    np.testing.assert_allclose(pkg.articulate(neutral), head.neutral, atol=1e-3)      # the head, in order
    np.testing.assert_array_equal(pkg.faces, head.faces)
    assert [(p.name, p.min, p.max, p.sd) for p in pkg.parameters] == [(p.name, p.min, p.max, p.sd)
                                                                     for p in speaker.parameters]
    assert {"2.1", "8.3", "8.4", "9.15"} <= set(pkg.fdp) and pkg.fapu["MW"] > 0
    assert pkg.provenance["adapted_from"]["speaker"] == "phantom-0"


def _write_head(tmp_path, phantom, name="head.obj"):
    import trimesh

    path = tmp_path / name
    trimesh.Trimesh(phantom.neutral, phantom.faces, process=False).export(str(path))
    marks = tmp_path / "marks.json"
    marks.write_text(json.dumps({"landmarks": {k: int(v) for k, v in phantom.landmarks.items()}}))
    return path, marks


def test_talkinghead_adapt_writes_a_package_with_organs_and_a_report(tmp_path, capsys):
    from conformation.phantom.head import make_phantom, phantom_package
    from runtime.package import load_package, save_package

    save_package(phantom_package(2, texture_size=64), tmp_path / "speaker.cpkg")
    head, marks = _write_head(tmp_path, make_phantom(4, texture_size=64))
    out = tmp_path / "new.cpkg"
    argv = ["adapt", str(tmp_path / "speaker.cpkg"), str(head), "--landmarks", str(marks), "-o", str(out),
            "--report", str(tmp_path / "r.html")]
    assert main(argv) == 0
    assert "wrote" in capsys.readouterr().out
    pkg = load_package(out)
    assert pkg.n_vertices == len(make_phantom(4, texture_size=16).neutral)
    assert {"lower_teeth", "tongue", "mouth_cavity"} <= {o.name for o in pkg.organs}
    assert (tmp_path / "r.html").read_text().count("<img") == 4 + 2 * 2 * pkg.n_parameters


def test_bad_heads_are_one_line_errors(tmp_path, capsys):
    import trimesh

    from conformation.phantom.head import make_phantom

    phantom = make_phantom(1, texture_size=16)
    head, marks = _write_head(tmp_path, phantom)
    cloud = tmp_path / "cloud.ply"
    trimesh.PointCloud(phantom.neutral).export(str(cloud))
    with pytest.raises(AdaptError, match=r"cloud\.ply: mesh 'cloud': expected a surface of triangles, found "
                                         r"\d+ vertices and no faces$"):
        load_head(cloud, marks)
    missing = tmp_path / "missing.json"
    missing.write_text(json.dumps({"landmarks": {"pogonion": 99999, "nasion": 3}}))
    with pytest.raises(AdaptError, match=rf"missing\.json: landmark 'pogonion': expected a vertex of head\.obj "
                                         rf"\(0 to {len(phantom.neutral) - 1}\), found 99999$"):
        load_head(head, missing)
    # Landmarks picked on the head in metres, the head exported in mm.
    stated = json.loads(marks.read_text())
    stated["positions"] = {k: (phantom.neutral[v] / 1000).tolist() for k, v in stated["landmarks"].items()}
    scaled = tmp_path / "scaled.json"
    scaled.write_text(json.dumps(stated))
    with pytest.raises(AdaptError, match=r"scaled\.json: positions: expected the landmarks where head\.obj has them, "
                                         r"found the head 1000 times their size"):
        load_head(head, scaled)
    points = tmp_path / "points.json"
    points.write_text(json.dumps({k: (phantom.neutral[v] / 1000).tolist() for k, v in phantom.landmarks.items()}))
    with pytest.raises(AdaptError, match=r"points\.json: landmark '\w+': expected a point on head\.obj"):
        load_head(head, points)
    # A head in mm read as metres: 1000 times the speaker's size.
    from conformation.adapt.build import adapt_package
    from conformation.phantom.head import phantom_package

    with pytest.raises(AdaptError, match=r"head\.obj: expected a head about the speaker's size once its units are mm, "
                                         r"found it 1?\d\d\d(\.\d+)? times the speaker's .*the wrong --units\?$"):
        adapt_package(phantom_package(0, texture_size=16, organs=False), load_head(head, marks, units="m"),
                      where=str(head).rsplit("/", 1)[-1])
    # Through the command: one line, exit 2.
    assert main(["adapt", str(head), str(cloud), "--landmarks", str(marks), "-o", str(tmp_path / "x.cpkg")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and not (tmp_path / "x.cpkg").exists()


def test_the_mouth_s_inside_rides_on_the_jaw_below_its_roof():
    from conformation.adapt.transfer import JAW_ROOF, inside_jaw_weight

    # A mouth 50 mm wide, stomion at the origin: points at heights 0, 7.5 mm (between the two
    # roof heights, halfway) and 15 mm (above the roof).
    landmarks = {"cheilion_l": 0, "cheilion_r": 1, "stomion_upper": 2, "stomion_lower": 3}
    mid = 0.5 * (JAW_ROOF[0] + JAW_ROOF[1]) * 50.0
    points = np.array([[25.0, 0, 0], [-25.0, 0, 0], [0, 0.5, 0], [0, -0.5, 0], [0, -20, -15], [0, mid, -15],
                       [0, 15.0, -15]])
    w = inside_jaw_weight(points, landmarks)
    np.testing.assert_allclose(w[4:], [1.0, 0.5, 0.0], atol=0.02)


def test_a_fleshpoint_speaker_s_unmeasured_inside_gives_way_to_the_jaw(onto_another):
    # Fleshpoints only on the forehead: the speaker's inside motion is interpolated, not measured,
    # so every inside vertex of the head takes the jaw's motion; a phantom speaker (no
    # fleshpoints, its whole surface its own articulation) keeps its inside's motion.
    from dataclasses import replace

    from conformation.adapt.evaluation import phantom_head
    from conformation.adapt.transfer import transfer_articulation
    from conformation.phantom.head import make_phantom, phantom_package

    speaker = phantom_package(0, texture_size=16, organs=False)
    head = phantom_head(make_phantom(3, texture_size=16))
    top = int(np.argmax(np.asarray(speaker.mean)[np.asarray(speaker.faces)].mean(axis=1)[:, 1]))
    measured = replace(speaker, fleshpoints={"forehead": [top, 1 / 3, 1 / 3, 1 / 3]})
    t = transfer_articulation(measured, head.vertices, head.faces, head.landmarks).summary
    plain = onto_another["result"].summary["transfer"]
    assert t["mouth_inside_vertices"] > 0 and t["mouth_inside_on_the_jaw"] == t["mouth_inside_vertices"]
    assert plain["mouth_inside_on_the_jaw"] < 0.5 * plain["mouth_inside_vertices"]
