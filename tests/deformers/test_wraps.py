"""Wraps (Singh & Kokkevis 2000): a control mesh whose faces carry the points bound to them."""

import subprocess
import sys
import textwrap
import warnings

import igl
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import lattices
from lattices.deformers import wraps
from thread_checks import assert_thread_independent as _assert_thread_independent

RIGID_TOL = 1e-10
ORACLE_TOL = 1e-10
FRAMES = ["affine", "rigid"]


def rng(seed=0):
    return np.random.default_rng(seed)


def rotation(axis, angle):
    return Rotation.from_rotvec(np.asarray(axis, float) / np.linalg.norm(axis) * angle).as_matrix()


def grid(nx=5, ny=4, size=(2.0, 1.5), quads=True, bump=0.15):
    """A bumpy height-field patch over [0, sx] x [0, sy]: quads, or each quad split in two triangles."""
    x, y = np.meshgrid(np.linspace(0, size[0], nx + 1), np.linspace(0, size[1], ny + 1), indexing="ij")
    z = bump * np.sin(2.0 * x) * np.cos(1.5 * y)
    vertices = np.c_[x.ravel(), y.ravel(), z.ravel()]
    index = np.arange(vertices.shape[0]).reshape(nx + 1, ny + 1)
    a, b, c, d = index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    if quads:
        return vertices, np.c_[a, b, c, d]
    return vertices, np.r_[np.c_[a, b, c], np.c_[a, c, d]]


def mixed():
    """A patch of quads with one pentagon and two triangles (polygons of mixed sizes)."""
    vertices, quads = grid(4, 3)
    faces = [list(f) for f in quads]
    pentagon = faces.pop(5)
    extra = vertices.shape[0]
    vertices = np.vstack([vertices, vertices[pentagon[:2]].mean(axis=0) + [0.0, -0.02, 0.01]])
    faces.append([pentagon[0], extra, pentagon[1], pentagon[2], pentagon[3]])
    split = faces.pop(0)
    faces += [[split[0], split[1], split[2]], [split[0], split[2], split[3]]]
    return vertices, faces


MESHES = {"quads": lambda: grid(), "triangles": lambda: grid(quads=False), "mixed": mixed}


def around_patch(vertices, n=400, spread=0.35, seed=3):
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    return rng(seed).uniform(low - spread, high + spread, (n, 3))


def fan(face):
    return np.array([[face[0], face[i], face[i + 1]] for i in range(1, len(face) - 1)])


def face_distances(points, vertices, faces):
    """Distance from every point to every face, ``(n, m)``, with libigl (one face at a time)."""
    columns = []
    for face in faces:
        squared, _, _ = igl.point_mesh_squared_distance(points, vertices, fan(face))
        columns.append(np.sqrt(squared))
    return np.stack(columns, axis=1)


def oracle_frame(vertices, face, frame):
    """The frame of a face written out from the definition in the `Wrap` docstring."""
    v = vertices[np.asarray(face)]
    n = len(v)
    origin = v.mean(axis=0)
    newell = 0.5 * sum(np.cross(v[i] - origin, v[(i + 1) % n] - origin) for i in range(n))
    normal = newell / np.linalg.norm(newell)
    a = 2.0 / n * sum(np.cos(2 * np.pi * i / n) * (v[i] - origin) for i in range(n))
    b = 2.0 / n * sum(np.sin(2 * np.pi * i / n) * (v[i] - origin) for i in range(n))
    if frame == "rigid":
        a = a - a.dot(normal) * normal
        a /= np.linalg.norm(a)
        b = np.cross(normal, a)
    return origin, np.column_stack([a, b, normal])


def oracle_wrap(points, rest, pose, faces, radius, exponent, falloff, frame):
    """Slow textbook wrap: every point against every face, no acceleration."""
    distance = face_distances(points, rest, faces)
    out = points.copy()
    for p, point in enumerate(points):
        total, weights = np.zeros(3), []
        for k, face in enumerate(faces):
            x = distance[p, k] / radius
            if x >= 1:
                continue
            f = {"smooth": (1 - x * x) ** 2, "linear": 1 - x, "none": 1.0}[falloff]
            weights.append((k, f ** exponent))
        if not weights:
            continue
        norm = sum(w for _, w in weights)
        for k, w in weights:
            origin, matrix = oracle_frame(rest, faces[k], frame)
            local = np.linalg.solve(matrix, point - origin)
            moved_origin, moved_matrix = oracle_frame(pose, faces[k], frame)
            total += w / norm * (moved_origin + moved_matrix @ local)
        out[p] = total
    return out


