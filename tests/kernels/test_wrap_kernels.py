"""The wrap family: one specialisation per entry point whatever form its arrays take.

Wraps over triangles and mixed polygons, affine and rigid frames, a radius
and the exclusive bind, are run once with their calls recorded; every entry
point of ``lattices._kernels.wraps`` is then called again with its inputs
C-contiguous and writeable, read-only, Fortran-ordered and strided
(`kernel_forms`): the same bits, nothing new compiled.
"""

import numpy as np
import pytest

import lattices as lt
from kernel_forms import assert_one_specialisation_per_dtype, record, replay_all
from lattices._kernels import entry_points
from lattices._kernels import wraps as family


@pytest.fixture(scope="module")
def calls():
    monkeypatch = pytest.MonkeyPatch()
    points = np.asarray(lt.data.load("bunny_coarse").vertices)[::4]
    with record(monkeypatch) as recorded:
        for options in ({}, {"frame": "rigid"}, {"exclusive": True, "radius": 0.05}):
            wrap = lt.Wrap.around(points, **options)
            wrap.deform(wrap.bind(points), wrap.rest * 1.05)
        triangles = lt.Wrap.from_mesh(lt.data.load("bunny_coarse"), 60, radius="auto")
        triangles.deform(triangles.bind(points), triangles.rest + 0.01)
    return recorded


def test_every_wrap_entry_point_is_reached(calls):
    declared = {k.__name__ for k in entry_points() if k.__module__ == family.__name__}
    assert declared <= {k.__name__ for k, _ in calls}, declared - {k.__name__ for k, _ in calls}


def test_every_form_of_the_inputs_gives_the_same_bits_and_one_specialisation(calls):
    seen = replay_all(calls, "wraps")
    for kernel in seen.values():
        assert_one_specialisation_per_dtype(kernel)
    assert {"face_frames", "wrap_deform"} <= set(seen)
