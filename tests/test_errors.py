"""The shared validators' ranges: far coordinates and huge integers are named `InputError`s, everywhere.

Every deformer the contract suite knows is run with a far point: whatever its
geometry (squared distances, Voronoi cells, kernels, cross products), the
answer is the same refusal naming `points` and the row, and never NaN, a raw
`IndexError`, a scipy error or a crash.
"""

import re
import subprocess
import sys

import numpy as np
import pytest

import lattices as lt
from contract_cases import cases
from lattices import errors
from lattices.errors import InputError
from lattices.geometry.points import FAST_COPY, checked_points

CASES = cases()
FAR = 1e200                      # |x|^2 overflows float64


def _points(seed=0, n=300):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n, 3)) * [1.0, 0.6, 0.8]


def _others():
    """Deformers outside the contract cases that the far-point fuzz found breaking."""
    return {"DeCasteljauFFD": lambda points: lt.DeCasteljauFFD([-1.0, 0.0, 0.0], [2.0, 0.0, 0.0], degree=4)}


BUILDS = {**{name: case.build for name, case in CASES.items()}, **_others()}


@pytest.fixture(scope="module")
def deformers():
    points = _points()
    return {name: build(points) for name, build in BUILDS.items()}


# -- far points -----------------------------------------------------------------
@pytest.mark.parametrize("name", list(BUILDS))
def test_a_far_point_is_an_input_error_naming_points_and_the_row(deformers, name):
    deformer = deformers[name]
    points = np.array([[0.1, 0.2, 0.3], [FAR, 0.3, -0.2], [0.0, 0.0, 0.0]])
    with pytest.raises(InputError, match=r"`points` coordinates must be at most 1e\+100 .*row 1 is"):
        deformer.bind(points)
    with pytest.raises(InputError, match=r"`points`.*row 1"):
        deformer(points)


@pytest.mark.parametrize("name", list(BUILDS))
def test_a_point_at_the_limit_is_deformed_finitely_or_refused_by_name(deformers, name):
    # MAX_COORDINATE is the promise: below it no formula overflows silently.  A point
    # there may be refused (a high-degree extrapolation overflows), but only by name.
    deformer = deformers[name]
    limit = errors.MAX_COORDINATE
    points = np.array([[0.1, 0.2, 0.3], [limit, 0.3, -0.2], [-limit, limit, limit]])
    try:
        binding = deformer.bind(points)
    except InputError as error:
        assert re.search(r"`points`.*row [12]\b", str(error)), error          # one of the far rows
        return
    moved = deformer.deform(binding, deformer.rest)
    assert np.isfinite(moved).all()
    np.testing.assert_allclose(moved, points, rtol=1e-9, atol=1e-9)