def row_sums(binding):
    counts = np.diff(binding.offsets)
    sums = np.zeros(binding.n_points)
    np.add.at(sums, np.repeat(np.arange(binding.n_points), counts), binding.coefficients[:, 0])
    return sums, counts


# -- invariants ---------------------------------------------------------------
@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("kind", list(MESHES))
def test_identity_at_rest(kind, frame):
    vertices, faces = MESHES[kind]()
    points = around_patch(vertices)
    wrap = lattices.Wrap(vertices, faces, radius=0.4, frame=frame)
    binding = wrap.bind(points)
    assert 0 < binding.inside.sum() < len(points)
    np.testing.assert_allclose(wrap.deform(binding, wrap.rest), points, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(wrap.deform(binding, vertices)[~binding.inside], points[~binding.inside])


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("kind", list(MESHES))
def test_a_rigid_motion_of_the_control_mesh_moves_bound_points_rigidly(kind, frame):
    vertices, faces = MESHES[kind]()
    points = around_patch(vertices, seed=4)
    wrap = lattices.Wrap(vertices, faces, radius=0.5, frame=frame, exponent=2.0)
    binding = wrap.bind(points)
    turn, shift = rotation([0.3, -1.0, 0.6], 2.1), np.array([0.4, -1.2, 3.0])
    moved = wrap.deform(binding, vertices @ turn.T + shift)
    inside = binding.inside
    np.testing.assert_allclose(moved[inside], points[inside] @ turn.T + shift, atol=RIGID_TOL, rtol=0)
    np.testing.assert_array_equal(moved[~inside], points[~inside])


@pytest.mark.parametrize("falloff", ["smooth", "linear", "none"])
def test_weights_are_a_partition_of_unity_of_the_faces_within_radius(falloff):
    vertices, faces = grid(quads=False)
    points = around_patch(vertices, seed=5)
    radius = 0.45
    wrap = lattices.Wrap(vertices, faces, radius=radius, falloff=falloff, exponent=1.5)
    binding = wrap.bind(points)
    sums, counts = row_sums(binding)
    np.testing.assert_allclose(sums[binding.inside], 1.0, atol=1e-14)
    assert np.all(binding.coefficients[:, 0] > 0)
    within = face_distances(points, vertices, faces) < radius
    np.testing.assert_array_equal(counts, within.sum(axis=1))           # exactly the faces within r
    rows = np.repeat(np.arange(len(points)), counts)
    assert within[rows, binding.face].all()
    # a translation of D is a translation of every bound point (partition of unity)
    moved = wrap.deform(binding, vertices + [0.3, -0.2, 0.5])
    np.testing.assert_allclose(moved[binding.inside], points[binding.inside] + [0.3, -0.2, 0.5], atol=1e-12)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("kind", ["quads", "mixed"])
def test_deformation_matches_a_slow_textbook_wrap(kind, frame):
    vertices, faces = MESHES[kind]()
    faces = [list(f) for f in faces]
    points = around_patch(vertices, n=150, seed=6)
    pose = vertices + rng(7).normal(0, 0.08, vertices.shape)
    wrap = lattices.Wrap(vertices, faces, radius=0.5, exponent=2.5, frame=frame)
    expected = oracle_wrap(points, vertices, pose, faces, 0.5, 2.5, "smooth", frame)
    np.testing.assert_allclose(wrap(points, pose), expected, atol=ORACLE_TOL, rtol=0)


def test_moving_one_face_moves_only_points_within_radius_of_it():
    vertices, faces = grid(8, 6)
    points = around_patch(vertices, n=1500, seed=8)
    radius = 0.3
    wrap = lattices.Wrap(vertices, faces, radius=radius)
    binding = wrap.bind(points)
    face = faces[20]
    pose = vertices.copy()
    pose[face] += [0.05, 0.1, 0.3]
    moved = np.linalg.norm(wrap.deform(binding, pose) - points, axis=1) > 1e-12     # beyond round-off
    changed = [k for k, f in enumerate(faces) if np.intersect1d(f, face).size]       # faces sharing a vertex
    near_changed = (face_distances(points, vertices, faces[changed]) < radius).any(axis=1)
    near_face = face_distances(points, vertices, faces[[20]])[:, 0] < radius
    assert moved.any()
    assert not moved[~near_changed].any()
    assert moved[near_face].all()


def test_in_plane_stretch_and_shear_are_carried_by_affine_frames_only():
    vertices, faces = grid(4, 4, bump=0.0)                      # flat, z = 0
    points = around_patch(vertices, n=300, spread=0.2, seed=9)
    points[:, 2] = rng(10).uniform(-0.2, 0.2, len(points))
    stretch = np.array([[1.4, 0.3, 0.0], [-0.1, 0.8, 0.0], [0.0, 0.0, 1.0]])  # keeps the plane and its normal
    for frame, exact in (("affine", True), ("rigid", False)):
        wrap = lattices.Wrap(vertices, faces, radius=0.3, frame=frame)
        binding = wrap.bind(points)
        error = np.abs(wrap.deform(binding, vertices @ stretch.T) - points @ stretch.T)[binding.inside].max()
        assert (error < 1e-12) == exact, (frame, error)


def test_exponent_zero_weighs_every_face_within_radius_equally_and_a_large_exponent_the_nearest():
    vertices, faces = grid(quads=False)
    points = around_patch(vertices, n=200, seed=11)
    flat = lattices.Wrap(vertices, faces, radius=0.4, exponent=0.0).bind(points)
    counts = np.diff(flat.offsets)
    used = counts[counts > 0]
    np.testing.assert_allclose(flat.coefficients[:, 0], np.repeat(1.0 / used, used))
    sharp = lattices.Wrap(vertices, faces, radius=0.4, exponent=400.0).bind(points)
    distance = face_distances(points, vertices, faces)
    rows = np.repeat(np.arange(len(points)), np.diff(sharp.offsets))
    heaviest = np.zeros(len(points), dtype=np.int64)
    best = np.zeros(len(points))
    for row, face, weight in zip(rows, sharp.face, sharp.coefficients[:, 0]):
        if weight > best[row]:
            best[row], heaviest[row] = weight, face
    inside = sharp.inside
    np.testing.assert_array_equal(distance[inside, heaviest[inside]], distance[inside].min(axis=1))


def test_binding_in_chunks_equals_binding_at_once(monkeypatch):
    vertices, faces = mixed()
    points = around_patch(vertices, n=500, seed=12)
    wrap = lattices.Wrap(vertices, faces, radius=0.4, outside="nearest")
    whole = wrap.bind(points)
    monkeypatch.setattr(wraps, "BIND_CHUNK", 64)
    parts = wrap.bind(points)
    for name in ("offsets", "face", "coefficients", "reached"):
        np.testing.assert_array_equal(getattr(whole, name), getattr(parts, name))


# -- points no face reaches, exclusive bind, automatic radius -----------------
def test_outside_identity_leaves_unreached_points_unchanged_and_reports_them():
    vertices, faces = grid()
    points = around_patch(vertices, seed=13, spread=0.6)
    wrap = lattices.Wrap(vertices, faces, radius=0.2)
    binding = wrap.bind(points)
    reached = face_distances(points, vertices, faces).min(axis=1) < 0.2
    np.testing.assert_array_equal(binding.reached, reached)
    np.testing.assert_array_equal(binding.inside, reached)
    assert binding.meta["unreached"] == int((~reached).sum()) > 0
    moved = wrap.deform(binding, vertices + [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(moved[~reached], points[~reached])


@pytest.mark.parametrize("frame", FRAMES)
def test_outside_nearest_binds_unreached_points_to_their_nearest_face_alone(frame):
    vertices, faces = grid()
    points = around_patch(vertices, seed=14, spread=0.6)
    wrap = lattices.Wrap(vertices, faces, radius=0.2, outside="nearest", frame=frame)
    binding = wrap.bind(points)
    distance = face_distances(points, vertices, faces)
    far = distance.min(axis=1) >= 0.2
    assert far.any() and binding.inside.all()
    np.testing.assert_array_equal(binding.reached, ~far)
    counts = np.diff(binding.offsets)
    assert np.all(counts[far] == 1)
    first = binding.offsets[:-1][far]
    np.testing.assert_array_equal(distance[far, binding.face[first]], distance[far].min(axis=1))
    np.testing.assert_array_equal(binding.coefficients[first, 0], 1.0)
    pose = vertices + rng(15).normal(0, 0.05, vertices.shape)
    expected = []
    for p in np.flatnonzero(far):
        origin, matrix = oracle_frame(vertices, faces[binding.face[binding.offsets[p]]], frame)
        moved_origin, moved_matrix = oracle_frame(pose, faces[binding.face[binding.offsets[p]]], frame)
        expected.append(moved_origin + moved_matrix @ np.linalg.solve(matrix, points[p] - origin))
    np.testing.assert_allclose(wrap.deform(binding, pose)[far], expected, atol=1e-12)


def test_exclusive_bind_uses_the_single_nearest_face_rigidly():
    vertices, faces = grid(quads=False)
    points = around_patch(vertices, seed=16)
    wrap = lattices.Wrap(vertices, faces, radius=0.3, exclusive=True)
    binding = wrap.bind(points)
    distance = face_distances(points, vertices, faces)
    reached = distance.min(axis=1) < 0.3
    np.testing.assert_array_equal(np.diff(binding.offsets), reached.astype(int))
    np.testing.assert_allclose(distance[reached, binding.face], distance[reached].min(axis=1), atol=1e-12)
    np.testing.assert_array_equal(binding.coefficients[:, 0], 1.0)
    turn = rotation([1.0, 2.0, 0.5], 0.7)
    moved = wrap.deform(binding, vertices @ turn.T)
    np.testing.assert_allclose(moved[reached], points[reached] @ turn.T, atol=RIGID_TOL)


def test_automatic_radius_reaches_every_point_and_is_the_smallest_that_does():
    vertices, faces = mixed()
    points = around_patch(vertices, seed=17, spread=0.8)
    wrap = lattices.Wrap(vertices, faces, radius="auto")
    binding = wrap.bind(points)
    assert binding.inside.all() and binding.meta["unreached"] == 0
    farthest = face_distances(points, vertices, faces).min(axis=1).max()
    assert farthest < binding.meta["radius"] <= farthest * (1 + 2 * wraps.AUTO_MARGIN) + 1e-9
    smaller = lattices.Wrap(vertices, faces, radius=farthest * 0.999).bind(points)
    assert smaller.meta["unreached"] >= 1
    np.testing.assert_allclose(wrap.deform(binding, wrap.rest), points, atol=1e-12)


# -- construction from a skin and stitching ------------------------------------
def test_from_mesh_decimates_the_skin_into_a_control_mesh_near_it():
    bunny = lattices.data.load("bunny_coarse")
    wrap = lattices.Wrap.from_mesh(bunny, 300)
    assert 200 <= wrap.n_faces <= 300 and wrap.faces.shape[1] == 3
    size = np.linalg.norm(np.ptp(bunny.vertices, axis=0))
    squared, _, _ = igl.point_mesh_squared_distance(bunny.vertices, wrap.rest, wrap.faces)
    assert np.sqrt(squared).max() < 0.05 * size
    assert wrap.radius == pytest.approx(2 * wrap.mean_edge_length)
    binding = wrap.bind(bunny.vertices)
    assert binding.inside.all()
    np.testing.assert_allclose(wrap.deform(binding, wrap.rest), bunny.vertices, atol=1e-12)
    for bad in (2, 10**6, 12.5):
        with pytest.raises(ValueError, match="target_faces"):
            lattices.Wrap.from_mesh(bunny, bad)


def test_stitched_control_meshes_share_their_seam_vertices_exactly():
    left = grid(3, 4, size=(1.0, 1.5), quads=False, bump=0.0)
    right_vertices, right_faces = grid(2, 4, size=(0.8, 1.5), quads=False, bump=0.0)
    right = (right_vertices + [1.0, 0.0, 0.0] + rng(18).normal(0, 1e-7, right_vertices.shape) * [0, 1, 1], right_faces)
    vertices, faces = lattices.stitch([left, right], tolerance=1e-5)
    seam = np.flatnonzero(np.isclose(left[0][:, 0], 1.0))
    interior = np.setdiff1d(np.arange(len(left[0])), seam)
    assert len(vertices) == len(left[0]) + len(right[0]) - seam.size
    np.testing.assert_array_equal(vertices[interior], left[0][interior])
    shared = np.intersect1d(faces[: len(left[1])], faces[len(left[1]):])
    np.testing.assert_array_equal(shared, seam)                     # one vertex per seam point, used by both
    # the seam cannot crack: a point on a seam edge is carried the same way by the faces on either side
    pose = vertices + rng(19).normal(0, 0.05, vertices.shape)
    t = np.linspace(0.2, 0.8, 4)[:, None]
    on_seam = np.vstack([(1 - t) * vertices[a] + t * vertices[b] for a, b in zip(seam[:-1], seam[1:])])
    sides = [lattices.Wrap(vertices, part, radius=1e-6, exclusive=True)
             for part in (faces[: len(left[1])], faces[len(left[1]):])]
    bindings = [side.bind(on_seam) for side in sides]
    assert all(b.inside.all() for b in bindings)
    np.testing.assert_allclose(sides[0].deform(bindings[0], pose), sides[1].deform(bindings[1], pose), atol=1e-12)


def test_stitch_refuses_a_tolerance_that_welds_one_mesh_to_itself():
    left = grid(3, 3, size=(1.0, 1.0))
    right = (left[0] + [1.0, 0.0, 0.0], left[1])
    with pytest.raises(lattices.DegenerateError, match="tolerance"):
        lattices.stitch([left, right], tolerance=0.5)
    with pytest.raises(ValueError, match="tolerance"):
        lattices.stitch([left, right], tolerance=-1.0)
    with pytest.raises(ValueError, match="meshes"):
        lattices.stitch([], tolerance=0.1)
    vertices, faces = lattices.stitch([left, (left[0] + [5.0, 0, 0], left[1])], tolerance=1e-6)
    assert len(vertices) == 2 * len(left[0])                        # nothing coincides: nothing welded


def test_stitch_takes_meshes_and_wraps_and_welds_triangles_to_quads():
    quads = lattices.Wrap(*grid(2, 2, size=(1.0, 1.0), bump=0.0), radius=0.2)
    tri_vertices, tri_faces = grid(2, 2, size=(1.0, 1.0), quads=False, bump=0.0)
    triangles = lattices.Mesh(tri_vertices + [0.0, 1.0, 0.0], tri_faces)
    vertices, faces = lattices.stitch([quads, triangles], tolerance=1e-9)
    assert isinstance(faces, tuple) and {len(f) for f in faces} == {3, 4}
    assert len(vertices) == 9 + 9 - 3                               # the three vertices along y = 1
    lattices.Wrap(vertices, faces, radius=0.2)                      # a valid control mesh


# -- errors -------------------------------------------------------------------
def test_bad_control_meshes_are_refused():
    vertices, faces = grid()
    flat = vertices.copy()
    flat[faces[3]] = flat[faces[3][0]] + np.outer(np.arange(4), [0.1, 0.1, 0.0])   # collinear: zero area
    with pytest.raises(lattices.DegenerateError, match="face 3"):
        lattices.Wrap(flat, faces, radius=0.3)
    nan = vertices.copy()
    nan[2, 1] = np.nan
    with pytest.raises(ValueError, match="vertices"):
        lattices.Wrap(nan, faces, radius=0.3)
    with pytest.raises(ValueError, match="faces"):
        lattices.Wrap(vertices, faces + len(vertices), radius=0.3)
    with pytest.raises(ValueError, match="faces"):
        lattices.Wrap(vertices, -faces - 1, radius=0.3)
    with pytest.raises(ValueError, match="faces"):
        lattices.Wrap(vertices, faces[:, :2], radius=0.3)
    with pytest.raises(ValueError, match="faces"):
        lattices.Wrap(vertices, [[0, 1, 2], [3, 4]], radius=0.3)
    with pytest.raises(ValueError, match="faces"):
        lattices.Wrap(vertices, faces[:0], radius=0.3)
    with pytest.raises(lattices.DegenerateError, match="repeats"):
        lattices.Wrap(vertices, [[0, 1, 1, 2]], radius=0.3)


def test_a_face_given_twice_is_refused_naming_both():
    vertices, faces = grid()
    for again in (faces[3], faces[3][::-1], np.roll(faces[3], 2)):       # as given, reversed, rotated
        with pytest.raises(lattices.InputError, match=r"`faces` 3 and 20 use the same vertices"):
            lattices.Wrap(vertices, np.vstack([faces, again]), radius=0.3)
    quads, triangle = [list(f) for f in faces], [int(v) for v in fan(faces[0])[0]]      # polygons of mixed sizes
    with pytest.raises(lattices.InputError, match=r"`faces` 5 and 20 .*\(2 such faces\)"):
        lattices.Wrap(vertices, quads + [quads[5], triangle, triangle[::-1]], radius=0.3)
    with pytest.raises(lattices.InputError, match=r"`faces` 20 and 21 .*\(2 such faces\)"):
        lattices.Wrap(vertices, quads + [triangle, triangle[1:] + triangle[:1], quads[0]], radius=0.3)
    with pytest.warns(wraps.NonManifoldWarning):                    # a triangle over a quad: not the same face
        lattices.Wrap(vertices, quads + [triangle], radius=0.3)


def test_a_non_manifold_control_mesh_warns_and_still_wraps():
    vertices, faces = grid()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lattices.Wrap(vertices, faces, radius=0.3)                  # manifold: no warning
    a, b = faces[6][:2]                                             # an interior edge, shared by faces 5 and 6
    fin = np.vstack([vertices, (vertices[a] + vertices[b]) / 2 + [0.0, 0.0, 0.4]])
    with pytest.warns(wraps.NonManifoldWarning, match=rf"edge \({min(a, b)}, {max(a, b)}\) is shared by 3 faces"):
        wrap = lattices.Wrap(fin, [list(f) for f in faces] + [[a, b, len(vertices)]], radius=0.3)
    points = around_patch(vertices, n=100)
    np.testing.assert_allclose(wrap.deform(wrap.bind(points), wrap.rest), points, atol=RIGID_TOL)


def _finishes(code: str, seconds: float = 240.0) -> str:
    """Run ``code`` in a fresh interpreter with a deadline; its standard output."""
    try:
        done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                              timeout=seconds)
    except subprocess.TimeoutExpired:
        pytest.fail(f"did not finish within {seconds} s (a loop that cannot exit)")
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_bind_ends_when_a_squared_distance_or_the_radius_overflows():
    """Issue 26 item 6: the grid-sizing loop never exited when ``radius`` (given, or "auto" from a far point)
    made the grid's span inf."""
    out = _finishes("""
        import numpy as np
        import lattices
        from lattices.deformers import wraps

        quad = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
        far = np.array([[0.5, 0.5, 0.1], [1e200, 0.0, 0.0]])
        auto = lattices.Wrap(quad, [[0, 1, 2, 3]], radius="auto")
        for call in (lambda: auto.bind(far), lambda: auto._bind(far),     # past the shared point check too
                     lambda: lattices.Wrap(quad, [[0, 1, 2, 3]], radius=1e308)):
            try:
                call()
                print("accepted")
            except lattices.InputError as error:
                print("refused", "points" in str(error) or "radius" in str(error))
        for radius in (wraps.MAX_RADIUS, 1e-300):
            wrap = lattices.Wrap(quad, [[0, 1, 2, 3]], radius=radius)
            print("bound", wrap.bind([[0.5, 0.5, 0.1], [1e90, 0.0, 0.0]]).inside.tolist())
    """)
    assert out.split("\n")[:5] == ["refused True"] * 3 + ["bound [True, True]", "bound [False, False]"], out


def test_bad_parameters_are_refused():
    vertices, faces = grid()
    for radius in (0.0, -1.0, np.inf, "big"):
        with pytest.raises(ValueError, match="radius"):
            lattices.Wrap(vertices, faces, radius=radius)
    with pytest.raises(ValueError, match="exponent"):
        lattices.Wrap(vertices, faces, radius=0.3, exponent=-1.0)
    for name in ("falloff", "frame", "outside"):
        with pytest.raises(lattices.UnknownNameError, match=name):
            lattices.Wrap(vertices, faces, radius=0.3, **{name: "sideways"})
    with pytest.raises(ValueError, match="exclusive"):
        lattices.Wrap(vertices, faces, radius=0.3, exclusive="yes")


def test_bad_poses_are_refused():
    vertices, faces = grid()
    wrap = lattices.Wrap(vertices, faces, radius=0.3)
    binding = wrap.bind(around_patch(vertices))
    for pose in (vertices[:-1], vertices[:, :2], np.vstack([vertices, vertices[:1]])):
        with pytest.raises(ValueError, match="pose"):
            wrap.deform(binding, pose)
    infinite = vertices.copy()
    infinite[4, 2] = np.inf
    with pytest.raises(ValueError, match="pose"):
        wrap.deform(binding, infinite)
    collapsed = vertices.copy()
    collapsed[faces[7]] = collapsed[faces[7][0]]
    with pytest.raises(lattices.DegenerateError, match="pose"):
        wrap.deform(binding, collapsed)
    other = lattices.Wrap(vertices, faces, radius=0.31)
    with pytest.raises(ValueError, match="binding"):
        other.deform(binding, vertices)


def test_inputs_are_copied_not_frozen_and_the_control_net_is_drawable():
    vertices, faces = mixed()
    wrap = lattices.Wrap(vertices, faces, radius=0.3)
    assert vertices.flags.writeable
    vertices[0] += 1.0
    assert not np.array_equal(wrap.rest[0], vertices[0])
    edges = wrap.control_edges
    assert edges.shape[1] == 2 and len(np.unique(edges, axis=0)) == len(edges)
    n_edges = len({tuple(sorted((f[i], f[(i + 1) % len(f)]))) for f in faces for i in range(len(f))})
    assert len(edges) == n_edges


# -- the declared model: builders, immutability, the rig round trip -----------
def _box_volume(vertices, faces):
    """Signed volume enclosed by polygons (fans from their first vertex): positive when they face outward."""
    triangles = np.vstack([fan(face) for face in faces])
    corners = vertices[triangles]
    return np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])).sum() / 6.0


