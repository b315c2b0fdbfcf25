"""The compiled tensor-lattice paths: fused bind, float32, thread counts.

The fused bind is checked against weights assembled here independently
(parameters by a linear solve, Bernstein terms from binomials, B-splines from
scipy's design matrix, the fade from its definition) and against a binding
built here in numpy (`two_pass_binding`); float32 against float64; the
parallel kernels against the serial ones, bit for bit.
"""

from math import comb

import numpy as np
import pytest
from scipy.interpolate import BSpline

import lattices as lt
from lattices.backends.parallelepiped import BIND_CHUNK, SERIAL_BLOCKS, SERIAL_CHUNKS
from lattices._kernels.tensor_repose import REPOSE_BLOCK
from lattices.errors import InputError

# Every basis, degree, knots and outside policy, in 3-D and 2-D.
CASES = [
    dict(shape=(3, 4, 5)),
    dict(shape=(2, 2, 2)),
    dict(shape=(4, 5, 6), basis="bspline", degree=(1, 2, 3)),
    dict(shape=(6, 6, 7), basis="bspline", degree=(3, 4, 5)),
    dict(shape=(6, 7, 8), basis="bspline", degree=(1, 2, 3), knots="uniform"),
    dict(shape=(7, 7, 7), basis="bspline", degree=(3, 4, 5), knots="uniform"),
    dict(shape=(2, 3), dim=2),
    dict(shape=(5, 6), basis="bspline", degree=(2, 3), dim=2),
    dict(shape=(6, 6), basis="bspline", degree=(1, 3), knots="uniform", dim=2),
]
OUTSIDE = ("identity", "clamp", "fade")


def lattice(case, outside, rotated=True):
    case = dict(case)
    dim = case.pop("dim", 3)
    axes = np.diag([1.2, 0.8, 1.0][:dim])
    if rotated:
        axes = axes + 0.15 * np.tri(dim, dim, -1)      # a sheared parallelepiped
    origin = np.array([-0.1, 0.2, 0.05][:dim])
    return lt.Parallelepiped(origin, axes, outside=outside, fade_distance=0.3, **case)


def points_for(lat, n, seed=0):
    rng = np.random.default_rng(seed)
    params = rng.uniform(-0.25, 1.25, (n, lat.dim))
    params[:20] = np.clip(params[:20], 0, 1)         # points on the faces and corners
    params[:8] = np.round(params[:8])
    return lat.origin + params @ lat.axes


def reference_weights(lat, points):
    """``W[p, control]`` from the definitions, one point at a time."""
    dim = lat.dim
    params = np.linalg.solve(lat.axes.T, (points - lat.origin).T).T
    region = lat.region
    weights = np.zeros((len(points), lat.n_controls))
    for p, x in enumerate(params):
        within = np.all((x >= region[:, 0] - 1e-9) & (x <= region[:, 1] + 1e-9))
        clamped = np.clip(x, region[:, 0], region[:, 1])
        if lat.outside == "identity" and not within:
            continue
        fade = 1.0
        if lat.outside == "fade" and not within:
            distance = np.linalg.norm(points[p] - (lat.origin + clamped @ lat.axes))
            t = np.clip(1.0 - distance / lat.fade_distance, 0.0, 1.0)
            fade = t * t * (3 - 2 * t)
        per_axis = []
        for a in range(dim):
            n, q = lat.shape[a], lat.degree[a]
            if lat.basis == "bernstein":
                s = clamped[a]
                per_axis.append(np.array([comb(q, i) * s ** i * (1 - s) ** (q - i) for i in range(q + 1)]))
            else:
                if lat.knots == "clamped":
                    knots = np.r_[np.zeros(q), np.linspace(0, 1, n - q + 1), np.ones(q)]
                    u = clamped[a]
                else:                                  # cardinal: basis i centred on node i
                    knots = np.arange(n + q + 1) - (q + 1) / 2.0
                    u = clamped[a] * (n - 1)
                u = min(u, knots[n] - 1e-15 * max(1.0, abs(knots[n])))   # the far face belongs to the last span
                per_axis.append(BSpline.design_matrix([u], knots, q).toarray()[0])
        product = per_axis[0]
        for values in per_axis[1:]:
            product = np.multiply.outer(product, values)
        weights[p] = fade * product.ravel()
    return weights


