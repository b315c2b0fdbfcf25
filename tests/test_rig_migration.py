"""Rig files of format version 1 load into today's classes and deform as they did, bit for bit.

The files under ``tests/data/rigs_v1`` were written by lattices 0.1.0, before
the parameter renames of rig format 2 (see the folder's README); each comes
with the points it deformed when it was written.
"""

import json
from pathlib import Path

import numpy as np
import pytest

import lattices as lt
from lattices import rig

DATA = Path(__file__).parent / "data" / "rigs_v1"
FILES = sorted(DATA.glob("*.json"))


def test_there_are_version_1_rigs():
    assert len(FILES) >= 30
    assert all(json.loads(f.read_text())["version"] == 1 for f in FILES)


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_version_1_rig_deforms_as_written(path):
    points = np.load(DATA / "points.npy")
    expected = np.load(path.with_suffix(".npy"))
    deformers, poses = rig.load(path)
    assert np.array_equal(rig.apply(deformers, poses, points), expected)


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_migrated_rig_saves_as_the_current_version(path, tmp_path):
    deformers, poses = rig.load(path)
    out = rig.save(tmp_path / "again.json", deformers, poses)
    document = json.loads(Path(out).read_text())
    assert document["version"] == rig.VERSION
    again, again_poses = rig.load(out)
    points = np.load(DATA / "points.npy")
    assert [d.fingerprint for d in again] == [d.fingerprint for d in deformers]
    assert np.array_equal(rig.apply(again, again_poses, points), np.load(path.with_suffix(".npy")))


def test_an_old_name_is_refused_in_a_current_rig(tmp_path):
    """Migration applies to old files only: a version-2 file must use today's names."""
    path = next(f for f in FILES if f.stem == "IDW")
    document = json.loads(path.read_text())
    params = document["deformers"][0]["params"]
    assert "power" in params                       # the version-1 name of IDW's exponent
    document["version"] = rig.VERSION
    with pytest.raises(lt.InputError, match="power"):
        rig.from_json(document)


def test_every_kind_loads_in_a_fresh_process():
    """A rig names its kinds; `import lattices` alone must make every one of them known (no kind waits
    for its module to be imported by some other use first)."""
    import subprocess
    import sys

    script = ("import sys, lattices\n"
              "for path in sys.argv[1:]:\n"
              "    lattices.rig.load(path)\n")
    result = subprocess.run([sys.executable, "-c", script, *map(str, FILES)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
