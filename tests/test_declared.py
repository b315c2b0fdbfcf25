"""The declared model, checked over every contract case and every declared class.

Every public deformer declares its parameters once (`lattices.declared`);
from that declaration come immutability, the fingerprint, ``repr``, equality
and the rig round trip, and the glossary (`lattices.glossary`) gives every
parameter name one role.  These tests read the declarations themselves.
"""

import inspect
import re

import numpy as np
import pytest

import lattices as lt
from contract_cases import cases
from lattices.declared import ROLES, Declared, declared_classes
from lattices.glossary import OUTSIDE, TERMS

CASES = cases()


def _points(seed=0, n=400):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n, 3)) * [1.0, 0.6, 0.8]


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    spec = CASES[request.param]
    points = _points()
    deformer = spec.build(points)
    return deformer, points, lambda seed: spec.random_pose(deformer, np.random.default_rng(seed))


def _public_deformer_classes():
    return sorted({value for name, value in vars(lt).items()
                   if isinstance(value, type) and issubclass(value, lt.Deformer) and not inspect.isabstract(value)
                   and not name.startswith("_")}, key=lambda c: c.__name__)


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return np.array_equal(np.asarray(a), np.asarray(b))


# -- every public class is declared and under the contract ------------------------------
def test_every_public_deformer_class_declares_its_parameters():
    undeclared = [c.__name__ for c in _public_deformer_classes() if "parameters" not in c.__dict__]
    assert not undeclared


def test_every_public_deformer_class_is_under_the_contract():
    covered = {type(spec.build(_points(n=200))).__name__ for spec in CASES.values()}
    missing = [c.__name__ for c in _public_deformer_classes() if c.__name__ not in covered]
    assert not missing


def test_declared_defaults_and_order_match_the_constructors():
    for name, cls in declared_classes().items():
        signature = inspect.signature(cls)
        assert [p.name for p in cls.parameters] == list(signature.parameters), name
        for p in cls.parameters:
            default = signature.parameters[p.name].default
            assert p.required == (default is inspect.Parameter.empty), (name, p.name)


# -- the glossary as data --------------------------------------------------------------
def test_every_declared_name_has_one_meaning_in_the_glossary():
    problems = []
    for name, cls in declared_classes().items():
        for p in cls.parameters:
            term = TERMS.get(p.name)
            if term is None:
                problems.append(f"{name}.{p.name}: not in the glossary")
            elif p.role not in term.roles:
                problems.append(f"{name}.{p.name}: role {p.role!r}, the glossary's is {term.roles}")
    assert not problems, "\n".join(problems)


def test_glossary_roles_are_known_and_choices_use_one_spelling():
    assert all(set(term.roles) <= set(ROLES) for term in TERMS.values())
    spelling = re.compile(r"^([a-z][a-z0-9]*(_[a-z0-9]+)*|C[0-9])$")
    bad = [f"{name}.{p.name}={choice!r}" for name, cls in declared_classes().items() for p in cls.parameters
           for choice in p.choices if not spelling.match(str(choice))]
    assert not bad


def test_every_outside_policy_is_one_of_the_glossary_set():
    bad = [f"{name}: {p.choices}" for name, cls in declared_classes().items() for p in cls.parameters
           if p.name == "outside" and not set(p.choices) <= set(OUTSIDE)]
    assert not bad


def test_no_name_is_declared_with_two_roles():
    roles = {}
    for name, cls in declared_classes().items():
        for p in cls.parameters:
            roles.setdefault(p.name, set()).add(p.role)
    mixed = {k: v for k, v in roles.items() if len(v) > 1 and not v <= set(TERMS.get(k, TERMS["degree"]).roles)}
    assert not mixed


# -- what the declaration gives every deformer -------------------------------------------
def test_assignment_is_refused_and_the_fingerprint_never_goes_stale(case):
    deformer, _, _ = case
    fingerprint = deformer.fingerprint
    names = [p.name for p in type(deformer).parameters] + [k for k in vars(deformer) if not k.startswith("__")]
    for name in names:
        with pytest.raises(AttributeError, match="immutable"):
            setattr(deformer, name, None)
    with pytest.raises(AttributeError, match="immutable"):
        deformer.brand_new_attribute = 1.0
    assert deformer.fingerprint == fingerprint


def test_check_pose_is_idempotent(case):
    deformer, _, random_pose = case
    for pose in (random_pose(5), deformer.rest):
        once = deformer.check_pose(pose)
        assert _same(deformer.check_pose(once), once)


def test_rebuilt_from_its_params_bit_for_bit(case):
    deformer, points, random_pose = case
    again = type(deformer).from_params(deformer.to_params())
    assert again.fingerprint == deformer.fingerprint
    assert again == deformer and hash(again) == hash(deformer)
    pose = random_pose(6)
    assert np.array_equal(again.deform(again.bind(points), pose), deformer.deform(deformer.bind(points), pose))