def test_around_encloses_the_points_in_a_box_of_outward_quads():
    points = rng(20).uniform(-1, 1, (300, 3)) * [2.0, 1.0, 0.5]
    wrap = lattices.Wrap.around(points, padding=0.1)
    margin = 0.1 * np.ptp(points, axis=0).max()                             # padding: of the largest extent
    low, high = points.min(axis=0) - margin, points.max(axis=0) + margin
    np.testing.assert_allclose(wrap.rest.min(axis=0), low, atol=1e-12)
    np.testing.assert_allclose(wrap.rest.max(axis=0), high, atol=1e-12)
    assert wrap.faces.shape[1] == 4
    np.testing.assert_allclose(_box_volume(wrap.rest, wrap.faces), np.prod(high - low), rtol=1e-12)
    assert abs(len(wrap.rest) - lattices.glossary.DEFAULT_CONTROLS) <= 16
    binding = wrap.bind(points)
    assert binding.inside.all()
    np.testing.assert_allclose(wrap.deform(binding, wrap.rest), points, atol=1e-12)
    turn, shift = rotation([1.0, -0.5, 0.2], 0.8), np.array([0.3, 0.1, -2.0])
    np.testing.assert_allclose(wrap.deform(binding, wrap.rest @ turn.T + shift), points @ turn.T + shift,
                               atol=RIGID_TOL)


