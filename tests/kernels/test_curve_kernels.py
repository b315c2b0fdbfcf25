"""The curve family (closest points, frames, axial deformers, wires): one specialisation per entry point.

A wire with locators, two wire blends, an axial deformer and a curve's
closest points within a reach are run once with their calls recorded; every
entry point of ``lattices._kernels.curves`` is then called again with its
inputs C-contiguous and writeable, read-only, Fortran-ordered and strided
(`kernel_forms`), which must give the same bits and compile nothing new.
"""

import numpy as np
import pytest

import lattices as lt
from kernel_forms import assert_one_specialisation_per_dtype, record, replay_all
from lattices._kernels import entry_points
from lattices._kernels import curves as family


@pytest.fixture(scope="module")
def calls():
    monkeypatch = pytest.MonkeyPatch()
    rng = np.random.default_rng(3)
    points = rng.uniform(-1.0, 1.0, (600, 3)) * [1.2, 0.5, 0.5]
    x = np.linspace(-1.0, 1.0, 6)
    curve = lt.CatmullRom(np.c_[x, 0.1 * np.sin(2 * x), np.zeros_like(x)])
    with record(monkeypatch) as recorded:
        wire = lt.Wire(curve, radius=0.4, scale=1.2, locators=(lt.Locator(0.5, radius=0.5, twist=0.3),))
        pose = curve.control_points + rng.normal(0.0, 0.05, curve.control_points.shape)
        wire.deform(wire.bind(points), pose)
        other = lt.Wire(lt.Polyline(np.c_[x, np.full_like(x, 0.3), np.zeros_like(x)]), radius=0.3)
        for mode in ("magnitude", "local", "additive"):
            blend = lt.WireDeformer([wire, other], mode=mode, exponent=2.0)
            blend(points, [pose, other.curve.control_points + 0.05])
        axial = lt.AxialDeformer.around(points)
        axial.deform(axial.bind(points), axial.rest + 0.05)
        curve.closest_within(points, 0.3)
    return recorded


def test_every_curve_entry_point_is_reached(calls):
    declared = {k.__name__ for k in entry_points() if k.__module__ == family.__name__}
    assert declared <= {k.__name__ for k, _ in calls}, declared - {k.__name__ for k, _ in calls}


def test_every_form_of_the_inputs_gives_the_same_bits_and_one_specialisation(calls):
    seen = replay_all(calls, "curves")
    for kernel in seen.values():
        assert_one_specialisation_per_dtype(kernel)
    assert {"wire_blend", "add_blend", "lookup_cells", "refine_closest"} <= set(seen)


def test_the_wire_blend_of_a_wire_and_of_a_blend_share_one_specialisation():
    # Posed coefficients computed here (writable), the reference's own (read-only) and a B-spline's.
    x = np.linspace(-1.0, 1.0, 5)
    wire = lt.Wire(lt.CatmullRom(np.c_[x, 0.1 * x * x, np.zeros_like(x)]), radius=0.6)
    points = np.random.default_rng(4).uniform(-1.0, 1.0, (50, 3))
    binding = wire.bind(points)
    reference = wire.curve
    poses = (reference.control_points + 0.1, reference.control_points, lt.CatmullRom(reference.control_points + 0.2))
    for pose in poses:
        wire.deform(binding, pose)
    lt.WireDeformer([wire, wire], mode="local")(points, [reference.control_points + 0.1, reference.control_points])
    assert len(family.wire_blend.signatures) == 1, family.wire_blend.signatures
    assert len(family.add_blend.signatures) == 1, family.add_blend.signatures
