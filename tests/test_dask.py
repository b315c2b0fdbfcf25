"""The Dask path equals the in-memory path bit for bit, on a local distributed cluster of 2 workers."""

import numpy as np
import pytest

import lattices as lt
from contract_cases import cases
from lattices.core import deform_chunked

da = pytest.importorskip("dask.array")
distributed = pytest.importorskip("dask.distributed")
ldask = pytest.importorskip("lattices.dask")


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster, distributed.Client(cluster) as client:
        yield client


def _points(n=3000, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 3)) * [1.0, 0.6, 0.8]


@pytest.mark.parametrize("name", ["parallelepiped", "Twist", "Wire", "Wrap"])
def test_dask_on_a_local_cluster_equals_in_memory_bit_for_bit(client, name):
    points = _points()
    spec = cases()[name]
    deformer = spec.build(points)
    pose = spec.random_pose(deformer, np.random.default_rng(1))
    expected = deformer.deform(deformer.bind(points), pose)
    moved = ldask.deform(deformer, da.from_array(points, chunks=(700, 3)), pose, size=256)
    result = client.compute(moved).result()
    assert result.tobytes() == expected.tobytes()


def test_the_deformer_enters_the_graph_once():
    lattice = lt.Parallelepiped.around(_points(), shape=5)
    moved = ldask.deform(lattice, da.from_array(_points(), chunks=(300, 3)), lattice.rest + 0.1)
    graph = dict(moved.__dask_graph__())
    blocks = [key for key in graph if isinstance(key, tuple) and str(key[0]).startswith("_block")]
    assert len(blocks) == 10 and len(graph) == 10 + 10 + 1       # input blocks, deformed blocks, one deformer


def test_split_columns_are_merged_and_bad_input_refused():
    lattice = lt.Parallelepiped.around(_points(), shape=3)
    points = da.from_array(_points(), chunks=(1000, 2))
    assert np.array_equal(ldask.deform(lattice, points).compute(scheduler="sync"), lattice(_points()))
    with pytest.raises(lt.InputError, match="shape"):
        ldask.deform(lattice, da.zeros((10, 2), chunks=5))
    with pytest.raises(lt.InputError, match="pose"):
        ldask.deform(lattice, points, lattice.rest[:-1])
    with pytest.raises(lt.InputError, match=r"the order is deform\(deformer, points, pose\)"):
        ldask.deform(lattice, lattice.rest, points)                  # the order before: pose, then points


def test_deform_chunked_equals_the_whole_call_and_writes_into_out():
    points = _points(2000)
    for name in ("extended", "WireDeformer"):
        spec = cases()[name]
        deformer = spec.build(points)
        pose = spec.random_pose(deformer, np.random.default_rng(2))
        out = np.full_like(points, np.nan)
        assert deform_chunked(deformer, points, pose, size=333, out=out) is out
        assert out.tobytes() == deformer.deform(deformer.bind(points), pose).tobytes()
    with pytest.raises(lt.InputError, match="size"):
        deform_chunked(deformer, points, pose, size=0)
