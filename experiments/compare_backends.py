"""Every registered lattice back-end, side by side, approximating the same smooth deformations.

Each back-end in `lattices.available_backends()` (iterated at run time, so new ones
join by registering) is built with ``around`` on the same bundled model at
comparable control-point counts and driven to approximate known smooth
target maps ``T`` -- a bend, a twist and a local bump -- by setting its
control points from the target:

* **fit**: least squares on the binding's weights, ``min_c |P + W (c - rest)
  - T(P)|^2 + 1e-6 |c - rest|^2`` over fitting samples ``P`` (every third
  vertex of the model), solved by LSQR on the sparse ``W`` (the small
  damping keeps controls that few samples constrain near rest);
* **at controls**: the target evaluated at the rest controls, ``c = T(rest)``
  (what an artist placing controls on the target would do; exact only for
  interpolating back-ends).

Reported per back-end and control count: the approximation error on every
vertex (RMS and largest, relative to the model's diagonal), locality (the
share of the lattice box's volume that one control point -- the one nearest
the model's centre -- influences, from its weights on a grid
over the controls' bounding box), smoothness
(statistics of the Jacobian determinant of the fitted bend at the vertices,
from `lattices.analysis.jacobian`: analytic where the back-end has one,
central differences otherwise; and the share of folds, ``det J <= 0``),
boundary continuity (the largest jump of displacement between neighbouring
grid points across the border of the bound region, relative to the grid
step, next to the largest such jump inside), bind and deform time (median
of repeated runs on a shared machine) and the binding's memory.

Writes ``research/comparison.md`` and ``research/comparison/*.png``.

Usage::

    python experiments/compare_backends.py [--out research/comparison.md] [--quick]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np
import scipy
import scipy.sparse.linalg as spla

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import lattices as lt  # noqa: E402
from lattices import viz  # noqa: E402
from lattices.timing import median_time  # noqa: E402

CONTROLS, QUICK_CONTROLS = (27, 64, 125, 216), (64,)
MODELS, QUICK_MODELS = ("bunny_coarse", "cow"), ("bunny_coarse",)
#: Grid points per axis of the locality and continuity probes.
GRID, QUICK_GRID, SMOKE_GRID = 16, 9, 5
#: --smoke: the fewest controls (and the coarsest probe grid) that still measure every back-end.
SMOKE_CONTROLS = (27,)
#: Central-difference step of the Jacobian (back-ends without an analytic one), relative to the model's diagonal.
STEP = 1e-4
#: Tikhonov damping of the least-squares fit (keeps controls that few samples constrain near rest).
DAMP = 1e-3
#: Weights below this count as no influence.
NO_INFLUENCE = 1e-12


# -- target maps on the model's box ----------------------------------------------------------------------------------
def targets(points: np.ndarray) -> dict:
    """The smooth target maps, scaled to the model's box: ``name -> T`` with ``T((n, 3)) -> (n, 3)``."""
    low, high = points.min(axis=0), points.max(axis=0)
    center, size = (low + high) / 2, float(np.max(high - low))
    peak = points[np.argmax(points[:, 1])]                      # the top of the model (the bunny's ears)

    def bend(p):
        """Bend about z: x along an arc of total angle 60 degrees, y the radius offset."""
        u = (p - center) / size
        angle = np.radians(60.0) * u[:, 0]
        radius = 1.0 / np.radians(60.0)
        r = radius - u[:, 1]
        out = np.column_stack([r * np.sin(angle), radius - r * np.cos(angle), u[:, 2]])
        return center + size * out

    def twist(p):
        """Twist about y by up to 90 degrees over the height."""
        u = (p - center) / size
        angle = np.radians(90.0) * u[:, 1]
        c, s = np.cos(angle), np.sin(angle)
        return center + size * np.column_stack([c * u[:, 0] + s * u[:, 2], u[:, 1], -s * u[:, 0] + c * u[:, 2]])

    def bump(p):
        """A Gaussian push along +y near the top of the model (width 0.15 of the size)."""
        d2 = np.sum((p - peak) ** 2, axis=1) / (0.15 * size) ** 2
        return p + 0.15 * size * np.exp(-d2)[:, None] * [0.0, 1.0, 0.0]

    return {"bend": bend, "twist": twist, "bump": bump}


def fitted_pose(deformer, binding, target_points):
    """Least-squares controls: ``rest + argmin |W d - (T(P) - P)|`` (LSQR on the sparse weights)."""
    weights = binding.weights.tocsr()
    goal = target_points - binding.points
    delta = np.column_stack([spla.lsqr(weights, goal[:, k], damp=DAMP, atol=1e-12, btol=1e-12, iter_lim=5000)[0]
                             for k in range(goal.shape[1])])
    return np.asarray(deformer.rest) + delta


