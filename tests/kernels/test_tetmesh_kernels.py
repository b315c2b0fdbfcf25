"""The tetrahedral-mesh family: grid point location and the tetrahedral lattice's deformation compile one
specialisation per entry point whatever form the arrays take."""

import numpy as np
from scipy.spatial import Delaunay

import lattices as lt
from kernel_forms import assert_one_specialisation_per_dtype, record, replay_all
from lattices._kernels import tetmesh as family
from lattices.geometry.tetmesh import locate_points, signed_volumes

ENTRY_POINTS = {"bucket_tets", "locate_in_grid", "add_linear", "add_bezier"}


def _mesh(rng):
    vertices = rng.uniform(-0.6, 0.6, (40, 3))
    tets = Delaunay(vertices).simplices.astype(np.int64)
    flip = signed_volumes(vertices, tets) < 0
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]
    return vertices, tets


def test_every_form_of_the_inputs_gives_the_same_bits_and_one_specialisation(monkeypatch):
    rng = np.random.default_rng(6)
    vertices, tets = _mesh(rng)
    points = rng.uniform(-0.5, 0.5, (500, 3))
    with record(monkeypatch) as calls:
        for degree in (1, 2, 3):
            lattice = lt.Tetrahedral(vertices, tets, degree=degree)
            lattice.deform(lattice.bind(points), lattice.rest + 0.01 * rng.standard_normal(lattice.rest.shape))
        frozen = np.asfortranarray(points)
        frozen.flags.writeable = False
        locate_points(vertices[:, :], tets[:, ::-1][:, [3, 2, 1, 0]], frozen[::3])
    seen = replay_all(calls, "tetmesh")
    assert set(seen) == ENTRY_POINTS
    for name in sorted(ENTRY_POINTS):
        assert_one_specialisation_per_dtype(getattr(family, name))