@pytest.mark.parametrize("outside", OUTSIDE)
@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(f"{v}" for v in c.values()))
def test_fused_bind_equals_weights_assembled_independently(case, outside):
    lat = lattice(case, outside)
    points = points_for(lat, 300)
    binding = lat.bind(points)
    expected = reference_weights(lat, points)
    assert np.array_equal(binding.inside, np.abs(expected).sum(axis=1) > 0)
    assert np.abs(binding.weights.toarray() - expected).max() <= 1e-12
    # The binding's layout: rows grouped by cell, increasing within each cell.
    offsets = binding.cell_offset
    for c in range(len(offsets) - 1):
        assert np.all(np.diff(binding.index[offsets[c]:offsets[c + 1]]) > 0)


@pytest.mark.parametrize("outside", OUTSIDE)
@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(f"{v}" for v in c.values()))
def test_float32_agrees_with_float64_and_keeps_its_dtype(case, outside):
    lat = lattice(case, outside)
    points32 = points_for(lat, 400, seed=1).astype(np.float32)
    points64 = points32.astype(np.float64)            # the same points, exactly
    pose = lat.rest + np.random.default_rng(2).normal(0, 0.05, lat.rest.shape)
    b32, b64 = lat.bind(points32), lat.bind(points64)
    assert b32.points.dtype == np.float32 and b64.points.dtype == np.float64
    assert all(b32.arrays[k].dtype == np.float32 for k in b32.arrays if k.startswith(("params", "fade")))
    assert np.array_equal(b32.inside, b64.inside)
    q32, q64 = lat.deform(b32, pose), lat.deform(b64, pose)
    assert q32.dtype == np.float32 and q64.dtype == np.float64
    scale = np.abs(q64).max()
    assert np.abs(q32 - q64).max() <= 1e-6 * scale
    assert np.array_equal(lat.deform(b32, lat.rest), points32)         # identity at rest, exactly
    j32, j64 = lat.jacobian(b32, pose), lat.jacobian(b64, pose)
    assert np.abs(j32 - j64).max() <= 1e-5 * np.abs(j64).max()


def test_float32_binding_round_trips_and_other_backends_compute_in_float64(tmp_path):
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=4)
    points = np.random.default_rng(3).random((50, 3)).astype(np.float32)
    binding = lat.bind(points)
    binding.save(tmp_path / "b.npz")
    loaded = lt.Binding.load(tmp_path / "b.npz")
    assert loaded.points.dtype == np.float32
    pose = lat.rest + 0.1
    assert np.array_equal(lat.deform(loaded, pose), lat.deform(binding, pose))
    moved = lat(points, pose)
    assert moved.dtype == np.float32
    # A back-end without float32 kernels converts (documented on Deformer.bind).
    assert lt.Affine(offset=[0, 0, 1])(points).dtype == np.float64