def probe_grid(deformer, points, count):
    """A ``count^3`` grid over the model's box grown by a quarter on each side (reaching outside the lattice)."""
    low, high = points.min(axis=0), points.max(axis=0)
    pad = 0.25 * (high - low)
    axes = [np.linspace(a, b, count) for a, b in zip(low - pad, high + pad)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid, np.array([axis[1] - axis[0] for axis in axes])


def continuity(deformer, grid_binding, pose, count, steps):
    """``(largest jump across the bound region's border, largest jump inside)`` of displacement / grid step."""
    displacement = (deformer.deform(grid_binding, pose) - grid_binding.points).reshape(count, count, count, 3)
    inside = grid_binding.inside.reshape(count, count, count)
    border, interior = 0.0, 0.0
    for axis in range(3):
        jump = np.linalg.norm(np.diff(displacement, axis=axis), axis=-1) / steps[axis]
        a = np.take(inside, range(count - 1), axis=axis)
        b = np.take(inside, range(1, count), axis=axis)
        crossing = a != b
        if crossing.any():
            border = max(border, float(jump[crossing].max()))
        if (a & b).any():
            interior = max(interior, float(jump[a & b].max()))
    return border, interior


def locality(deformer, grid_binding, points) -> float:
    """Share of the controls' bounding box (probe grid points in it) influenced by the control nearest the centre."""
    rest = np.asarray(deformer.rest)
    center = (points.min(axis=0) + points.max(axis=0)) / 2
    control = int(np.argmin(np.linalg.norm(rest - center, axis=1)))
    influenced = np.abs(grid_binding.weights.tocsc()[:, control].toarray().ravel()) > NO_INFLUENCE
    in_box = np.all((grid_binding.points >= rest.min(axis=0)) & (grid_binding.points <= rest.max(axis=0)), axis=1)
    return float((influenced & in_box).sum() / max(in_box.sum(), 1))


# -- the run -----------------------------------------------------------------------------------------------------------
def measure(name, cls, model, mesh, controls, grid_count, quick, pictures):
    points = np.asarray(mesh.vertices)
    diagonal = float(np.linalg.norm(np.ptp(points, axis=0)))
    started = time.perf_counter()
    deformer = cls.around(points, controls=controls)
    build = time.perf_counter() - started
    binding = deformer.bind(points)                             # also compiles what the back-end compiles
    bind_ms, _ = median_time(lambda: deformer.bind(points), runs=1 if quick else 3)
    samples = points[::3]
    sample_binding = deformer.bind(samples)
    grid, steps = probe_grid(deformer, points, grid_count)
    grid_binding = deformer.bind(grid)
    maps = targets(points)
    row = {"model": model, "backend": name, "controls asked": controls,
           "controls": int(np.asarray(deformer.rest).shape[0]), "build s": build, "bind ms": bind_ms,
           "binding MB": binding.nbytes / 1e6}
    for target, T in maps.items():
        truth = T(points)
        for method in ("fit", "at controls"):
            pose = fitted_pose(deformer, sample_binding, T(samples)) if method == "fit" else T(np.asarray(deformer.rest))
            error = np.linalg.norm(deformer.deform(binding, pose) - truth, axis=1) / diagonal
            row[f"{target} {method} rms"] = float(np.sqrt(np.mean(error ** 2)))
            row[f"{target} {method} max"] = float(error.max())
            if method == "fit":
                pictures.setdefault((model, controls, target), []).append(
                    (mesh.with_vertices(deformer.deform(binding, pose)), deformer, pose, name))
                if target == "bend":
                    row["deform ms"], _ = median_time(lambda: deformer.deform(binding, pose), runs=3 if quick else 7)
                    jac = lt.analysis.jacobian(deformer, binding, pose, step=STEP * diagonal)
                    dets = lt.analysis.determinant(jac)
                    row["det J min"], row["det J mean"], row["det J std"] = dets.min(), dets.mean(), dets.std()
                    row["folds %"] = 100.0 * float(np.mean(dets <= 0))
                if target == "bump":
                    row["border jump"], row["interior jump"] = continuity(deformer, grid_binding, pose,
                                                                         grid_count, steps)
    row["locality %"] = 100.0 * locality(deformer, grid_binding, points)
    return row


def table(rows, columns) -> list[str]:
    def cell(value):
        return f"{value:.3g}" if isinstance(value, float) else str(value)

    return (["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
            + ["| " + " | ".join(cell(row.get(c, "-")) for c in columns) + " |" for row in rows] + [""])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "research" / "comparison.md")
    parser.add_argument("--quick", action="store_true", help="one model, one control count, a coarse probe grid")
    parser.add_argument("--smoke", action="store_true", help="the least that draws every picture (the test "
                        "suite's size; implies --quick)")
    parser.add_argument("--seed", type=int, default=0, help="seed (the comparison itself draws nothing random)")
    args = parser.parse_args(argv)
    args.quick = args.quick or args.smoke
    counts, models = (QUICK_CONTROLS, QUICK_MODELS) if args.quick else (CONTROLS, MODELS)
    grid_count = SMOKE_GRID if args.smoke else QUICK_GRID if args.quick else GRID
    counts = SMOKE_CONTROLS if args.smoke else counts
    backends = lt.available_backends()
    print(f"back-ends: {', '.join(backends)}; models {models}; controls {counts}", flush=True)
    rows, pictures = [], {}
    for model in models:
        mesh = lt.data.load(model)
        for controls in counts:
            for name, cls in backends.items():
                print(f"-- {model} {name} ~{controls} controls", flush=True)
                rows.append(measure(name, cls, model, mesh, controls, grid_count, args.quick, pictures))
    folder = args.out.parent / "comparison"
    shown = (models[0], 64 if 64 in counts else counts[-1])
    written = []
    for target in targets(np.asarray(lt.data.load(models[0]).vertices)):
        mesh = lt.data.load(shown[0])
        truth = targets(np.asarray(mesh.vertices))[target](np.asarray(mesh.vertices))
        items = [(mesh.with_vertices(truth), None, None, f"target: {target}")] + pictures[(*shown, target)]
        size = (160 * len(items), 180) if args.smoke else (260 * len(items), 280) if args.quick else (420 * len(items), 440)
        low, high = truth.min(axis=0), truth.max(axis=0)
        frame = np.stack([low - 0.25 * (high - low), high + 0.25 * (high - low)])
        written.append(viz.panels(folder / f"{target}.png", items, window_size=size, direction=(0.0, 0.3, 1.0),
                                  frame=frame))
        print(f"wrote {written[-1]}", flush=True)
    lines = ["# Lattice back-ends compared", "", __doc__.split("\n\n")[1].replace("\n", " "), "",
             __doc__.split("\n\n")[2], "", __doc__.split("\n\n")[3].replace("\n", " "), "",
             "## Approximation error (relative to the model's diagonal)", ""]
    for target in ("bend", "twist", "bump"):
        lines += [f"### {target}", ""]
        lines += table(rows, ["model", "backend", "controls", f"{target} fit rms", f"{target} fit max",
                              f"{target} at controls rms", f"{target} at controls max"])
    lines += ["## Locality, smoothness and continuity", "",
              "Smoothness is of the fitted bend, whose own det J is 1 - (pi/3) u_y (u_y the height over the model's size: 0.48 to 1.52 at most); continuity of the fitted bump. Back-ends whose `around` has a minimum size (extended: one tricubic cell, 64 controls) repeat rows at small counts.", ""]
    lines += table(rows, ["model", "backend", "controls", "locality %", "det J min", "det J mean", "det J std",
                          "folds %", "border jump", "interior jump"])
    lines += ["## Cost (one shared, loaded machine: timings are indicative)", ""]
    lines += table(rows, ["model", "backend", "controls", "build s", "bind ms", "deform ms", "binding MB"])
    lines += ["## Pictures", "", f"The fitted targets on {shown[0]} at about {shown[1]} controls, every back-end "
              "beside the target.", ""]
    lines += [f"![{p.stem}](comparison/{p.name})" for p in written] + [""]
    lines += ["## What this run ran on", "",
              f"* lattices {lt.__version__}, numpy {np.__version__}, scipy {scipy.__version__}, Python "
              f"{platform.python_version()} on {platform.system()} {platform.machine()}",
              f"* mode: {'smoke' if args.smoke else 'quick' if args.quick else 'full'}; seed {args.seed}; "
              f"written {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
              f"* back-ends: {', '.join(backends)}; models: {', '.join(models)}; controls asked: {counts}; "
              f"probe grid {grid_count}^3; Jacobian: `lattices.analysis.jacobian` (analytic where the "
              f"back-end has one, central differences of step {STEP} of the diagonal otherwise)", ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
