"""Rig files: every deformer round-trips bit for bit; malformed files are refused naming the field."""

import copy
import functools
import io
import json
import os
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import lattices as lt
from contract_cases import cases
from lattices.errors import InputError, LatticesError, UnknownNameError

CASES = cases()


def _points(seed=0, n=200):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n, 3)) * [1.0, 0.6, 0.8]


def _round_trip(tmp_path, deformer, pose, points):
    path = tmp_path / "rig.json"
    lt.rig.save(path, deformer, pose)
    (again,), (pose_again,) = lt.rig.load(path)
    assert type(again) is type(deformer)
    assert again.fingerprint == deformer.fingerprint
    before = deformer.deform(deformer.bind(points), pose)
    after = again.deform(again.bind(points), pose_again)
    assert before.tobytes() == after.tobytes()          # bit-identical
    return again, pose_again


@pytest.mark.parametrize("name", list(CASES))
def test_every_backend_and_contract_case_round_trips_bit_identically(tmp_path, name):
    # A deformer joining the contract suite without a rig kind fails here (UnknownNameError).
    points = _points()
    spec = CASES[name]
    deformer = spec.build(points)
    _round_trip(tmp_path, deformer, spec.random_pose(deformer, np.random.default_rng(3)), points)


def _others(points):
    rest = lt.Parallelepiped.around(points, shape=(3, 3, 2))
    return {
        "bspline uniform falloff": (lt.Parallelepiped.around(points, shape=(6, 5, 5), basis="bspline", degree=(3, 2, 3),
                                                             knots="uniform", outside="fade"), None),
        "2-D lattice": (lt.Parallelepiped([0.1, -0.2], [[1.0, 0.1], [0.0, 0.7]], shape=(3, 4)), None),
        "extended C1": (lt.Extended.around(points, cells=(2, 1, 1), continuity="C1"), None),
        "edited": (lt.Extended.from_edited(rest, rest.rest + 0.01 * np.arange(rest.rest.size).reshape(-1, 3)), None),
        "affine": (lt.Affine(np.diag([1.0, 2.0, 0.5]) + 0.1, [0.3, 0.0, -1.0]), None),
        "taper": (lt.Taper(axis="y", profile=(-0.5, 0.5, 1.0, 1.7), bounds=(-0.6, 0.6)), None),
        "bend": (lt.Bend(axis="x", toward="z", rate=0.7, center=0.1, bounds=(-0.8, 0.9), origin=[0.0, 0.1, 0.2]),
                 None),
        "compose": (lt.Compose([lt.Twist(axis="z", rate=0.4), lt.Bend(rate=0.3)]), None),
        "blend": (lt.blend([rest, lt.Parallelepiped.around(points * 0.5, shape=2)], mode="additive"), None),
        "blend of analytic": (lt.blend([lt.Twist(axis="z", rate=0.4), lt.Bend(rate=0.3)], mode="compose"), None),
        "de casteljau": (lt.DeCasteljauFFD([-1.0, 0.0, 0.0], [2.0, 0.0, 0.0], degree=4), None),
        "axial closed bspline": (lt.AxialDeformer(lt.BSplineCurve(np.c_[np.cos(np.linspace(0, 5, 7)),
                                                                         np.sin(np.linspace(0, 5, 7)),
                                                                         np.linspace(0, 0.5, 7)], closed=True),
                                                  radius=0.8, falloff="linear", inner_radius=0.1,
                                                  normal=[0.0, 0.0, 1.0]), None),
    }


@pytest.mark.parametrize("label", list(_others(_points())))
def test_other_deformers_round_trip_bit_identically(tmp_path, label):
    points = _points()
    deformer, _ = _others(points)[label]
    rest = deformer.rest
    if isinstance(rest, np.ndarray):
        pose = rest + np.random.default_rng(1).normal(0, 0.05, rest.shape)
        if getattr(deformer, "continuity", None) == "C1":
            pose = deformer.constrain(pose)
    else:
        pose = deformer.pose
    _round_trip(tmp_path, deformer, pose, points[:, :deformer.dim])


def test_a_stack_round_trips_and_applies_in_order(tmp_path):
    points = _points()
    lattice = lt.Parallelepiped.around(points, shape=3)
    twist = lt.Twist(axis="x", rate=0.5)
    pose = lattice.rest + 0.05
    lt.rig.save(tmp_path / "stack.json", [lattice, twist], [pose, {"rate": 0.9}])
    deformers, poses = lt.rig.load(tmp_path / "stack.json")
    expected = twist.deform(twist.bind(lattice.deform(lattice.bind(points), pose)), {"rate": 0.9})
    assert np.array_equal(lt.rig.apply(deformers, poses, points), expected)