def test_repr_follows_the_one_pattern(case):
    deformer, _, _ = case
    text = repr(deformer)
    cls = type(deformer)
    match = re.fullmatch(rf"{cls.__name__}\((.*)\)", text, flags=re.S)
    assert match, text
    shown, depth, start = [], 0, 0                   # the argument names at the top level only
    body = match.group(1)
    for i, char in enumerate(body + ","):
        if char in "([{<":
            depth += 1
        elif char in ")]}>":
            depth -= 1
        elif char == "," and depth == 0:
            item = body[start:i].strip()
            if item:
                shown.append(re.match(r"([a-z_]+)=", item).group(1))
            start = i + 1
    declared = [p.name for p in cls.parameters]
    assert shown == [n for n in declared if n in shown], text        # declared names, in declared order
    assert {p.name for p in cls.parameters if p.required} <= set(shown), text


def test_grid_poses_round_trip_on_every_lattice_with_a_grid(case):
    deformer, _, random_pose = case
    if not isinstance(deformer, lt.LinearDeformer) or deformer.grid_shape is None:
        pytest.skip("controls are not on a grid")
    pose = random_pose(7)
    grid = deformer.grid(pose)
    assert grid.shape == (*deformer.grid_shape, deformer.dim)
    assert np.array_equal(deformer.check_pose(grid), deformer.check_pose(pose))
    assert np.array_equal(grid[(0,) * len(deformer.grid_shape)], pose[deformer.index(*(0,) * len(deformer.grid_shape))])


def test_equal_parameters_make_equal_deformers_and_others_differ(case):
    deformer, _, _ = case
    params = deformer.to_params()
    assert type(deformer).from_params(params) == deformer
    assert deformer != object()


# -- the machinery itself, on a class of its own --------------------------------------------
class _Probe(Declared):
    """A tiny declared class: the machinery without any deformer around it."""

    from lattices.declared import Param as _Param
    from lattices.errors import as_positive as _positive

    parameters = (_Param("control_points", "points"),
                  _Param("radius", "distance", 1.0, check=lambda v, n: _Probe._positive(v, n)),
                  _Param("mode", "choice", "additive", choices=("additive", "magnitude")))

    def __init__(self, control_points, radius=1.0, mode="additive"):
        self.control_points = np.asarray(control_points)


def test_arguments_are_copied_checked_and_frozen():
    points = np.zeros((12, 3))
    probe = _Probe(points, 2)
    points[0, 0] = 5.0                          # the caller's array, edited after construction
    assert probe.to_params()["control_points"][0, 0] == 0.0
    assert probe.to_params()["radius"] == 2.0 and isinstance(probe.to_params()["radius"], float)
    with pytest.raises(ValueError, match="read-only"):
        probe.to_params()["control_points"][0, 0] = 1.0
    with pytest.raises(lt.InputError, match="`mode` must be one of"):
        _Probe(points, mode="local")
    with pytest.raises(lt.InputError, match="`radius`"):
        _Probe(points, radius=-1.0)


def test_repr_shows_required_and_changed_arguments_only():
    assert repr(_Probe(np.zeros((12, 3)))) == "_Probe(control_points=<(12, 3) float64 array>)"
    assert repr(_Probe(np.zeros((2, 3)), mode="magnitude")) == \
        "_Probe(control_points=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], mode='magnitude')"


def test_a_declaration_that_disagrees_with_its_constructor_is_refused():
    from lattices.declared import Param

    with pytest.raises(TypeError, match="in order"):
        class _Wrong(Declared):
            parameters = (Param("radius", "distance", 1.0),)

            def __init__(self, radius=1.0, mode="additive"):
                pass
    with pytest.raises(TypeError, match="default"):
        class _WrongDefault(Declared):
            parameters = (Param("radius", "distance", 2.0),)

            def __init__(self, radius=1.0):
                pass


def test_caches_live_outside_the_frozen_state():
    probe = _Probe(np.zeros((3, 3)))
    digest = probe.identity_digest()
    probe._cache["plan"] = "anything"
    assert probe.identity_digest() == digest
    with pytest.raises(AttributeError, match="immutable"):
        del probe.control_points


# -- the protocol's optional hooks have one signature ------------------------------------
def test_every_jacobian_takes_a_binding_and_a_pose():
    for cls in _public_deformer_classes():
        hook = getattr(cls, "jacobian", None)
        if hook is None:
            continue
        names = list(inspect.signature(hook).parameters)
        assert names[:3] == ["self", "binding", "pose"], (cls.__name__, names)


