"""The deformers the contract suite (`test_contract.py`) runs.

Every registered lattice back-end joins automatically through
``around(points, controls=64)``.  Every other deformer (analytic, axial,
wires, wraps, scattered-data and cage deformers ...) joins by adding one
`Case` to `OTHERS` in the module that adds the deformer: a ``build(points)``
that makes it around the test points and, where its pose is not an array
shaped like ``rest``, a ``random_pose(deformer, rng)`` and the ``bad_poses``
it must refuse.  Every case must also round-trip through a rig file
(`tests/test_rig.py`): a new deformer class registers its rig kind in
`lattices.rig` (`register_kind`) in the same change.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

import lattices as lt


def array_pose(deformer, rng, scale=0.05):
    """``rest`` plus Gaussian noise: the default pose of array-posed deformers."""
    rest = np.asarray(deformer.rest, dtype=np.float64)
    return rest + rng.normal(0.0, scale, rest.shape)


def array_bad_poses(deformer):
    """A pose one control short and an infinite pose, both to be refused."""
    rest = np.asarray(deformer.rest, dtype=np.float64)
    return [rest[:-1], np.full(rest.shape, np.inf)]


@dataclass(frozen=True)
class Case:
    """One deformer under the contract suite."""

    build: Callable  # points -> deformer
    random_pose: Callable = array_pose  # (deformer, rng) -> pose
    bad_poses: Callable = array_bad_poses  # deformer -> list of poses to refuse


def _lattice(name):
    return Case(lambda points: lt.available_backends()[name].around(points, controls=64))


def _twist_pose(deformer, rng):
    return {"rate": float(rng.uniform(0.5, 1.5))}


def _affine_pose(deformer, rng):
    d = deformer.dim
    return {"matrix": np.eye(d) + rng.normal(0.0, 0.05, (d, d)), "offset": rng.normal(0.0, 0.05, d)}


def _affine_bad_poses(deformer):
    return [{"matrix": np.eye(2)}, {"matrix": np.full((3, 3), np.inf)}, np.eye(3), {"matrix": np.eye(3), "scale": 1.0}]


def _taper_pose(deformer, rng):
    return {"profile": (-1.0, 1.0, 1.0, float(rng.uniform(0.5, 0.9))), "derivative": None}


def _taper_bad_poses(deformer):
    return [{"profile": (0.0, 0.0, 1.0, 0.5)}, {"profile": (0.0, 1.0, np.nan, 1.0)},
            {"profile": (0.0, 1.0, 1.0, 0.5), "derivative": np.cos}, {"speed": 1.0}]


#: The random pose of each analytic deformer, by class name (the parts of a `Compose`).
_ANALYTIC_POSES = {"Affine": _affine_pose, "Taper": _taper_pose, "Twist": _twist_pose, "Bend": _twist_pose}


def _compose(points):
    # Parts at their default parameters: the random pose moves them (and their reprs stay one argument long).
    return lt.Compose([lt.Affine(), lt.Twist(axis="x"), lt.Taper(), lt.Bend()])


def _compose_pose(deformer, rng):
    return tuple(_ANALYTIC_POSES[type(part).__name__](part, rng) for part in deformer.deformers)


def _compose_bad_poses(deformer):
    rest = deformer.rest
    return [rest[:-1], (*rest, {"rate": 0.0}), ({"matrix": np.eye(2)}, *rest[1:]), {"rate": 1.0}]


def _axial(points):
    low, high = points.min(axis=0), points.max(axis=0)
    axis = lt.CatmullRom(np.linspace([low[0], 0.0, 0.0], [high[0], 0.0, 0.0], 6))
    return lt.AxialDeformer(axis, radius=0.5)


def _blend(mode):
    """Two overlapping lattices, each around one half of the points (and a bit of the other)."""
    def build(points):
        middle = np.median(points[:, 0])
        left = lt.Parallelepiped.around(points[points[:, 0] <= middle + 0.2], controls=27)
        right = lt.Parallelepiped.around(points[points[:, 0] >= middle - 0.2], controls=27)
        return lt.blend([left, right], mode=mode)
    return Case(build)


def _box_wrap(points):
    """A wrap whose control mesh is a quad box (4 x 3 x 3 faces a side) just around the points."""
    low, high = points.min(axis=0) - 0.1, points.max(axis=0) + 0.1
    axes = [np.linspace(low[k], high[k], count + 1) for k, count in enumerate((4, 3, 3))]
    index, vertices, faces = {}, [], []

    def vertex(point):
        key = tuple(np.round(point, 12))
        if key not in index:
            index[key] = len(vertices)
            vertices.append(point)
        return index[key]

    for normal in range(3):
        u, v = [k for k in range(3) if k != normal]
        for side in (0, 1):
            for i in range(len(axes[u]) - 1):
                for j in range(len(axes[v]) - 1):
                    ring = []
                    for a, b in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)):
                        corner = np.empty(3)
                        corner[normal], corner[u], corner[v] = (low, high)[side][normal], axes[u][a], axes[v][b]
                        ring.append(vertex(corner))
                    faces.append(ring if side else ring[::-1])
    return lt.Wrap(np.array(vertices), np.array(faces), radius=0.75, exponent=2.0)
def _wire_curve(points, y, z, kind=lt.CatmullRom):
    low, high = points.min(axis=0), points.max(axis=0)
    x = np.linspace(low[0], high[0], 6)
    return kind(np.c_[x, y + 0.1 * np.sin(3 * x), np.full_like(x, z)])


def _wire(points):
    return lt.Wire(_wire_curve(points, 0.0, 0.0), radius=0.5, scale=1.3, rotation=0.8,
                   locators=(lt.Locator(0.5, radius=0.6, twist=0.4),))


def _wires(points):
    return lt.WireDeformer([_wire(points),
                            lt.Wire(_wire_curve(points, 0.3, 0.2, lt.BSplineCurve), radius=0.4,
                                    domain=_wire_curve(points, 0.6, 0.2, lt.Polyline))],
                           mode="magnitude", exponent=2.0)


def _wire_pose(wire, rng, scale=0.05):
    controls = wire.curve.control_points
    return {"curve": controls + rng.normal(0.0, scale, controls.shape), "strength": float(rng.uniform(0.5, 1.0))}


def _wire_bad_poses(wire):
    controls = wire.curve.control_points
    return [controls[:-1], np.full(controls.shape, np.inf), lt.Polyline(controls), {"curve": controls, "speed": 1}]


def _wires_pose(deformer, rng):
    return [_wire_pose(wire, rng) for wire in deformer.wires]


def _wires_bad_poses(deformer):
    rest = [wire.curve for wire in deformer.wires]
    return [rest[:-1], rest + rest[:1], [_wire_bad_poses(deformer.wires[0])[0], rest[1]]]


def _skinning(points):
    """Two bones along x through the points' box."""
    low, high = points.min(axis=0), points.max(axis=0)
    middle = (low + high) / 2
    joints = [[low[0], middle[1], middle[2]], [middle[0], middle[1], middle[2]], [high[0], middle[1], middle[2]]]
    return lt.LinearBlendSkinning([joints[:2], joints[1:]])