def test_floats_are_written_losslessly(tmp_path):
    origin = np.array([0.1, 1 / 3, np.nextafter(1.0, 2.0)])
    lattice = lt.Parallelepiped(origin, np.eye(3) * np.pi, shape=2)
    pose = lattice.rest + 1e-300
    again, pose_again = _round_trip(tmp_path, lattice, pose, _points())
    assert again.origin.tobytes() == origin.tobytes() and pose_again.tobytes() == pose.tobytes()


def _document(tmp_path):
    lattice = lt.Parallelepiped.around(_points(), shape=(2, 3, 2))
    lt.rig.save(tmp_path / "good.json", lattice, lattice.rest + 0.1)
    return json.loads((tmp_path / "good.json").read_text())


def _load_text(tmp_path, text):
    path = tmp_path / "bad.json"
    path.write_text(text)
    return lt.rig.load(path)


def _edit(document, change):
    document = copy.deepcopy(document)
    change(document)
    return json.dumps(document)


BAD = {
    "unknown kind": (lambda d: d["deformers"][0].update(kind="Nonesuch"), "deformers[0].kind"),
    "missing params": (lambda d: d["deformers"][0].pop("params"), "'params'"),
    "missing field": (lambda d: d["deformers"][0]["params"].pop("origin"), "'origin'"),
    "unknown field": (lambda d: d["deformers"][0]["params"].update(speed=1), "speed"),
    "wrong shape": (lambda d: d["deformers"][0]["pose"].update(shape=[3, 3]), "deformers[0].pose.data"),
    "wrong dtype": (lambda d: d["deformers"][0]["pose"].update({"$array": "complex128"}), "$array"),
    "strings in an array": (lambda d: d["deformers"][0]["pose"]["data"][0].__setitem__(0, "x"), "pose.data"),
    "huge shape": (lambda d: d["deformers"][0]["pose"].update(shape=[10 ** 6, 10 ** 6, 3]), "pose.shape"),
    "huge lattice": (lambda d: d["deformers"][0]["params"].update(shape={"$tuple": [2000, 2000, 2000]}), "shape"),
    "newer version": (lambda d: d.update(version=lt.rig.VERSION + 1), "newer"),
    "other format": (lambda d: d.update(format="pygem"), "format"),
    "tampered rest": (lambda d: d["deformers"][0]["rest"]["data"][0].__setitem__(0, 9.0), "deformers[0].rest"),
    "bad pose": (lambda d: d["deformers"][0]["pose"].update(shape=[11, 3], data=[[0.0] * 3] * 11), "deformers[0].pose"),
    "bad parameter": (lambda d: d["deformers"][0]["params"].update(basis="nurbs"), "deformers[0].params"),
    "no deformers": (lambda d: d.update(deformers=[]), "deformers"),
}


@pytest.mark.parametrize("label", list(BAD))
def test_malformed_rigs_are_refused_naming_the_field(tmp_path, label):
    change, field = BAD[label]
    with pytest.raises(InputError, match=field.replace("[", r"\[").replace("]", r"\]").replace("$", r"\$")):
        _load_text(tmp_path, _edit(_document(tmp_path), change))


@pytest.mark.parametrize("text", ["", "{", "[]", '{"format": "lattices-rig", "version": 1, "deformers": [NaN]}',
                                  '{"format": "lattices-rig", "version": "1", "deformers": []}', "[" * 100000])
def test_broken_json_is_refused(tmp_path, text):
    with pytest.raises(InputError):
        _load_text(tmp_path, text)


def test_unknown_kind_lists_the_registered_ones(tmp_path):
    with pytest.raises(UnknownNameError, match="Parallelepiped"):
        _load_text(tmp_path, _edit(_document(tmp_path), BAD["unknown kind"][0]))


def test_failed_saves_write_nothing_and_keep_the_old_file(tmp_path):
    path = tmp_path / "rig.json"
    lattice = lt.Parallelepiped.around(_points(), shape=2)
    lt.rig.save(path, lattice)
    before = path.read_bytes()
    with pytest.raises(InputError, match="function"):
        lt.rig.save(path, lt.Taper(profile=lambda a: 1 + a))
    with pytest.raises(InputError, match="finite"):
        lt.rig.save(path, lattice, np.full(lattice.rest.shape, np.nan))
    with pytest.raises(InputError, match="poses"):
        lt.rig.save(path, [lattice, lattice], [lattice.rest])
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["rig.json"]        # no temporary left behind