@pytest.mark.parametrize("controls, expected", [(8, 8), (26, 26), (64, 56), (100, 98)])
def test_around_builds_the_box_with_the_vertex_count_nearest_controls(controls, expected):
    cube = rng(21).uniform(-1, 1, (200, 3))
    cube[:8] = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T       # its extent: a cube
    assert len(lattices.Wrap.around(cube, controls=controls).rest) == expected


@pytest.mark.parametrize("controls", [0, 7, -3, np.nan, "many"])
def test_around_refuses_fewer_controls_than_the_box_corners(controls):
    with pytest.raises(lattices.InputError, match="controls"):
        lattices.Wrap.around(rng(22).uniform(-1, 1, (20, 3)), controls=controls)


def test_around_takes_a_mesh_and_gives_the_wrap_of_its_vertices():
    import pyvista as pv

    bunny = lattices.data.load("bunny_coarse")
    expected = lattices.Wrap.around(bunny.vertices, controls=40, exponent=2.0)
    given = [bunny, pv.PolyData(np.array(bunny.vertices), np.hstack([np.full((bunny.n_faces, 1), 3),
                                                                     bunny.faces]).ravel())]
    try:
        import trimesh
        given.append(trimesh.Trimesh(np.array(bunny.vertices), np.array(bunny.faces), process=False))
    except ImportError:
        pass
    for mesh in given:
        wrap = lattices.Wrap.around(mesh, controls=40, exponent=2.0)
        assert wrap == expected and wrap.fingerprint == expected.fingerprint, type(mesh).__name__


