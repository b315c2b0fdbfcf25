"""The one falloff registry (`lattices.geometry.falloff`), against the formulas written out here."""

import numpy as np
import pytest

from lattices.errors import InputError
from lattices.geometry.falloff import FALLOFFS, PROFILES, check_falloff, falloff_values, falloff_weights

#: Each profile's formula, written separately from the registry.
FORMULAS = {
    "smooth": lambda x: (1 - x ** 2) ** 2,
    "cubic": lambda x: 1 - 3 * x ** 2 + 2 * x ** 3,
    "linear": lambda x: 1 - x,
    "none": lambda x: np.ones_like(x),
}


def test_the_registry_names_every_profile_once():
    assert FALLOFFS == tuple(PROFILES) == tuple(FORMULAS)
    with pytest.raises(TypeError):
        PROFILES["new"] = FORMULAS["linear"]          # read-only


@pytest.mark.parametrize("name", FALLOFFS)
def test_profiles_follow_their_formula_and_vanish_from_the_radius_on(name):
    x = np.linspace(0.0, 2.0, 81)
    values = falloff_values(name, x)
    inside = x < 1
    np.testing.assert_allclose(values[inside], FORMULAS[name](x[inside]), rtol=0, atol=1e-15)
    assert values[0] == 1.0 and np.all(values[~inside] == 0.0)
    assert np.all((values >= 0) & (values <= 1))


@pytest.mark.parametrize("name", ["smooth", "cubic"])
def test_the_c1_profiles_have_zero_slope_at_both_ends(name):
    h = 1e-6
    for at in (h, 1 - h):
        slope = (FORMULAS[name](at + h / 2) - FORMULAS[name](at - h / 2)) / h
        assert abs(slope) < 1e-5


def test_weights_by_distance_with_and_without_an_inner_radius():
    d = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 3.0])
    np.testing.assert_array_equal(falloff_weights("linear", d, 2.0), [1.0, 0.75, 0.5, 0.25, 0.0, 0.0])
    np.testing.assert_array_equal(falloff_weights("linear", d, 2.0, inner_radius=1.0), [1, 1, 1, 0.5, 0, 0])
    per_point = falloff_weights("none", d, np.array([1.0, 1.0, 1.0, 2.0, 4.0, 4.0]))
    np.testing.assert_array_equal(per_point, [1, 1, 0, 1, 1, 1])


def test_a_callable_is_checked_once_and_evaluated_inside_the_radius_only():
    seen = []

    def cosine(x):
        seen.append(x.copy())
        return 0.5 + 0.5 * np.cos(np.pi * x)

    assert check_falloff(cosine) is cosine
    seen.clear()
    values = falloff_values(cosine, np.array([0.0, 0.5, 1.0, np.inf]))
    np.testing.assert_allclose(values, [1.0, 0.5, 0.0, 0.0], atol=1e-15)
    assert len(seen) == 1 and seen[0].tolist() == [0.0, 0.5]


@pytest.mark.parametrize("bad, message", [
    ("gaussian", "falloff"),
    (3.0, "callable"),
    (lambda x: x, "1 at 0"),
    (lambda x: 1 - x / 2, "0 at 1"),
    (lambda x: (1 - x) * (1 + 3 * x), r"\[0, 1\]"),
    (lambda x: np.ones(3), "one finite value"),
    (lambda x: 1 / 0, "failed"),
])
def test_bad_falloffs_are_refused_by_name(bad, message):
    with pytest.raises(InputError, match=message):
        check_falloff(bad, "falloff")