def test_an_unregistered_class_is_refused_by_name(tmp_path):
    class Shift(lt.Affine):
        pass

    with pytest.raises(UnknownNameError, match="Shift has no rig kind"):
        lt.rig.save(tmp_path / "x.json", Shift(offset=[1.0, 0, 0]))
    assert not (tmp_path / "x.json").exists()


# -- sizes checked from the parameters ------------------------------------------------
def _lattice_document(shape, axes=None):
    axes = np.eye(3).tolist() if axes is None else axes
    return {"format": "lattices-rig", "version": 1, "deformers": [
        {"kind": "Parallelepiped", "params": {"origin": [0.0] * len(axes), "axes": axes, "shape": shape},
         "pose": [[0.0] * len(axes)]}]}


@pytest.mark.parametrize("shape,axes", [(420, None), ([420], None), ({"$tuple": [420, 420, 420]}, None),
                                        (10 ** 30, None), (6000, [[1.0, 0.0], [0.0, 1.0]])])
def test_a_lattice_too_big_for_a_rig_is_refused_before_it_is_built(shape, axes):
    # An int shape counts along every axis: 420 is 420^3 controls (7.4e7, 1.8 GB of rest points), not 420.
    # The size is checked from the parameters, so refusing it allocates next to nothing.
    import tracemalloc

    tracemalloc.start()
    try:
        with pytest.raises(InputError, match=r"deformers\[0\]\.params.*`shape`"):
            lt.rig.from_json(_lattice_document(shape, axes))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50 << 20


def test_a_lattice_within_the_rig_limit_is_built_from_an_int_shape():
    document = _lattice_document(3)
    document["deformers"][0]["pose"] = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=3).rest.tolist()
    (lattice,), (pose,) = lt.rig.from_json(document)
    assert lattice.shape == (3, 3, 3) and pose.shape == (27, 3)


def test_huge_integers_in_rig_parameters_and_prm_files_are_named(tmp_path):
    document = lt.rig.to_json(lt.Extended.around(_points()))
    document["deformers"][0]["params"]["max_iter"] = 10 ** 30
    with pytest.raises(InputError, match="max_iter"):
        lt.rig.from_json(json.loads(json.dumps(document)))
    lattice = lt.Parallelepiped([0, 0, 0], np.eye(3), shape=(2, 2, 2))
    lt.rig.write_pygem_prm(tmp_path / "box.prm", lattice)
    text = (tmp_path / "box.prm").read_text().replace("n control points y: 2", "n control points y: " + "9" * 30)
    (tmp_path / "huge.prm").write_text(text)
    with pytest.raises(InputError, match="n control points"):
        lt.rig.read_pygem_prm(tmp_path / "huge.prm")


