"""Fuzzing the readers: random truncations, byte flips and field mutations of valid files.

The only outcomes allowed are a valid result or the reader's own input error (an
``InputError``, which the CLI prints in one line); anything else is a traceback a user would see.
Each reader gets a few thousand cases from a fixed seed, so a failure reproduces.
"""

import copy
import json
import zipfile

import numpy as np
import pytest

from runtime import package as pk
from runtime.errors import InputError

from .test_package_markers import with_markers

CASES = 1500


def _unexpected(read, path, outcomes):
    try:
        read(path)
    except InputError:
        return
    except Exception as error:  # noqa: BLE001  (the point: nothing else may escape)
        outcomes.setdefault(f"{type(error).__name__}: {str(error)[:100]}", 0)
        outcomes[f"{type(error).__name__}: {str(error)[:100]}"] += 1


def byte_mutations(data, rng, n):
    """Truncations, and one to eight random byte flips, of ``data``."""
    for _ in range(n):
        b = bytearray(data)
        if rng.random() < 0.3:
            b = b[: int(rng.integers(len(b)))]
        else:
            for _ in range(int(rng.integers(1, 9))):
                b[int(rng.integers(len(b)))] = int(rng.integers(256))
        yield bytes(b)


def test_package_reader_under_byte_flips_and_truncations(tmp_path):
    base = tmp_path / "base.cpkg"
    pk.save_package(with_markers(), base)
    rng = np.random.default_rng(0)
    outcomes = {}
    path = tmp_path / "fuzzed.cpkg"
    for data in byte_mutations(base.read_bytes(), rng, CASES):
        path.write_bytes(data)
        _unexpected(pk.load_package, path, outcomes)
    assert outcomes == {}


VALUES = [None, [], {}, "x", -1, 0, 1e308, -1e308, [[1], [1, 2]], True, [1, "a"], {"a": 1}, 2**70, [None], 0.5]


def _nodes(obj, path=()):
    yield path
    if isinstance(obj, dict):
        for key, value in obj.items():
            yield from _nodes(value, path + (key,))
    elif isinstance(obj, list):
        for i, value in enumerate(obj[:5]):
            yield from _nodes(value, path + (i,))


def test_package_reader_under_manifest_mutations(tmp_path):
    """Fields replaced by values of the wrong type, shape or size, or removed."""
    base = tmp_path / "base.cpkg"
    pk.save_package(with_markers(), base)
    with zipfile.ZipFile(base) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    manifest = json.loads(members["manifest.json"])
    paths = [p for p in _nodes(manifest) if p]
    rng = np.random.default_rng(1)
    outcomes = {}
    path = tmp_path / "fuzzed.cpkg"
    for _ in range(CASES):
        mutated = copy.deepcopy(manifest)
        for _ in range(int(rng.integers(1, 3))):
            where = paths[int(rng.integers(len(paths)))]
            node = mutated
            try:
                for key in where[:-1]:
                    node = node[key]
                if rng.random() < 0.15 and isinstance(node, dict):
                    del node[where[-1]]
                else:
                    node[where[-1]] = copy.deepcopy(VALUES[int(rng.integers(len(VALUES)))])
            except (KeyError, IndexError, TypeError):
                continue
        with zipfile.ZipFile(path, "w") as zf:
            for name, data in members.items():
                zf.writestr(name, json.dumps(mutated) if name == "manifest.json" else data)
        _unexpected(pk.load_package, path, outcomes)
    assert outcomes == {}


@pytest.mark.parametrize("flavour", ["csv", "json"])
def test_track_reader_under_byte_flips_and_truncations(tmp_path, flavour):
    from runtime.tracks import Track, read_track, write_track

    rng = np.random.default_rng(2)
    track = Track(np.arange(20) / 25.0, rng.normal(size=(20, 3)), ("jaw_open", "lip_round", "lip_open"))
    base = tmp_path / f"base.{flavour}"
    write_track(track, base)
    outcomes = {}
    path = tmp_path / f"fuzzed.{flavour}"
    for data in byte_mutations(base.read_bytes(), rng, CASES):
        path.write_bytes(data)
        _unexpected(read_track, path, outcomes)
    assert outcomes == {}


def test_c3d_reader_under_byte_flips_and_truncations(tmp_path):
    """ezc3d crashes or loops on some of these; the project's own reader may not."""
    from conformation.speaker.mocap import read_c3d, write_c3d

    rng = np.random.default_rng(3)
    base = tmp_path / "base.c3d"
    write_c3d(base, [f"p{i:02d}" for i in range(12)], rng.normal(size=(30, 12, 3)) * 50, rate=30.0)
    outcomes = {}
    path = tmp_path / "fuzzed.c3d"
    for data in byte_mutations(base.read_bytes(), rng, CASES):
        path.write_bytes(data)
        _unexpected(read_c3d, path, outcomes)
    assert outcomes == {}


def test_fap_reader_under_byte_flips_and_truncations(tmp_path):
    from runtime.mpeg4.fap_files import FapStream, read_fap, write_fap

    rng = np.random.default_rng(5)
    mask = np.repeat(rng.random((1, 68)) < 0.4, 25, axis=0)
    mask[:, :2] = False                        # FAP 1 and 2 take their own multi-value forms
    mask[:, 2] = True
    values = np.where(mask, np.round(rng.normal(size=(25, 68)) * 100), 0.0)
    base = tmp_path / "base.fap"
    write_fap(FapStream(fps=25.0, mask=mask, values=values, name="fuzz"), base)
    outcomes = {}
    path = tmp_path / "fuzzed.fap"
    for data in byte_mutations(base.read_bytes(), rng, CASES):
        path.write_bytes(data)
        _unexpected(read_fap, path, outcomes)
    assert outcomes == {}


def test_phoneme_reader_under_byte_flips_and_truncations(tmp_path):
    from runtime.lipsync.phonemes import read_phonemes

    rng = np.random.default_rng(6)
    base = tmp_path / "base.tsv"
    base.write_text("".join(f"{0.1 * k:.2f} {0.1 * (k + 1):.2f} {p}\n"
                            for k, p in enumerate(["sil", "hh", "ah", "l", "ow", "m", "ay", "f", "sil"])))
    outcomes = {}
    path = tmp_path / "fuzzed.tsv"
    for data in byte_mutations(base.read_bytes(), rng, CASES):
        path.write_bytes(data)
        _unexpected(read_phonemes, path, outcomes)
    assert outcomes == {}
