"""The array passes and the affine rows: one specialisation per declared float dtype, whatever the forms."""

import numpy as np

from kernel_forms import as_float32, assert_one_specialisation_per_dtype, replay
from lattices._kernels.affine import affine_rows
from lattices._kernels.arrays import counting_order, finite_copy


def test_finite_copy_serves_float32_and_float64_in_every_form():
    source = np.random.default_rng(7).normal(size=(1000, 3))
    source[700, 1] = np.nan
    for args in ((source, np.empty((1000, 3)), 1e10), (source[:600], np.empty((600, 3)), 1e10)):
        replay(finite_copy, args)
        replay(finite_copy, as_float32(args))
    out = np.empty((1000, 3))
    assert finite_copy(source, out, 1e10) == 700
    assert finite_copy(source[:600], np.empty((600, 3)), 1e10) == -1
    assert_one_specialisation_per_dtype(finite_copy)


def test_counting_order_is_stable_in_every_form():
    keys = np.random.default_rng(8).integers(0, 9, 500)
    replay(counting_order, (keys, 9))
    replay(counting_order, (keys, np.int64(9)))
    order, offsets = counting_order(keys, 9)
    np.testing.assert_array_equal(order, np.argsort(keys, kind="stable"))
    np.testing.assert_array_equal(offsets, np.r_[0, np.cumsum(np.bincount(keys, minlength=9))])
    assert_one_specialisation_per_dtype(counting_order)


def test_affine_rows_in_every_form():
    rng = np.random.default_rng(9)
    for dim in (2, 3):
        replay(affine_rows, (rng.normal(size=(300, dim)), rng.normal(size=(dim, dim)), rng.normal(size=dim),
                             np.empty((300, dim))))
    assert_one_specialisation_per_dtype(affine_rows)