# -- hand-written rigs -------------------------------------------------------------
def _plain_json(value):
    """A rig document as a person would write it: plain lists for arrays and tuples, no markers but $kind."""
    if isinstance(value, dict):
        if "$array" in value:
            return _plain_json(value["data"])
        if "$tuple" in value:
            return [_plain_json(v) for v in value["$tuple"]]
        return {key: _plain_json(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_plain_json(v) for v in value]
    return value


@pytest.fixture(scope="module")
def all_deformers():
    """Every contract case and every other rig kind of this file, built once around `_points` (immutable)."""
    points = _points()
    built = {name: (spec.build(points), spec.random_pose) for name, spec in CASES.items()}
    built.update({label: (deformer, None) for label, (deformer, _) in _others(points).items()})
    return built


@pytest.mark.parametrize("name", list(CASES) + list(_others(_points())))
def test_a_hand_written_rig_of_plain_lists_without_rest_loads_the_same_deformer(name, all_deformers):
    points = _points()
    deformer, random_pose = all_deformers[name]
    pose = deformer.pose if random_pose is None else random_pose(deformer, np.random.default_rng(3))
    document = lt.rig.to_json(deformer, pose)
    plain = _plain_json(document)
    del plain["deformers"][0]["rest"]
    (again,), (pose_again,) = lt.rig.from_json(json.loads(json.dumps(plain)))
    assert type(again) is type(deformer) and again.fingerprint == deformer.fingerprint
    points = points[:, :deformer.dim]
    expected = deformer.deform(deformer.bind(points), pose)
    assert again.deform(again.bind(points), pose_again).tobytes() == expected.tobytes()
    if isinstance(deformer.rest, np.ndarray):
        assert isinstance(pose_again, np.ndarray) and pose_again.dtype == np.float64
    # the plain rest itself, given back, is accepted too
    plain["deformers"][0]["rest"] = _plain_json(document["deformers"][0]["rest"])
    lt.rig.from_json(json.loads(json.dumps(plain)))


def _lattice_with_rest(rest):
    lattice = lt.Parallelepiped([0.0, 0.0, 0.0], np.diag([2.0, 1.0, 1.0]), shape=(3, 2, 2))
    document = _plain_json(lt.rig.to_json(lattice))
    document["deformers"][0]["rest"] = rest
    return lattice, document


def test_a_rest_within_the_tolerance_is_accepted_and_the_built_one_used():
    lattice, _ = _lattice_with_rest(None)
    extent = 2.0                                       # the longest side of the controls' box
    nudged = lattice.rest + 0.5 * lt.rig.REST_TOLERANCE * extent * np.random.default_rng(0).choice([-1, 1],
                                                                                                    lattice.rest.shape)
    _, document = _lattice_with_rest(nudged.tolist())
    (again,), _ = lt.rig.from_json(document)
    assert again.rest.tobytes() == lattice.rest.tobytes()


@pytest.mark.parametrize("row,delta", [(0, 1e-6), (4, 1e-8), (10, -3e-9)])
def test_a_rest_beyond_the_tolerance_names_the_first_row_and_the_difference(row, delta):
    lattice, _ = _lattice_with_rest(None)
    assert abs(delta) > 2.0 * lt.rig.REST_TOLERANCE            # beyond 1e-9 of the extent 2
    rest = lattice.rest.copy()
    rest[row, 1] += delta
    rest[-1, 2] += 1.0                                  # a later row also differs: the first one is named
    _, document = _lattice_with_rest(rest.tolist())
    with pytest.raises(InputError, match=rf"deformers\[0\]\.rest` row {row} differs by {abs(delta):.3g} .*"
                                         rf"2 of 12 rows differ"):
        lt.rig.from_json(document)


@pytest.mark.parametrize("rest,message", [([[0.0, 0.0, 0.0]], r"shape \(1, 3\)"), ("box", "shape"),
                                          ({"rate": 0.0}, "shape")])
def test_a_rest_of_the_wrong_form_is_refused_by_name(rest, message):
    _, document = _lattice_with_rest(rest)
    with pytest.raises(InputError, match=rf"deformers\[0\]\.rest.*{message}"):
        lt.rig.from_json(document)


def test_a_parameter_rest_is_compared_within_the_tolerance():
    twist = lt.Twist(axis="x")
    document = lt.rig.to_json(twist, {"rate": 2.5})
    document["deformers"][0]["rest"] = {"rate": 1e-12}
    lt.rig.from_json(document)
    document["deformers"][0]["rest"] = {"rate": 1e-6}
    with pytest.raises(InputError, match=r"deformers\[0\]\.rest\.rate` is 1e-06"):
        lt.rig.from_json(document)


# -- non-finite parameters ------------------------------------------------------------
def test_infinite_parameters_round_trip(tmp_path):
    points = _points()
    idw = lt.IDW(lt.IDW.around(points, controls=27).rest, norm=np.inf)
    again, _ = _round_trip(tmp_path, idw, idw.rest + 0.01, points)
    assert again.norm == np.inf
    taper = lt.Taper(axis="y", profile=(-0.5, 0.5, 1.0, 1.7), bounds=(-np.inf, 0.6))
    again, _ = _round_trip(tmp_path, taper, taper.pose, points)
    assert again.bounds == (-np.inf, 0.6)
    text = (tmp_path / "rig.json").read_text()
    assert '"$float": "-inf"' in text and "Infinity" not in text
    json.loads(text, parse_constant=lambda name: pytest.fail(f"bare {name} in a rig"))


@pytest.mark.parametrize("marker,message", [({"$float": "nan"}, r"\$float"), ({"$float": 1.0}, r"\$float"),
                                            ({"$float": "inf", "x": 1}, r"\$float")])
def test_bad_float_markers_are_refused(marker, message):
    document = lt.rig.to_json(lt.IDW(lt.IDW.around(_points(), controls=27).rest, norm=np.inf))
    document["deformers"][0]["params"]["norm"] = marker
    with pytest.raises(InputError, match=rf"deformers\[0\]\.params\.norm.*{message}"):
        lt.rig.from_json(document)


def test_nan_and_bare_json_infinities_are_refused(tmp_path):
    for text in ('{"format": "lattices-rig", "version": 1, "deformers": [Infinity]}',
                 '{"format": "lattices-rig", "version": 1, "deformers": [NaN]}'):
        with pytest.raises(InputError, match=r'"\$float": "inf"'):
            _load_text(tmp_path, text)


# -- bindings -------------------------------------------------------------------
def _binding_file(tmp_path):
    lattice = lt.Parallelepiped.around(_points(), shape=3)
    path = tmp_path / "b.npz"
    lattice.bind(_points()).save(path)
    return lattice, path


def test_truncated_and_forged_bindings_are_refused(tmp_path):
    lattice, path = _binding_file(tmp_path)
    data = path.read_bytes()
    for cut in (0, 10, len(data) // 2, len(data) - 5):
        (tmp_path / "cut.npz").write_bytes(data[:cut])
        with pytest.raises(InputError):
            lt.Binding.load(tmp_path / "cut.npz")
    # a member declaring a huge shape: refused from the header, nothing allocated
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": "<f8", "fortran_order": False, "shape": (10 ** 7, 10 ** 6)})
    with zipfile.ZipFile(tmp_path / "huge.npz", "w") as archive:
        archive.writestr("points.npy", buffer.getvalue() + b"\0" * 64)
    with pytest.raises(InputError, match="declares shape"):
        lt.Binding.load(tmp_path / "huge.npz")


def test_bindings_with_wrong_dtypes_are_refused(tmp_path):
    header = np.array(json.dumps({"class": "Binding", "kind": "X", "fingerprint": "0", "meta": {}}))
    np.savez(tmp_path / "ints.npz", header=header, points=np.zeros((3, 3), dtype=np.int64), inside=np.ones(3, bool))
    np.savez(tmp_path / "inside.npz", header=header, points=np.zeros((3, 3)), inside=np.ones(3))
    np.savez(tmp_path / "header.npz", header=np.array("[1, 2]"), points=np.zeros((3, 3)), inside=np.ones(3, bool))
    for name in ("ints", "inside", "header"):
        with pytest.raises(InputError):
            lt.Binding.load(tmp_path / f"{name}.npz")


# -- property-based fuzzing -----------------------------------------------------------
FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
_json_values = st.recursive(st.none() | st.booleans() | st.integers(-10 ** 12, 10 ** 12) | st.floats(allow_nan=False)
                            | st.text(max_size=8),
                            lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                                       max_size=4),
                            max_leaves=12)


def _paths(value, prefix=()):
    yield prefix
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, prefix + (key,))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _paths(item, prefix + (index,))