def test_around_takes_the_same_first_arguments_everywhere():
    for cls in _public_deformer_classes():
        around = getattr(cls, "around", None)
        if around is None:
            continue
        parameters = inspect.signature(around).parameters
        names = list(parameters)
        assert names[:2] == [names[0], "controls"] and "padding" in names, (cls.__name__, names)
        assert parameters["controls"].default is None, cls.__name__


# -- the contract in 2-D and in float32, where a class supports them -------------------------
def _planar_cases():
    rng = np.random.default_rng(3)
    points = rng.uniform(-1, 1, (300, 2)) * [1.0, 0.6]
    return points, {
        "Parallelepiped": lambda: lt.Parallelepiped.around(points, shape=(4, 3)),
        "Parallelepiped-bspline": lambda: lt.Parallelepiped.around(points, shape=(6, 5), basis="bspline"),
        "Dirichlet": lambda: lt.Dirichlet.around(points, controls=20),
        "RBF": lambda: lt.RBF.around(points, controls=20),
        "IDW": lambda: lt.IDW.around(points, controls=20),
        "Affine": lambda: lt.Affine(np.array([[1.0, 0.2], [0.0, 0.9]]), [0.1, 0.0]),
    }


@pytest.mark.parametrize("name", list(_planar_cases()[1]))
def test_planar_deformers_keep_the_contract(name):
    points, builders = _planar_cases()
    deformer = builders[name]()
    assert deformer.dim == 2
    binding = deformer.bind(points)
    np.testing.assert_allclose(deformer.deform(binding, deformer.rest), points, atol=1e-9, rtol=0)
    if isinstance(deformer, lt.LinearDeformer):
        rest = np.asarray(deformer.rest)
        pose = rest + np.random.default_rng(4).normal(0.0, 0.05, rest.shape)
        np.testing.assert_allclose(deformer.deform(binding, pose), points + binding.weights @ (pose - rest),
                                   atol=1e-12)
    else:
        pose = deformer.pose
    again = type(deformer).from_params(deformer.to_params())
    assert again.fingerprint == deformer.fingerprint
    assert np.array_equal(again.deform(again.bind(points), pose), deformer.deform(binding, pose))


def test_float32_deformers_keep_float32_and_agree_with_float64(case):
    deformer, points, random_pose = case
    if not deformer.float32:
        pytest.skip("computes in float64")
    pose = random_pose(8)
    single = deformer.deform(deformer.bind(points.astype(np.float32)), pose)
    assert single.dtype == np.float32
    np.testing.assert_allclose(single, deformer.deform(deformer.bind(points), pose), atol=1e-5)


def test_fingerprints_do_not_depend_on_the_process(case):
    """Every recorded argument digests by value (no object identities), so a binding saved in one
    process is accepted by the same deformer rebuilt in another."""
    import json

    from lattices.declared import _token

    deformer, _, _ = case
    text = json.dumps(_token(deformer.to_params()))
    assert '"$object"' not in text, text[:300]


def test_pickle_and_deepcopy_rebuild_the_same_sealed_deformer(case):
    import copy
    import pickle

    deformer, points, random_pose = case
    for again in (pickle.loads(pickle.dumps(deformer)), copy.deepcopy(deformer)):
        assert type(again) is type(deformer) and again.fingerprint == deformer.fingerprint
        with pytest.raises(AttributeError, match="immutable"):
            again.brand_new_attribute = 1.0
    pose = random_pose(9)
    assert np.array_equal(again.deform(again.bind(points[:50]), pose), deformer.deform(deformer.bind(points[:50]), pose))


def test_to_params_hands_out_copies():
    frames = lt.RotationMinimisingFrames(lt.CatmullRom(np.linspace([0, 0, 0], [1, 0.2, 0], 5)), twist=[0.0, 0.5, 1.0])
    fingerprint = frames.identity_digest(pose=True)
    params = frames.to_params()
    params["twist"][1] = 3.0
    assert frames.to_params()["twist"][1] == 0.5 and frames.identity_digest(pose=True) == fingerprint


def test_a_subclass_with_its_own_init_must_declare():
    with pytest.raises(TypeError, match="declare"):
        class Box(lt.Parallelepiped):
            def __init__(self, size, outside="identity"):
                super().__init__([0, 0, 0], np.eye(3) * size, 3, outside=outside)


def test_a_function_is_no_choice():
    with pytest.raises(lt.InputError, match="`outside`"):
        lt.Parallelepiped([0, 0, 0], np.eye(3), 3, outside=len)


def test_one_lattice_has_one_fingerprint_whatever_the_spelling():
    a = lt.Parallelepiped([0, 0, 0], np.eye(3), 3)
    b = lt.Parallelepiped([0, 0, 0], np.eye(3), (3, 3, 3), degree=2)
    assert a == b and a.fingerprint == b.fingerprint
    assert np.array_equal(b.deform(a.bind(_points()), a.rest + 0.1), a.deform(a.bind(_points()), a.rest + 0.1))
