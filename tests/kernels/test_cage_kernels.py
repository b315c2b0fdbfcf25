"""The cage family: mean value coordinates compile one specialisation whatever form the arrays take."""

import numpy as np
import pytest

import lattices as lt
from kernel_forms import assert_one_specialisation_per_dtype, record, replay_all
from lattices._kernels import cages as family
from lattices.deformers.cages import mean_value_coordinates


def test_every_form_of_the_inputs_gives_the_same_bits_and_one_specialisation(monkeypatch):
    points = np.random.default_rng(5).uniform(-0.4, 0.4, (300, 3))
    with record(monkeypatch) as calls:
        cage = lt.Cage.around(points)
        cage.deform(cage.bind(points), cage.rest * 1.1)
        frozen = points.copy()
        frozen.flags.writeable = False
        mean_value_coordinates(frozen[::2], cage.rest, cage.faces)
    seen = replay_all(calls, "cages")
    assert set(seen) == {"mean_value_rows"}
    assert_one_specialisation_per_dtype(family.mean_value_rows)