def _one_bone(points):
    """One bone along x through the points' box: the default bones_per_point (2) is clamped to it."""
    low, high = points.min(axis=0), points.max(axis=0)
    middle = (low + high) / 2
    return lt.LinearBlendSkinning([[[low[0], middle[1], middle[2]], [high[0], middle[1], middle[2]]]])


#: Deformers that are not registered lattice back-ends.
OTHERS = {
    **{f"Blend-{mode}": _blend(mode) for mode in ("compose", "additive", "normalized")},
    "Twist": Case(lambda points: lt.Twist(axis="x"), _twist_pose,
                  lambda d: [{"rate": np.inf}, {"speed": 1.0}]),
    "Affine": Case(lambda points: lt.Affine(), _affine_pose, _affine_bad_poses),
    "Taper": Case(lambda points: lt.Taper(axis="x"), _taper_pose, _taper_bad_poses),
    "Bend": Case(lambda points: lt.Bend(axis="x", toward="y", bounds=(-0.5, 0.5)), _twist_pose,
                 lambda d: [{"rate": np.nan}, {"rate": 1.0, "toward": "z"}, "fast"]),
    "Compose": Case(_compose, _compose_pose, _compose_bad_poses),
    "AxialDeformer": Case(_axial),
    "AxialDeformer-around": Case(lambda points: lt.AxialDeformer.around(points, controls=6)),
    "DeCasteljauFFD": Case(lambda points: lt.DeCasteljauFFD.around(points, controls=4)),
    "DeCasteljauFFD-frames": Case(lambda points: lt.DeCasteljauFFD.around(points, controls=3, reading="frames",
                                                                          outside="tangent")),
    "Wrap": Case(_box_wrap),
    "Wire": Case(_wire, _wire_pose, _wire_bad_poses),
    "Wire-around": Case(lambda points: lt.Wire.around(points, controls=5, scale=1.2), _wire_pose, _wire_bad_poses),
    "WireDeformer": Case(_wires, _wires_pose, _wires_bad_poses),
    "LinearBlendSkinning": Case(_skinning),
    "LinearBlendSkinning-one-bone": Case(_one_bone),
    "RBF": Case(lambda points: lt.RBF.around(points, controls=64)),
    "RBF-wendland": Case(lambda points: lt.RBF.around(points, controls=64, kernel="wendland_c2", degree=-1)),
    "RBF-local": Case(lambda points: lt.RBF.around(points, controls=64, neighbors=16)),
    "IDW": Case(lambda points: lt.IDW.around(points, controls=64)),
    "IDW-radius": Case(lambda points: lt.IDW.around(points, controls=64, radius=0.6)),
    "Cage": Case(lambda points: lt.Cage.around(points, controls=26)),
    "Cage-harmonic": Case(lambda points: lt.Cage.around(points, controls=26, coordinates="harmonic", resolution=0.15)),
}


def cases() -> dict[str, Case]:
    """Every case: the registered back-ends first, then `OTHERS`."""
    return {**{name: _lattice(name) for name in lt.available_backends()}, **OTHERS}