@pytest.mark.skipif(lt.threads.max_threads() < 2, reason="needs two threads")
@pytest.mark.parametrize("case", [CASES[0], CASES[3], CASES[4], CASES[7]], ids=["bernstein", "bspline", "uniform", "2d"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_serial_and_parallel_kernels_are_bit_identical(case, dtype):
    lat = lattice(case, "fade")
    # Large enough for the parallel paths of bind and deform.
    n = max(SERIAL_CHUNKS * BIND_CHUNK, SERIAL_BLOCKS * REPOSE_BLOCK) * 2
    points = points_for(lat, n, seed=4).astype(dtype)
    pose = lat.rest + np.random.default_rng(5).normal(0, 0.05, lat.rest.shape)
    results = []
    previous = lt.set_threads(1)
    try:
        for threads in (1, lt.threads.max_threads()):
            lt.set_threads(threads)
            binding = lat.bind(points)
            results.append((binding, lat.deform(binding, pose), lat.jacobian(binding, pose)))
    finally:
        lt.set_threads(previous)
    (b1, q1, j1), (b2, q2, j2) = results
    assert sorted(b1.arrays) == sorted(b2.arrays)
    for key in b1.arrays:
        assert np.array_equal(b1.arrays[key], b2.arrays[key]), key
    assert np.array_equal(b1.inside, b2.inside)
    assert np.array_equal(q1, q2) and np.array_equal(j1, j2)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2", None])
def test_set_threads_refuses_non_positive_or_non_integer_counts(bad):
    before = lt.get_threads()
    with pytest.raises(InputError, match="`n`"):
        lt.set_threads(bad)
    assert lt.get_threads() == before


def test_set_threads_refuses_more_than_the_pool_and_returns_the_previous_count():
    before = lt.get_threads()
    with pytest.raises(InputError, match="NUMBA_NUM_THREADS"):
        lt.set_threads(lt.threads.max_threads() + 1)
    assert lt.set_threads(1) == before
    try:
        assert lt.get_threads() == 1
    finally:
        lt.set_threads(before)
    assert lt.get_threads() == before


# Every row length of the contraction: the written-out ones (3-5 taps) and the general path.
WIDTHS = [dict(shape=(3, 2, w)) for w in range(2, 10)] + [
    dict(shape=(4, 5, w + 1), basis="bspline", degree=(2, 3, w)) for w in range(1, 6)]


@pytest.mark.parametrize("case", WIDTHS, ids=lambda c: "-".join(f"{v}" for v in c.values()))
def test_repose_of_every_row_length_equals_independent_weights(case):
    lat = lattice(case, "fade")
    points = points_for(lat, 200, seed=5)
    pose = lat.rest + np.random.default_rng(6).normal(0, 0.05, lat.rest.shape)
    expected = points + reference_weights(lat, points) @ (pose - lat.rest)
    assert np.abs(lat.deform(lat.bind(points), pose) - expected).max() <= 1e-12
    one = lat.rest.copy()
    one[lat.n_controls // 2] += 0.1                       # one control moves: the zero rows are skipped
    expected = points + reference_weights(lat, points) @ (one - lat.rest)
    assert np.abs(lat.deform(lat.bind(points), one) - expected).max() <= 1e-12


@pytest.mark.parametrize("case", [CASES[0], CASES[3]], ids=["bernstein", "bspline"])
def test_windows_group_points_by_cell_window_by_window_and_do_not_change_results(case, monkeypatch):
    from lattices.backends import parallelepiped
    lat = lattice(case, "clamp")
    points = points_for(lat, 3 * BIND_CHUNK + 100, seed=7)
    pose = lat.rest + np.random.default_rng(8).normal(0, 0.05, lat.rest.shape)
    whole = lat.bind(points)
    monkeypatch.setattr(parallelepiped, "BIND_WINDOW", BIND_CHUNK)
    windowed = lat.bind(points)
    offsets = windowed.cell_offset
    window = windowed.index // BIND_CHUNK
    assert len(offsets) - 1 > len(whole.cell_offset) - 1          # cells split by window
    for c in range(len(offsets) - 1):
        rows = windowed.index[offsets[c]:offsets[c + 1]]
        assert np.all(np.diff(rows) > 0) and np.unique(rows // BIND_CHUNK).size == 1
    assert np.all(np.diff(window) >= 0)                              # window by window
    assert np.array_equal(np.sort(windowed.index), np.sort(whole.index))
    assert abs(windowed.weights - whole.weights).max() == 0
    # A point's arithmetic does not depend on its segment: the same bits.
    assert np.array_equal(lat.deform(windowed, pose), lat.deform(whole, pose))
    assert np.array_equal(lat.jacobian(windowed, pose), lat.jacobian(whole, pose))


def test_a_binding_without_the_span_polynomials_says_to_bind_again(tmp_path):
    lat = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=5, basis="bspline", degree=3)
    points = np.random.default_rng(9).random((40, 3))
    binding = lat.bind(points)
    binding.save(tmp_path / "b.npz")
    with np.load(tmp_path / "b.npz", allow_pickle=False) as saved:
        kept = {key: saved[key] for key in saved.files if not key.endswith("coefficients")}
    np.savez(tmp_path / "old.npz", **kept)
    old = lt.Binding.load(tmp_path / "old.npz")
    with pytest.raises(InputError, match="bind the points again"):
        old.weights


# The polynomial re-pose (each cell's displacement by nested Horner) against the basis-value
# contraction and the independent weights: every degree it takes (Bernstein 1-7, B-splines 1-5 per axis).
POLYNOMIAL = [dict(shape=(2, 8, w)) for w in range(2, 9)] + [
    dict(shape=(6, 5, w + 2), basis="bspline", degree=(3, 2, w)) for w in range(1, 6)] + [
    dict(shape=(8, 7, 6), basis="bspline", degree=(5, 4, 2), knots="uniform")]


def repose_by(monkeypatch, path, lat, binding, pose):
    """``lat.deform(binding, pose)`` by the polynomial path (``"polynomial"``) or the basis values (``"basis"``)."""
    from lattices.backends import parallelepiped
    monkeypatch.setattr(parallelepiped, "DENSE_ROWS", 0.0 if path == "polynomial" else 2.0)
    try:
        return lat.deform(binding, pose)
    finally:
        monkeypatch.undo()


@pytest.mark.parametrize("case", POLYNOMIAL, ids=lambda c: "-".join(f"{v}" for v in c.values()))
def test_polynomial_repose_equals_the_basis_contraction_and_independent_weights(case, monkeypatch):
    lat = lattice(case, "fade")
    points = points_for(lat, 300, seed=10)
    weights = reference_weights(lat, points)
    binding = lat.bind(points)
    dense = lat.rest + np.random.default_rng(11).normal(0, 0.05, lat.rest.shape)
    one = lat.rest.copy()
    one[lat.n_controls // 3] += 0.1
    for pose in (dense, one):
        expected = points + weights @ (pose - lat.rest)
        by_polynomial = repose_by(monkeypatch, "polynomial", lat, binding, pose)
        by_basis = repose_by(monkeypatch, "basis", lat, binding, pose)
        assert np.abs(by_polynomial - expected).max() <= 1e-12
        assert np.abs(by_basis - expected).max() <= 1e-12
    points32 = points.astype(np.float32)
    q32 = repose_by(monkeypatch, "polynomial", lat, lat.bind(points32), dense)
    q64 = points32.astype(np.float64) + reference_weights(lat, points32.astype(np.float64)) @ (dense - lat.rest)
    assert q32.dtype == np.float32
    assert np.abs(q32 - q64).max() <= 1e-6 * np.abs(q64).max()


def spy_on(monkeypatch, factory, call):
    """Make ``parallelepiped.<factory>`` hand out kernels that run ``call(kernel, args)`` instead of ``kernel(*args)``."""
    from lattices.backends import parallelepiped
    make = getattr(parallelepiped, factory)
    monkeypatch.setattr(parallelepiped, factory, lambda *widths: lambda *args: call(make(*widths), args))


def test_a_partial_edit_takes_both_paths_and_each_cell_gets_its_own(monkeypatch):
    from lattices.backends import parallelepiped
    lat = lattice(dict(shape=(8, 7, 6), basis="bspline", degree=3), "clamp")
    points = points_for(lat, 2000, seed=12)
    pose = lat.rest.copy().reshape(*lat.shape, 3)
    pose[:4] += np.random.default_rng(13).normal(0, 0.05, pose[:4].shape)   # a dense edit of one end
    pose[7, 3, 2] += 0.2                                                     # a single control at the other
    pose = pose.reshape(-1, 3)
    binding = lat.bind(points)
    moved = np.any((pose - lat.rest).reshape(*lat.shape, 3) != 0, axis=-1)
    dense = lat._dense_cells(moved, binding.cell_start)
    assert dense.any() and not dense.all()
    calls = []
    for name in ("polynomial_kernel", "contraction_kernel"):
        spy_on(monkeypatch, name, lambda kernel, args: (calls.append(kernel.__name__), kernel(*args))[1])
    result = lat.deform(binding, pose)
    assert set(calls) == {"add_polynomial_3d", "add_contraction_3d"}
    expected = points + reference_weights(lat, points) @ (pose - lat.rest)
    assert np.abs(result - expected).max() <= 1e-12


def test_the_plan_of_a_whole_lattice_repose_is_made_once_and_gives_the_bits_of_a_fresh_one(monkeypatch):
    from lattices.backends import parallelepiped
    lat = lattice(dict(shape=(7, 6, 6), basis="bspline", degree=3), "fade")
    points = points_for(lat, 3000, seed=19)
    rng = np.random.default_rng(20)
    first_pose, pose = (lat.rest + rng.normal(0, 0.05, lat.rest.shape) for _ in range(2))
    binding = lat.bind(points)
    lat.deform(binding, first_pose)
    plans = []
    planner = parallelepiped.blocks_of_cells
    monkeypatch.setattr(parallelepiped, "blocks_of_cells", lambda *a, **k: (plans.append(1), planner(*a, **k))[1])
    again = lat.deform(binding, pose)
    assert plans == []                                                       # the cached plan
    assert all(not a.flags.writeable for a in binding.cache["polynomial_plan"] if isinstance(a, np.ndarray))
    assert np.array_equal(again, lat.deform(lat.bind(points), pose))         # a fresh binding plans anew
    assert plans
    partial = lat.rest.copy()
    partial[:36 * 3] = pose[:36 * 3]                                         # a dense edit of one end only
    reference = points + reference_weights(lat, points) @ (partial - lat.rest)
    assert np.abs(lat.deform(binding, partial) - reference).max() <= 1e-12    # not the whole lattice's plan


@pytest.mark.parametrize("outside", ["fade", "identity"])      # displacements added, positions written
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_rows_written_in_order_are_the_bits_of_the_scattered_writes(dtype, outside, monkeypatch):
    from lattices.backends import parallelepiped
    lat = lattice(dict(shape=(6, 6, 6), basis="bspline", degree=3), outside)
    monkeypatch.setattr(parallelepiped, "BIND_WINDOW", BIND_CHUNK)        # several windows
    points = points_for(lat, 5 * BIND_CHUNK + 77, seed=14).astype(dtype)
    pose = lat.rest + np.random.default_rng(15).normal(0, 0.05, lat.rest.shape)
    binding = lat.bind(points)
    assert binding.meta["window"] == BIND_CHUNK
    windows, positions = [], []

    def spy(kernel, args):
        windows.append(args[-3])
        positions.append(args[-4])
        return kernel(*args)

    spy_on(monkeypatch, "polynomial_kernel", spy)
    in_order = lat.deform(binding, pose)
    assert windows == [BIND_CHUNK]                                          # no fall-back: rows in order
    assert positions == [outside == "identity"]
    slot = binding.cache["polynomial_plan"][-1]
    assert np.array_equal(slot[binding.index], np.arange(binding.index.size))
    assert np.all(np.delete(slot, binding.index) == -1)                    # the rows not bound

    def scattered(kernel, args):
        return kernel(*args[:-3], 0, args[-2], args[-1])

    def inverted(kernel, args):                                            # each task inverts its rows
        return kernel(*args[:-2], np.zeros(0, np.int32), args[-1])

    for variant in (scattered, inverted):
        monkeypatch.undo()
        monkeypatch.setattr(parallelepiped, "BIND_WINDOW", BIND_CHUNK)
        spy_on(monkeypatch, "polynomial_kernel", variant)
        assert np.array_equal(lat.deform(binding, pose), in_order)
    # A binding grouped by other windows than it says (as an older one may be) gets scattered writes.
    monkeypatch.undo()
    spy_on(monkeypatch, "polynomial_kernel", spy)
    windows.clear()
    other = parallelepiped.TensorBinding(binding.kind, binding.fingerprint, binding.points, binding.inside,
                                         binding.n_controls, None, dict(binding.arrays),
                                         {**binding.meta, "window": BIND_CHUNK // 4})
    assert np.array_equal(lat.deform(other, pose), in_order)
    assert windows == [0]


def test_widest_vectors_marks_the_function_that_calls_it_and_changes_no_result():
    import numba as nb
    from lattices._kernels.intrinsics import fma, widest_vectors

    @nb.njit
    def wide(a, b, out):
        widest_vectors()
        for p in range(a.size):
            out[p] = fma(a[p], b[p], out[p])

    @nb.njit
    def plain(a, b, out):
        for p in range(a.size):
            out[p] = fma(a[p], b[p], out[p])
    a, b = np.random.default_rng(16).random((2, 1001))
    out_wide, out_plain = np.ones(1001), np.ones(1001)
    wide(a, b, out_wide)
    plain(a, b, out_plain)
    assert np.array_equal(out_wide, out_plain)
    ir_wide, = wide.inspect_llvm().values()
    ir_plain, = plain.inspect_llvm().values()
    assert '"prefer-vector-width"="512"' in ir_wide and '"min-legal-vector-width"="512"' in ir_wide
    assert "prefer-vector-width" not in ir_plain


def two_pass_binding(lat, points):
    """The binding's arrays, inside flags and window built in numpy: locate every point, then sort by window and cell.

    The same arithmetic as the bind kernel, in the same order (float64
    parameters, sums left to right, no fused multiply-adds), so the same
    bits; then a stable sort of the influenced points by (window, cell),
    empty segments dropped.
    """
    from lattices.backends import parallelepiped
    constants = lat._kernel_constants()
    n, dim = points.shape
    x = points.astype(np.float64)
    low, high = constants["low"], constants["high"]
    params = np.empty((dim, n))
    within = np.ones(n, dtype=bool)
    for a in range(dim):
        if dim == 3:
            d = x - lat.origin
            s = lat._inverse[a, 0] * d[:, 0] + lat._inverse[a, 1] * d[:, 1] + lat._inverse[a, 2] * d[:, 2]
        else:
            s = 0.0
            for j in range(dim):
                s = s + lat._inverse[a, j] * (x[:, j] - lat.origin[j])
        within &= (s >= low[a] - parallelepiped.BOUNDARY_TOLERANCE) & (s <= high[a] + parallelepiped.BOUNDARY_TOLERANCE)
        params[a] = np.minimum(np.maximum(s, low[a]), high[a])
    fade = np.where(within, 1.0, 1.0 if lat.outside == "clamp" else 0.0)
    if lat.outside == "fade":
        squared = 0.0
        for j in range(dim):
            corner = lat.origin[j]
            for a in range(dim):
                corner = corner + params[a] * lat.axes[a, j]
            squared = squared + (x[:, j] - corner) ** 2
        t = np.minimum(np.maximum(1.0 - np.sqrt(squared) / lat.fade_distance, 0.0), 1.0)
        fade = np.where(within, 1.0, t * t * (3.0 - 2.0 * t))
    inside = fade > 0.0
    cell = np.zeros(n, dtype=np.int64)
    starts = np.zeros((dim, n), dtype=np.int64)
    for a in range(dim):
        knots_n, degree = constants["n_knots"][a], constants["degree"][a]
        if knots_n > 0:
            guess = (constants["scale"][a] * params[a] - constants["knots"][a, degree]) * constants["reciprocal"][a]
            last = knots_n - degree - 2
            span = np.where(guess > 0.0, degree + np.minimum(guess, last - degree).astype(np.int64), degree)
            starts[a] = span - degree
        cell = cell * constants["spans"][a] + starts[a]
    _, window = lat._chunk_and_window(n)
    rows = np.flatnonzero(inside)
    segment = (rows // window) * int(np.prod(lat._spans)) + cell[rows]
    order = np.argsort(segment, kind="stable")
    rows, segment = rows[order], segment[order]
    keys, counts = np.unique(segment, return_counts=True)
    arrays = {"index": rows, "params": params[:, rows].astype(points.dtype),
              "cell_start": np.stack(np.unravel_index(keys % int(np.prod(lat._spans)), lat._spans), axis=1),
              "cell_offset": np.r_[0, np.cumsum(counts)]}
    if lat.outside == "fade":
        arrays["fade"] = fade[rows].astype(points.dtype)
    return arrays, inside, window


@pytest.mark.parametrize("outside", OUTSIDE)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("case", [0, 3, 8])
def test_the_one_pass_bind_equals_a_binding_built_in_numpy(case, outside, dtype):
    # Case 0 has one cell (rows written straight away), 3 and 8 many (sorted by cell per window).
    from lattices.backends import parallelepiped
    lat = lattice(CASES[case], outside)
    points = points_for(lat, 3 * parallelepiped.BIND_WINDOW + 555, seed=17).astype(dtype)
    one = lat.bind(points)
    expected, inside, window = two_pass_binding(lat, points)
    for key, value in expected.items():
        assert one.arrays[key].dtype == value.dtype or key in ("cell_start", "cell_offset"), key
        assert np.array_equal(one.arrays[key], value), key
        assert one.arrays[key].flags.c_contiguous, key
    assert sorted(one.arrays) == sorted(set(expected) | set(parallelepiped.BASIS_KEYS))
    assert np.array_equal(one.inside, inside) and one.meta["window"] == window
    if outside != "clamp":
        assert one.index.size < len(points)              # some points out: the windows were moved together
    cells = int(np.prod(lat._spans))
    assert len(one.cell_offset) - 1 == 4 if cells == 1 else len(one.cell_offset) - 1 > 4 * cells // 2
    assert np.all(np.diff(one.cell_offset) > 0)          # no empty segment is stored


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("width", [4, 5])
def test_the_fused_cubic_and_quartic_passes_give_the_bits_of_the_row_by_row_horner(width, dtype):
    # A zero leading coefficient on the last axis adds only exact operations (0 t + c = c), so the
    # (w, w, w + 1) polynomial, which takes the row-by-row path, must give the bits of the fused (w, w, w) pass.
    from lattices._kernels.tensor_repose import polynomial_kernel
    rng = np.random.default_rng(18)
    n, cells = 3000, 3
    params = rng.random((3, n)).astype(dtype)
    cut = np.array([0, 700, 1000, 1800, 2600, n])
    first, last = cut[:-1].astype(np.int64), cut[1:].astype(np.int64)
    groups = np.array([0, 2, first.size], dtype=np.int64)
    cell = np.array([0, 1, 2, 0, 1], dtype=np.int64)
    poly = rng.normal(0, 0.1, (cells, width, width, width, 3))
    padded = np.concatenate([poly, np.zeros((cells, width, width, 1, 3))], axis=3)
    lead = np.array([1.0, 2.0, 0.5], dtype=dtype)
    center = rng.random((cells, 3)).astype(dtype)
    rows = rng.permutation(n).astype(np.int64)
    base = rng.random((n, 3)).astype(dtype)
    results = []
    for q in (poly, padded):
        out = np.zeros((n, 3), dtype=dtype)
        polynomial_kernel(*q.shape[2:4])(params, first, last, groups, cell, q.astype(dtype), lead, center, rows,
                                         np.zeros(0, dtype), base, out, False, 0, np.zeros(0, np.int32),
                                         np.zeros(2, dtype=bool))
        results.append(out)
    assert np.array_equal(results[0], results[1])
    owner = np.repeat(cell, last - first)                                   # each bound row's cell
    s = params.astype(np.float64).T * lead - center[owner]
    powers = s[:, :, None] ** np.arange(width)                               # (n, axis, power)
    expected = np.einsum("pi,pj,pk,pijke->pe", powers[:, 0], powers[:, 1], powers[:, 2], poly[owner])
    assert np.allclose(results[0][rows] - base[rows], expected.astype(dtype), atol=1e-5 if dtype == np.float32 else 1e-12)


def _spy_positions(monkeypatch):
    """Record, per polynomial re-pose, whether the kernel was asked to write positions."""
    from lattices.backends import parallelepiped
    seen = []
    spy_on(monkeypatch, "polynomial_kernel", lambda kernel, args: (seen.append(args[-4]), kernel(*args))[1])
    return seen


def _displacements_added(lat, binding, pose, monkeypatch):
    """The re-pose with the displacements added to the points (positions never written)."""
    from lattices.backends import parallelepiped
    with monkeypatch.context() as patch:
        method = parallelepiped.Parallelepiped._add_polynomials
        patch.setattr(parallelepiped.Parallelepiped, "_add_polynomials", lambda self, *a: method(self, *a[:6]))
        return lat.deform(binding, pose)


def _few_outside(lat, n, seed):
    """Points inside the region but for 1% a little outside, 8 on corners and 12 on faces."""
    rng = np.random.default_rng(seed)
    unit = rng.uniform(0.02, 0.98, (n, lat.dim))
    unit[:n // 100, 0] = rng.choice([-0.1, 1.1], n // 100)
    unit[-8:] = np.round(rng.random((8, lat.dim)))
    unit[-20:-8, 0] = 1.0
    low, high = lat.region.T
    return lat.origin + (low + unit * (high - low)) @ lat.axes


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("outside", ["identity", "clamp"])
@pytest.mark.parametrize("case", [0, 3, 5])
def test_positions_written_without_reading_the_points_agree_with_displacements_added(case, outside, dtype,
                                                                                      monkeypatch):
    lat = lattice(CASES[case], outside)
    points = _few_outside(lat, 4000, seed=21).astype(dtype)
    pose = lat.rest + np.random.default_rng(22).normal(0, 0.05, lat.rest.shape)
    binding = lat.bind(points)
    rows = binding.index[lat._clamped_places(binding)]
    assert np.all((rows < 40) | (rows >= 4000 - 20)) and rows.size <= binding.index.size // 16
    assert np.isin(np.arange(40), rows).all() == (outside == "clamp")  # the 1% out: clamped, or not bound
    seen = _spy_positions(monkeypatch)
    result = lat.deform(binding, pose)
    assert seen == [True] and result.dtype == dtype
    added = _displacements_added(lat, binding, pose, monkeypatch)
    scale = np.abs(added).max()
    assert np.abs(result - added).max() <= 8 * np.finfo(dtype).eps * scale   # a few units in the last place
    expected = points.astype(np.float64) + reference_weights(lat, points.astype(np.float64)) @ (pose - lat.rest)
    tolerance = 1e-12 if dtype == np.float64 else 1e-6 * scale
    assert np.abs(result - expected).max() <= tolerance
    assert np.array_equal(result, lat.deform(binding, pose))              # same inputs, same bits


def test_positions_are_not_written_for_fades_or_many_clamped_points(monkeypatch):
    seen = _spy_positions(monkeypatch)
    for outside in ("fade", "clamp"):
        lat = lattice(CASES[3], outside)
        points = points_for(lat, 3000, seed=23)                          # most points outside
        pose = lat.rest + np.random.default_rng(24).normal(0, 0.05, lat.rest.shape)
        expected = points + reference_weights(lat, points) @ (pose - lat.rest)
        assert np.abs(lat.deform(lat.bind(points), pose) - expected).max() <= 1e-12
    assert seen == [False, False]


def test_a_partial_edit_writes_positions_and_fixes_only_its_own_clamped_points(monkeypatch):
    lat = lattice(dict(shape=(8, 7, 6), basis="bspline", degree=3), "identity")
    points = _few_outside(lat, 3000, seed=25)
    pose = lat.rest.copy().reshape(*lat.shape, 3)
    pose[:4] += np.random.default_rng(26).normal(0, 0.05, pose[:4].shape)   # a dense edit of one end
    pose = pose.reshape(-1, 3)
    seen = _spy_positions(monkeypatch)
    binding = lat.bind(points)
    result = lat.deform(binding, pose)
    assert seen == [True]
    expected = points + reference_weights(lat, points) @ (pose - lat.rest)
    assert np.abs(result - expected).max() <= 1e-12
    untouched = np.all(expected == points, axis=1)
    assert untouched.any() and np.array_equal(result[untouched], points[untouched])


@pytest.mark.parametrize("widths", [(4, 4, 4), (2, 3, 4), (5, 3, 2)])
def test_cell_polynomials_shared_stages_give_the_bits_of_each_cell_on_its_own(widths):
    # The oracle: each cell sum-factorised on its own block, one axis at a time, each sum in increasing r.
    from lattices._kernels.tensor_repose import cell_polynomials
    rng = np.random.default_rng(27)
    shape = (7, 6, 8)
    grid = rng.normal(0, 0.1, (*shape, 3))
    spans = [n - w + 1 for n, w in zip(shape, widths)]
    width = max(widths)
    monomials = np.zeros((3, max(spans), width, width))
    for a, (w, n) in enumerate(zip(widths, spans)):
        monomials[a, :n, :w, :w] = rng.normal(0, 1, (n, w, w))
    every = np.stack(np.meshgrid(*[np.arange(n) for n in spans], indexing="ij"), axis=-1).reshape(-1, 3)
    starts = every[rng.choice(len(every), len(every) // 3, replace=False)]   # some cells, in any order
    out = np.empty((len(starts), *widths, 3))
    cell_polynomials(grid, starts, monomials, out)
    w0, w1, w2 = widths
    for c, (i0, j0, k0) in enumerate(starts):
        block = grid[i0:i0 + w0, j0:j0 + w1, k0:k0 + w2]
        m0, m1, m2 = monomials[0, i0, :w0, :w0], monomials[1, j0, :w1, :w1], monomials[2, k0, :w2, :w2]
        first = np.zeros((w0, w1, w2, 3))
        for r in range(w2):
            first = first + m2[r][None, None, :, None] * block[:, :, r, None, :]
        second = np.zeros((w0, w1, w2, 3))
        for r in range(w1):
            second = second + m1[r][None, :, None, None] * first[:, r, None, :, :]
        expected = np.zeros((w0, w1, w2, 3))
        for r in range(w0):
            expected = expected + m0[r][:, None, None, None] * second[r, None, :, :, :]
        assert np.array_equal(out[c], expected), c


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_on_edge_flags_exactly_the_rows_with_a_parameter_on_a_bound(dtype):
    from lattices._kernels.tensor_repose import EDGE_ROWS, on_edge
    rng = np.random.default_rng(28)
    n = 2 * EDGE_ROWS + 123                                          # several tasks and a short one
    low, high = np.array([0.0, 0.25, -1.0], dtype=dtype), np.array([1.0, 0.75, 2.0], dtype=dtype)
    params = (low[:, None] + rng.random((3, n)) * (high - low)[:, None]).astype(dtype)
    hit = rng.choice(n, 300, replace=False)
    axis = rng.integers(0, 3, 300)
    params[axis, hit] = np.where(rng.random(300) < 0.5, low[axis], high[axis])
    flags = np.ones(n, dtype=bool)                                         # every entry written
    on_edge(params, low, high, flags)
    expected = np.any((params == low[:, None]) | (params == high[:, None]), axis=0)
    assert expected.sum() >= 100 and np.array_equal(flags, expected)