def test_a_wrap_is_immutable_and_rebuilds_from_its_params_bit_for_bit():
    vertices, faces = mixed()
    wrap = lattices.Wrap(vertices, faces, radius=0.4, exponent=1.5, frame="rigid", outside="nearest")
    for name in ("radius", "exponent", "outside", "faces", "_rest"):
        with pytest.raises(AttributeError, match="immutable"):
            setattr(wrap, name, None)
    assert isinstance(wrap.faces, tuple) and not wrap.faces[0].flags.writeable
    again = lattices.Wrap.from_params(wrap.to_params())
    assert again == wrap and again.fingerprint == wrap.fingerprint
    points = around_patch(vertices, n=200, seed=23)
    pose = vertices + rng(24).normal(0, 0.05, vertices.shape)
    assert np.array_equal(again(points, pose), wrap(points, pose))
    loaded, poses = lattices.rig.from_json(lattices.rig.to_json(wrap, pose))
    assert loaded[0].fingerprint == wrap.fingerprint and np.array_equal(loaded[0](points, poses[0]), wrap(points, pose))
    assert repr(wrap).startswith("Wrap(vertices=<(") and "outside='nearest'" in repr(wrap)


def test_faces_given_as_lists_or_arrays_make_the_same_wrap():
    vertices, faces = grid()
    assert lattices.Wrap(vertices, faces.tolist(), radius=0.3) == lattices.Wrap(vertices, faces, radius=0.3)


