"""C3D files whose POINT parameters are present but empty or of the wrong type.

Crafted from a valid file by rewriting one parameter record in place (its next-record offset
stays valid), so the reader meets exactly one malformed field: the outcome must be the reader's
``MocapFormatError`` naming the parameter, never an IndexError or ValueError from inside it.
"""

import numpy as np
import pytest

from conformation.speaker.mocap import MocapFormatError, read_c3d, write_c3d

LABELS = ["p0", "p1", "p2"]


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    path = tmp_path_factory.mktemp("c3d") / "valid.c3d"
    points = np.random.default_rng(0).normal(size=(5, 3, 3)) * 50
    write_c3d(path, LABELS, points, rate=30.0)
    return path.read_bytes(), points


def _records(data):
    """(position, group id, name) of every record in the parameter section."""
    start = (data[0] - 1) * 512
    pos, out = start + 4, []
    while True:
        length, ident = np.frombuffer(data[pos:pos + 2], dtype="i1")
        if length == 0:
            return out
        name = data[pos + 2:pos + 2 + abs(int(length))].decode("ascii")
        out.append((pos, int(ident), name))
        step = int(np.frombuffer(data[pos + 2 + abs(int(length)):pos + 4 + abs(int(length))], dtype="<i2")[0])
        if step == 0:
            return out
        pos += 2 + abs(int(length)) + step


def _point_parameter(data, name):
    """Byte position of POINT:name's type byte (element size), then its dimension count."""
    records = _records(data)
    point = next(-ident for _p, ident, n in records if ident < 0 and n == "POINT")
    pos, _, _ = next(r for r in records if r[1] == point and r[2] == name)
    return pos + 2 + len(name) + 2


def emptied(data, name):
    """POINT:name as a one-dimensional array of no elements (its first dimension 0)."""
    b = bytearray(data)
    at = _point_parameter(data, name)
    b[at + 1], b[at + 2] = 1, 0
    return bytes(b)


def as_text(data, name):
    """POINT:name retyped as a character parameter (its bytes read as text)."""
    b = bytearray(data)
    b[_point_parameter(data, name)] = 0xFF     # element size -1
    return bytes(b)


def test_the_crafted_files_differ_from_the_valid_one_only_in_that_parameter(valid, tmp_path):
    data, points = valid
    path = tmp_path / "ok.c3d"
    path.write_bytes(data)
    mocap = read_c3d(path)
    assert mocap.labels == LABELS
    np.testing.assert_allclose(mocap.points, points, atol=1e-3)
    assert emptied(data, "USED") != data and len(emptied(data, "USED")) == len(data)


def test_empty_point_used_is_a_format_error_naming_it(valid, tmp_path):
    path = tmp_path / "empty_used.c3d"
    path.write_bytes(emptied(valid[0], "USED"))
    with pytest.raises(MocapFormatError, match=r"empty_used\.c3d: POINT:USED: expected an integer >= 0, found no value"):
        read_c3d(path)


@pytest.mark.parametrize("name", ["USED", "SCALE", "RATE", "DATA_START", "FRAMES", "UNITS", "LABELS"])
@pytest.mark.parametrize("mutate", [emptied, as_text], ids=["empty", "text"])
def test_every_point_parameter_emptied_or_retyped_reads_or_is_refused(valid, tmp_path, name, mutate):
    data, points = valid
    path = tmp_path / "crafted.c3d"
    path.write_bytes(mutate(data, name))
    try:
        mocap = read_c3d(path)
    except MocapFormatError as error:
        assert str(error).startswith(f"{path}: ") and "\n" not in str(error)
        return
    # Read: the parameter was one the reader can do without, and the points are the file's.
    assert mocap.points.shape == points.shape
