"""Barr deformers with ``origin=`` equal the Affine sandwich about that point."""

import numpy as np
import pytest

import lattices as lt

ROUND_OFF = 1e-12


def _sandwich(deformer_at_zero, origin):
    return lt.Compose([lt.Affine(offset=-origin), deformer_at_zero, lt.Affine(offset=origin)])


@pytest.mark.parametrize("make", [
    lambda origin: lt.Twist("y", rate=1.3, center=0.2, bounds=(-0.5, 0.7), origin=origin),
    lambda origin: lt.Twist("x", rate=-0.8, origin=origin),
    lambda origin: lt.Taper("z", (-0.5, 0.5, 1.2, 0.4), origin=origin),
    lambda origin: lt.Taper("x", lambda a: 1 + 0.3 * a ** 2, lambda a: 0.6 * a, bounds=(-1, 1), origin=origin),
    lambda origin: lt.Bend("y", "z", rate=0.9, center=0.1, bounds=(-0.6, 0.8), origin=origin),
    lambda origin: lt.Bend("x", "y", rate=1e-6, origin=origin),
])
def test_origin_equals_the_affine_sandwich(make):
    rng = np.random.default_rng(0)
    origin = np.array([3.0, -2.0, 5.0])
    points = origin + rng.uniform(-1.2, 1.2, (300, 3))
    moved = make(origin)
    sandwich = _sandwich(make(None), origin)
    np.testing.assert_allclose(moved(points), sandwich(points), atol=ROUND_OFF)
    np.testing.assert_allclose(moved.jacobian(moved.bind(points)), sandwich.jacobian(sandwich.bind(points)), atol=1e-9)
    np.testing.assert_allclose(moved.deform(moved.bind(points), moved.rest), points, atol=0)
    # The origin matters: about the world origin the same parameters give another map.
    assert np.abs(make(None)(points) - moved(points)).max() > 1e-9


def test_origin_in_fingerprint_repr_and_validation():
    assert lt.Twist("z", 1.0).fingerprint != lt.Twist("z", 1.0, origin=[1, 0, 0]).fingerprint
    assert "origin=[1.0, 0.0, 0.0]" in repr(lt.Twist("z", 1.0, origin=[1, 0, 0]))
    assert lt.Twist("z", 1.0, origin=[0, 0, 0]) == lt.Twist("z", 1.0)      # the world origin is the default
    assert "origin" not in repr(lt.Twist("z", 1.0))
    with pytest.raises(lt.InputError, match="`origin`"):
        lt.Bend(origin=[0, 0])
    with pytest.raises(lt.InputError, match="`origin`"):
        lt.Taper(origin=[np.nan, 0, 0])


def test_taper_to_point_about_an_origin():
    box = np.array([[4.0, 1.0, 0.0], [4.0, 1.0, 2.0], [6.0, 3.0, 2.0]])
    taper = lt.Taper.to_point(box, origin=[5.0, 2.0, 0.0])
    np.testing.assert_allclose(taper(box), [[4.0, 1.0, 0.0], [5.0, 2.0, 2.0], [5.0, 2.0, 2.0]], atol=ROUND_OFF)
