"""The scattered-data family: RBF row passes compile one specialisation whatever form the arrays take."""

import numpy as np

import lattices as lt
from kernel_forms import assert_one_specialisation_per_dtype, record, replay_all
from lattices._kernels import entry_points
from lattices._kernels import scattered as family


def test_every_form_of_the_inputs_gives_the_same_bits_and_one_specialisation(monkeypatch):
    points = np.random.default_rng(6).uniform(-1.0, 1.0, (400, 3))
    with record(monkeypatch) as calls:
        for options in ({}, {"neighbors": 12}):
            rbf = lt.RBF.around(points, **options)
            rbf.deform(rbf.bind(points), rbf.rest + 0.05)
            rbf.deform(rbf.bind(points[::3]), rbf.rest * 0.9)
    seen = replay_all(calls, "scattered")
    assert set(seen) == {k.__name__ for k in entry_points() if k.__module__ == family.__name__}
    for kernel in seen.values():
        assert_one_specialisation_per_dtype(kernel)
