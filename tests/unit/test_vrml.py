"""The MPEG-4 song head: VRML97 mesh, XfaceEd FDP points, FAPUs from the mesh vs song.fdp."""

import json
from pathlib import Path

import numpy as np
import pytest

from conformation.vrml import VrmlError, read_fdp, read_vrml, song_generic_mesh
from runtime.mpeg4.basis import fapu_distances

SONG = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mpeg4" / "song"


@pytest.fixture(scope="module")
def song():
    if not (SONG / "song.WRL").is_file():
        pytest.skip(f"{SONG} is absent (CI provides it)")
    landmarks = json.loads((SONG / "landmarks.json").read_text())["landmarks"]
    return song_generic_mesh(SONG / "song.WRL", SONG / "song.fdp", landmarks=landmarks)


@pytest.mark.data
def test_mesh_and_feature_points(song):
    mesh, fdp, positions, fdp_file = song
    assert len(np.unique(mesh.source_index)) == 2916  # the head's Coordinate points, all used
    assert mesh.faces.max() < len(mesh.vertices) and mesh.uv.shape == (len(mesh.vertices), 2)
    assert mesh.texture == "front.tga"
    # 2.2 is point 18 of song_head (song.fdp), at the upper inner lip, on the midline
    np.testing.assert_allclose(mesh.vertices[fdp["2.2"]], [0, -27.44, 44.07])
    assert positions["8.3"][0] > 0 > positions["8.4"][0]  # left corner is +x
    assert "3.5" in positions and "3.5" not in fdp          # the pupil lies on the eyeball
    assert fdp_file.fapu0["MW0"] == 24.9496


@pytest.mark.data
@pytest.mark.parametrize("unit", ["IRISD", "ENS", "MW"])
def test_fapu_from_the_mesh_reproduce_song_fdp(song, unit):
    _, _, positions, fdp_file = song
    assert fapu_distances(positions)[unit] == pytest.approx(fdp_file.fapu0[unit + "0"], rel=0.05)


@pytest.mark.data
@pytest.mark.xfail(reason="song.fdp's ES0 (35.31) and MNS0 (13.95) are not the Table C.2 distances of its "
                   "own points (32.72 pupil to pupil; 8.86 from 9.15 = subnasale to 2.2)", strict=True)
@pytest.mark.parametrize("unit", ["ES", "MNS"])
def test_fapu_known_disagreements(song, unit):
    _, _, positions, fdp_file = song
    assert fapu_distances(positions)[unit] == pytest.approx(fdp_file.fapu0[unit + "0"], rel=0.05)


def test_small_vrml_splits_uv_seams_and_fans_polygons(tmp_path):
    p = tmp_path / "q.wrl"
    p.write_text("#VRML V2.0 utf8\nDEF quad Transform { translation 1 0 0 scale 2 2 2 children [ Shape {\n"
                 "geometry DEF quad-FACES IndexedFaceSet { coord Coordinate { point [ 0 0 0, 1 0 0, 1 1 0, 0 1 0 ] }\n"
                 "texCoord TextureCoordinate { point [ 0 0, 1 0, 1 1, 0 1, 0.5 0.5 ] }\n"
                 "coordIndex [ 0 1 2 3 -1 0 2 3 -1 ] texCoordIndex [ 0 1 2 3 -1 4 2 3 -1 ] } } ] }\n")
    part = read_vrml(p)["quad"]
    assert len(part.faces) == 3                      # a quad fan (2) + a triangle
    assert len(part.vertices) == 5                   # point 0 has two UVs: split
    np.testing.assert_allclose(part.vertices[1], [3, 0, 0])  # scale then translate
    assert part.source_index.tolist() == [0, 1, 2, 3, 0]


def test_errors(tmp_path):
    p = tmp_path / "bad.wrl"
    p.write_text("#VRML V1.0 ascii\n")
    with pytest.raises(VrmlError, match="V2.0"):
        read_vrml(p)
    f = tmp_path / "bad.fdp"
    f.write_text("<xfdp><head><fapu ES0='x'/></head></xfdp>")
    with pytest.raises(VrmlError, match="ES0"):
        read_fdp(f)