def test_the_former_names_are_refused():
    vertices, faces = grid()
    with pytest.raises(TypeError, match="locality"):
        lattices.Wrap(vertices, faces, radius=0.3, locality=2.0)
    with pytest.raises(TypeError, match="no_influence"):
        lattices.Wrap(vertices, faces, radius=0.3, no_influence="nearest")
    with pytest.raises(lattices.UnknownNameError, match="outside"):
        lattices.Wrap(vertices, faces, radius=0.3, outside="clamp")      # in the glossary's set, not a wrap's


def test_a_callable_falloff_is_the_named_profile_it_computes():
    vertices, faces = grid(quads=False)
    points = around_patch(vertices, seed=25)
    pose = vertices + rng(26).normal(0, 0.05, vertices.shape)
    named = lattices.Wrap(vertices, faces, radius=0.45, falloff="linear", exponent=2.0)
    custom = lattices.Wrap(vertices, faces, radius=0.45, falloff=lambda x: 1.0 - x, exponent=2.0)
    np.testing.assert_allclose(custom(points, pose), named(points, pose), atol=1e-14)
    with pytest.raises(lattices.InputError, match="rig"):
        lattices.rig.to_json(custom)


# -- threads -----------------------------------------------------------------------------------


@pytest.mark.skipif(lattices.threads.max_threads() < 2, reason="a pool of one thread")
@pytest.mark.parametrize("options", [{}, {"frame": "rigid", "outside": "nearest", "radius": 0.02},
                                     {"exclusive": True, "radius": 0.05}], ids=["auto", "nearest", "exclusive"])
def test_wrap_bind_and_deform_give_the_same_bits_on_one_and_two_threads_in_any_chunks(monkeypatch, options):
    import lattices._kernels.wraps as family

    points = np.asarray(lattices.data.load("bunny_coarse").vertices)
    wrap = lattices.Wrap.around(points, controls=40, **options)

    def run():
        binding = wrap.bind(points)
        return [binding, wrap.deform(binding, wrap.rest * 1.05 + 0.01)]

    _assert_thread_independent(run, monkeypatch, {(family, "ROWS"): 100, (wraps, "BIND_CHUNK"): 150})