def test_a_ragged_pose_in_a_rig_document_is_an_input_error(tmp_path):
    # Found by the fuzzer below: a nested list numpy cannot make an array of.
    document = _document(tmp_path)
    document["deformers"][0]["pose"] = [None, []]
    with pytest.raises(InputError, match="deformers\\[0\\].pose"):
        _load_text(tmp_path, json.dumps(document))


@FUZZ
@given(data=st.data())
def test_fuzzed_rig_documents_load_or_raise_a_lattices_error(tmp_path, data):
    document = _document(tmp_path)
    for _ in range(data.draw(st.integers(1, 3))):
        paths = [p for p in _paths(document) if p]      # again after each change: the tree changes shape
        if not paths:
            break
        path = data.draw(st.sampled_from(paths))
        target = document
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = data.draw(_json_values)
    try:
        _load_text(tmp_path, json.dumps(document))
    except LatticesError:
        pass


@FUZZ
@given(data=st.data())
def test_fuzzed_binding_files_load_or_raise_a_lattices_error(tmp_path, data):
    _, path = _binding_file(tmp_path)
    raw = bytearray(path.read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    raw = raw[:data.draw(st.integers(0, len(raw)))]
    (tmp_path / "fuzz.npz").write_bytes(bytes(raw))
    try:
        lt.Binding.load(tmp_path / "fuzz.npz")
    except LatticesError:
        pass


@FUZZ
@given(text=st.text(max_size=200))
def test_fuzzed_rig_text_loads_or_raises_a_lattices_error(tmp_path, text):
    try:
        _load_text(tmp_path, text)
    except LatticesError:
        pass