def _far_pose(deformer):
    """The rest pose with one far control, or None where the pose holds no coordinates."""
    rest = deformer.rest
    if isinstance(rest, np.ndarray):
        pose = np.array(rest, dtype=np.float64)
        pose.reshape(-1)[pose.size // 2] = FAR
        return pose
    if isinstance(deformer, lt.Wire):
        curve = np.array(rest["curve"])
        curve[1, 0] = FAR
        return {**rest, "curve": curve}
    if isinstance(deformer, lt.WireDeformer):
        return [_far_pose(wire) for wire in deformer.wires]
    return None


@pytest.mark.parametrize("name", list(BUILDS))
def test_a_far_pose_is_an_input_error(deformers, name):
    deformer = deformers[name]
    pose = _far_pose(deformer)
    if pose is None:
        pytest.skip("the pose holds parameters, not coordinates")
    binding = deformer.bind(_points(1, 20))
    with pytest.raises(InputError, match=r"at most 1e\+100 in magnitude"):
        deformer.deform(binding, pose)


def _with_far_row(array, row=1):
    array = np.array(array, dtype=np.float64)
    array.reshape(-1, array.shape[-1])[row, 0] = FAR
    return array


CONTROLS = {
    "Dirichlet": lambda d: lt.Dirichlet(_with_far_row(d["dirichlet"].rest)),
    "RBF": lambda d: lt.RBF(_with_far_row(d["RBF"].rest)),
    "IDW": lambda d: lt.IDW(_with_far_row(d["IDW"].rest)),
    "Cage": lambda d: lt.Cage(_with_far_row(d["Cage"].rest), d["Cage"].faces),
    "Tetrahedral": lambda d: lt.Tetrahedral(_with_far_row(d["tetrahedral"].rest), d["tetrahedral"].cells),
    "LinearBlendSkinning": lambda d: lt.LinearBlendSkinning(_with_far_row(d["LinearBlendSkinning"].bones)),
    "Wire": lambda d: lt.Wire(lt.CatmullRom(_with_far_row(d["Wire"].curve.control_points)), radius=0.5),
    "Wrap": lambda d: lt.Wrap(_with_far_row(d["Wrap"].rest), d["Wrap"]._faces, radius=0.75),
}


@pytest.mark.parametrize("name", list(CONTROLS))
def test_far_controls_are_refused_when_built(deformers, name):
    # Control points, sites, cage and wrap vertices, bones and curves go through the same validators.
    with pytest.raises(InputError, match=r"at most 1e\+100 in magnitude"):
        CONTROLS[name](deformers)


@pytest.mark.parametrize("check", [errors.as_points, checked_points])
@pytest.mark.parametrize("n", [5, FAST_COPY + 5])          # checked_points: the plain and the compiled path
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_as_points_refuses_the_first_far_or_non_finite_row(check, n, dtype):
    points = np.zeros((n, 3), dtype=dtype)
    assert check(points, float32=True).dtype == dtype
    edge = points.copy()
    edge[n - 1] = -np.finfo(dtype).max if dtype == np.float32 else -errors.MAX_COORDINATE
    assert np.array_equal(check(edge, float32=True), edge)      # the limit itself is accepted
    if dtype == np.float64:
        far = points.copy()
        far[n - 2, 1] = np.nextafter(errors.MAX_COORDINATE, np.inf)
        far[n - 1, 0] = np.nan                                                # a later bad row is not reported
        with pytest.raises(InputError, match=rf"`points` coordinates must be at most 1e\+100 .*row {n - 2} is"):
            check(far)
    bad = points.copy()
    bad[n - 3, 2] = np.inf
    bad[n - 1, 0] = np.nan
    with pytest.raises(InputError, match=rf"`points` must be finite, row {n - 3} is"):
        check(bad, float32=True)


def test_importing_the_validators_starts_no_compiled_kernel():
    # lattices/__init__ imports every deformer: load errors.py on its own to see what it needs.
    code = ("import sys, importlib.util\n"
            f"spec = importlib.util.spec_from_file_location('lattices_errors_alone', {errors.__file__!r})\n"
            "module = importlib.util.module_from_spec(spec); spec.loader.exec_module(module)\n"
            "import numpy as np\n"
            "module.as_points(np.zeros((1 << 15, 3)))\n"
            "print(sorted(m for m in ('numba', 'lattices', 'lattices._kernels') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_as_array_bounds_float_entries_unless_told_otherwise():
    with pytest.raises(InputError, match=r"`pose` entries must be at most 1e\+100 .* at index \(1, 0\)"):
        errors.as_array([[0.0, 1.0], [-1e101, 2.0]], "pose")
    assert errors.as_array([[1e200]], "scale", limit=None)[0, 0] == 1e200
    assert errors.as_array([[1e200, np.inf]], "bounds", finite=False)[0, 1] == np.inf
    assert errors.as_array([10 ** 15], "ids", dtype=np.int64)[0] == 10 ** 15      # integers are not coordinates
    with pytest.raises(InputError, match="must be finite"):
        errors.as_array([np.nan], "pose", limit=None)
    for limit in (errors.MAX_COORDINATE, None):        # in float32 the bound must not round to inf
        with pytest.raises(InputError, match="must be finite"):
            errors.as_array(np.array([1.0, np.inf], np.float32), "pose", dtype=np.float32, limit=limit)


# -- integer ranges ----------------------------------------------------------------
@pytest.mark.parametrize("value", [10 ** 30, 2 ** 31, -1, 2.0, True, np.bool_(True), "3", None])
def test_as_count_refuses_what_is_not_an_integer_in_range(value):
    with pytest.raises(InputError, match=r"`max_iter` must be an integer >= 0 and <= 2147483647"):
        errors.as_count(value, "max_iter")


def test_as_count_accepts_its_whole_range():
    assert errors.as_count(errors.MAX_COUNT, "n") == 2 ** 31 - 1
    assert errors.as_count(np.int64(7), "n", 7, maximum=7) == 7
    with pytest.raises(InputError, match="<= 7"):
        errors.as_count(8, "n", maximum=7)


@pytest.mark.parametrize("shape,message", [
    (10 ** 30, "at most 2147483647"),
    ((2, 2, 10 ** 30), "at most 2147483647"),
    (np.uint64(2 ** 63), "at most 2147483647"),
    ((2000, 2000, 2000), "multiplies to 8000000000"),
    ("abc", "3 integers"),
    (np.inf, "3 integers"),
    (True, "3 integers"),
    ((2, 2.5, 2), "3 integers"),
    ((2, 2), "3 integers"),
    ([[2, 2], [2]], "3 integers"),
    ((2, 1, 2), "at least"),
])
def test_as_shape_refuses_by_name(shape, message):
    with pytest.raises(InputError, match=rf"`shape`.*{message}"):
        errors.as_shape(shape, "shape", 3)


def test_as_shape_reads_ints_integral_floats_and_one_count_for_every_axis():
    assert errors.as_shape(3, "shape", 3) == (3, 3, 3)
    assert errors.as_shape([4], "shape", 2) == (4, 4)
    assert errors.as_shape(np.array([2, 3, 4]), "shape", 3) == (2, 3, 4)
    assert errors.as_shape((2, 3.0, np.int32(4)), "shape", 3) == (2, 3, 4)
    assert all(type(n) is int for n in errors.as_shape(np.array([2, 3, 4]), "shape", 3))
    assert errors.as_shape((5, 5, 4), "shape", 3, max_elements=100) == (5, 5, 4)
    with pytest.raises(InputError, match="more than the 99 allowed"):
        errors.as_shape((5, 5, 4), "shape", 3, max_elements=99)


def test_huge_integer_parameters_are_named_input_errors_at_construction():
    points = _points()
    with pytest.raises(InputError, match="`shape`"):
        lt.Parallelepiped([0, 0, 0], np.eye(3), shape=10 ** 30)
    with pytest.raises(InputError, match="`max_iter`"):
        lt.Extended.around(points, max_iter=10 ** 30)
    lattice = lt.Extended.around(points, max_iter=errors.MAX_COUNT)         # the top of the range binds
    binding = lattice.bind(points[:50])
    np.testing.assert_allclose(lattice.deform(binding, lattice.rest), points[:50], atol=1e-9)


def test_a_far_point_never_reaches_a_compiled_kernel_in_a_fresh_process():
    # Before the bound, catmull_clark's inversion crashed the interpreter (a NaN index
    # in a bounds-unchecked kernel); run it where a crash cannot take the suite down.
    code = ("import numpy as np, lattices as lt\n"
            "rng = np.random.default_rng(0)\n"
            "lat = lt.CatmullClark.around(rng.uniform(-1, 1, (300, 3)), controls=64)\n"
            "try:\n"
            "    lat.bind([[1e200, 0.3, -0.2]])\n"
            "except lt.InputError as error:\n"
            "    print(type(error).__name__, error)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.startswith("InputError `points`")


def test_integer_options_of_inversion_and_chunking_have_ranges():
    from lattices.inversion import MAX_DEPTH, certify_jacobian_sign, invert

    points = _points()
    volume = lt.Extended.around(points).volumes[0]
    with pytest.raises(InputError, match=rf"`depth` must be an integer >= 0 and <= {MAX_DEPTH}"):
        invert(volume, points[:5], method="subdivision", depth=10 ** 30)     # used to run without end
    with pytest.raises(InputError, match="`depth`"):
        certify_jacobian_sign(np.ones((2, 2, 2)), depth=MAX_DEPTH + 1)
    with pytest.raises(InputError, match="`candidates`"):
        invert(volume, points[:5], candidates=10 ** 30)
    with pytest.raises(InputError, match="`size`"):
        lt.core.deform_chunked(lt.Twist(), points, size=10 ** 30)
    from lattices.backends.tetrahedral import _mesher_settings
    with pytest.raises(InputError, match="iterations"):
        _mesher_settings({"iterations": 10 ** 30})


def test_far_queries_and_sites_of_the_free_functions_and_kdtree_location_are_named(deformers):
    # The reproductions of the issue outside the contract cases: raw IndexErrors before.
    sites = deformers["dirichlet"].rest
    with pytest.raises(InputError, match=r"`queries` coordinates must be at most .*row 0"):
        lt.sibson_coordinates(sites, [[FAR, 0.0, 0.0]])
    with pytest.raises(InputError, match=rf"`sites` coordinates must be at most .*row {len(sites)}"):
        lt.sibson_coordinates(np.vstack([sites, [[FAR, 0.0, 0.0]]]), [[0.1, 0.2, 0.3]])
    lattice = deformers["tetrahedral"]
    kdtree = lt.Tetrahedral(lattice.rest, lattice.cells, locate="kdtree")
    with pytest.raises(InputError, match=r"`points` coordinates must be at most .*row 0"):
        kdtree.bind([[FAR, 0.0, 0.0]])
    far = np.array([[errors.MAX_COORDINATE, 0.0, 0.0], [0.1, 0.2, 0.3]])
    np.testing.assert_allclose(kdtree.deform(kdtree.bind(far), kdtree.rest), far, rtol=1e-12, atol=1e-12)
