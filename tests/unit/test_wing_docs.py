"""Each wing of conformation/ names every module it holds, and files say who wrote them."""

import ast
import gzip
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2] / "conformation"
WINGS = sorted(p.parent for p in ROOT.glob("*/__init__.py"))


@pytest.mark.parametrize("wing", WINGS, ids=[w.name for w in WINGS])
def test_the_wing_docstring_names_each_of_its_modules(wing):
    doc = ast.get_docstring(ast.parse((wing / "__init__.py").read_text())) or ""
    modules = sorted(p.stem for p in wing.glob("*.py") if p.stem != "__init__")
    assert [m for m in modules if f":mod:`.{m}`" not in doc] == []
    # And names no module that is not there.
    named = {part.split("`")[0] for part in doc.split(":mod:`.")[1:]}
    assert sorted(named - set(modules)) == []


def test_a_written_nrrd_names_the_module_that_wrote_it(tmp_path):
    from conformation.bones.nrrd import write_nrrd
    from conformation.bones.volume import Volume

    volume = Volume(np.zeros((2, 2, 2)), np.ones(3), np.zeros(3), np.eye(3), "LPS", "test")
    write_nrrd(tmp_path / "v.nrrd", volume)
    head, payload = (tmp_path / "v.nrrd").read_bytes().split(b"\n\n", 1)
    header = head.decode("latin-1").splitlines()
    assert f"# written by talkinghead ({write_nrrd.__module__})" in header
    assert "encoding: gzip" in header and len(gzip.decompress(payload)) == 8 * 2     # 8 int16 voxels
