"""Off-screen pictures with pyvista.

Everything here renders without a display (pyvista falls back to OSMesa or
EGL on a headless machine) and writes PNG files.  Models may be a `Mesh`, a
``(vertices, faces)`` pair, a pyvista dataset or anything with ``vertices``
and ``faces``; deformers of every kind are drawn, with or without a control
net.

* `net_of` -- what a picture draws for a deformer at a pose: control points,
  net lines and curves;
* `lattice_lines` -- a deformer's control net as a pyvista line set;
* `render` -- one view of some meshes and control nets;
* `panels` -- several views side by side under one camera;
* `before_after` -- the rest and the deformed model side by side, each with its
  control net (or every net of a stack), optionally coloured by displacement
  with a scale bar in a column of its own;
* `edit` -- an interactive window: drag control points, the model follows
  (of one deformer, or of the `editable` deformers of a stack).

A deformer controls its picture with a ``picture_net(pose)`` method returning
the same dict as `net_of`; without one, an array pose is drawn as its control
points joined by ``control_edges``, and a pose of parameters (`Twist`,
`Affine` ...) draws the model alone.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import InputError, as_points
from .geometry.mesh import Mesh

__all__ = ["net_of", "lattice_lines", "render", "panels", "before_after", "edit", "editable", "Editor",
           "handles_of"]

MODEL_COLOR = "#d9c7a3"
EDGE_COLOR = "#555555"
NET_COLOR = "#2f5d8a"
CURVE_COLOR = "#b03a2e"
WINDOW = (1600, 800)
#: Width of the colour bar's column, relative to a panel's width (`BAR_WEIGHT` / `PANEL_WEIGHT`).
PANEL_WEIGHT, BAR_WEIGHT = 10, 3
#: A control counts as moved when it moved farther than this fraction of the net's size.
MOVED = 1e-9


def _pyvista():
    import pyvista as pv

    pv.OFF_SCREEN = True
    try:
        from vtkmodules.vtkCommonCore import vtkLogger

        vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    except ImportError:  # pragma: no cover - older VTK
        pass
    return pv


def _three(points):
    points = np.asarray(points, dtype=np.float64)
    return points if points.shape[1] == 3 else np.hstack([points, np.zeros((len(points), 1))])


def _stack_of(deformer, pose):
    """``(deformers, poses)`` when ``deformer`` is a stack (a list or tuple of deformers), else None."""
    if not isinstance(deformer, (list, tuple)):
        return None
    if pose is None:
        pose = [None] * len(deformer)
    if not isinstance(pose, (list, tuple)) or len(pose) != len(deformer):
        raise InputError(f"`pose` must hold one pose per deformer of the stack ({len(deformer)}), got "
                         f"{type(pose).__name__}{f' of length {len(pose)}' if isinstance(pose, (list, tuple)) else ''}")
    return list(deformer), list(pose)


def _merged(nets) -> dict:
    """One net drawing every net of ``nets`` (a stack's): points stacked, edges renumbered."""
    merged = net_of(None)
    if not nets:
        return merged
    offsets = np.cumsum([0] + [len(n["points"]) for n in nets])
    merged["points"] = np.vstack([n["points"] for n in nets])
    merged["edges"] = np.vstack([np.asarray(n["edges"], np.int64).reshape(-1, 2) + o for n, o in zip(nets, offsets)])
    merged["curves"] = [curve for n in nets for curve in n["curves"]]
    if any("moved" in n for n in nets):
        merged["moved"] = np.concatenate([n.get("moved", np.ones(len(n["points"]), bool)) for n in nets])
    return merged


def net_of(deformer, pose=None, moved_only: bool = False) -> dict:
    """What a picture draws for ``deformer`` at ``pose`` (default: its rest pose).

    Parameters
    ----------
    deformer : Deformer, sequence of Deformer, or None
        A sequence is a stack (`lattices.rig`): every net of it is drawn,
        each where its controls are (not carried through the deformers
        after it).
    pose : optional
        Any pose the deformer accepts; for a stack, one per deformer (or None).
    moved_only : bool
        Keep only the controls that moved away from ``rest`` (and the net
        lines touching them).

    Returns
    -------
    dict
        ``"points"`` ``(m, 3)`` float control points (``(0, 3)`` when there are
        none to draw), ``"edges"`` ``(E, 2)`` int lines between them, and
        ``"curves"`` a list of ``(k, 3)`` polylines (an axis curve, a spine).
    """
    empty = {"points": np.zeros((0, 3)), "edges": np.zeros((0, 2), dtype=np.int64), "curves": []}
    if deformer is None:
        return empty
    stack = _stack_of(deformer, pose)
    if stack is not None:
        nets = [net_of(d, p, moved_only) for d, p in zip(*stack)]
        return _merged(nets)
    hook = getattr(deformer, "picture_net", None)
    if hook is not None:
        net = dict(empty, **hook(pose))
        rest = hook(None)["points"] if moved_only else None
    else:
        rest = deformer.rest
        if not isinstance(rest, np.ndarray) or rest.ndim != 2:
            return empty                              # a pose of parameters: nothing to draw
        points = deformer.check_pose(rest if pose is None else pose)
        edges = getattr(deformer, "control_edges", None)
        net = dict(empty, points=_three(points),
                   edges=np.zeros((0, 2), np.int64) if edges is None else np.asarray(edges, np.int64))
    net["points"] = _three(net["points"]) if len(net["points"]) else np.zeros((0, 3))
    if moved_only and len(net["points"]):
        rest = _three(rest)
        size = float(np.linalg.norm(np.ptp(rest, axis=0))) or 1.0
        moved = np.linalg.norm(net["points"] - rest, axis=1) > MOVED * size
        edges = net["edges"]
        edges = edges[moved[edges].any(axis=1)] if len(edges) else edges
        keep = moved.copy()
        keep[edges.ravel()] = True
        renumber = np.cumsum(keep) - 1
        net["points"], net["edges"] = net["points"][keep], renumber[edges]
        net["moved"], net["index"] = moved[keep], np.flatnonzero(keep)
    return net


def _rest_of(deformer, moved_net) -> dict:
    """The rest positions of the controls kept in ``moved_net`` (a `net_of` with ``moved_only``)."""
    rest = net_of(deformer)
    if "index" not in moved_net:
        return rest
    return dict(rest, points=rest["points"][moved_net["index"]], edges=moved_net["edges"], moved=moved_net["moved"])


def lattice_lines(deformer, pose=None, moved_only: bool = False):
    """The control net of ``deformer`` (at ``pose``, default rest) as ``pyvista.PolyData``.

    Deformers with a ``control_edges`` property ``(E, 2)`` are drawn as lines;
    others as their control points alone (see `net_of`).
    """
    pv = _pyvista()
    net = net_of(deformer, pose, moved_only)
    lines = pv.PolyData(net["points"])
    if len(net["edges"]):
        lines.lines = np.hstack([np.full((len(net["edges"]), 1), 2), net["edges"]]).ravel()
    return lines


def _camera(points, direction=(1.0, 0.7, 1.6), view_up=(0.0, 1.0, 0.0), aspect=1.0):
    """A camera looking at all of ``points`` from ``direction``, with ``view_up`` up.

    The eye is far enough that the bounding sphere fits the narrower of the
    vertical (30 degree) and horizontal fields of view of a panel of width /
    height ``aspect``.
    """
    low, high = points.min(axis=0), points.max(axis=0)
    center = (low + high) / 2
    radius = max(np.linalg.norm(high - low) / 2, 1e-12)
    half = np.radians(15.0)
    half = min(half, np.arctan(np.tan(half) * aspect))
    direction = np.asarray(direction, dtype=np.float64)
    direction /= np.linalg.norm(direction)
    return [tuple(center + direction * radius / np.sin(half) * 1.02), tuple(center), tuple(view_up)]


def _add(plotter, mesh, net, title=None, scalars=None, scalar_range=None, label="displacement", show_edges=False):
    """Draw one panel; returns the model's actor."""
    model = mesh.to_pyvista(data=False)
    if scalars is None:
        actor = plotter.add_mesh(model, color=MODEL_COLOR, smooth_shading=not show_edges, specular=0.2,
                                 show_edges=show_edges, edge_color=EDGE_COLOR, line_width=1)
    else:
        model.point_data[label] = scalars
        actor = plotter.add_mesh(model, scalars=label, cmap="viridis", clim=scalar_range, smooth_shading=True,
                                 specular=0.2, show_scalar_bar=False)     # the bar gets a column of its own
    pv = _pyvista()
    if len(net["points"]) and len(net["edges"]):
        lines = pv.PolyData(net["points"])
        lines.lines = np.hstack([np.full((len(net["edges"]), 1), 2), net["edges"]]).ravel()
        plotter.add_mesh(lines, color=NET_COLOR, line_width=1 if net["curves"] else 2, render_lines_as_tubes=False)
    for curve in net["curves"]:                    # over the net lines: a curve is what the deformer follows
        plotter.add_mesh(pv.lines_from_points(np.asarray(curve, dtype=np.float64)), color=CURVE_COLOR,
                         line_width=5, render_lines_as_tubes=True)
    if len(net["points"]):
        points = pv.PolyData(net["points"])
        moved = net.get("moved")
        if moved is not None and not moved.all():
            plotter.add_mesh(pv.PolyData(net["points"][~moved]), color=NET_COLOR, point_size=5,
                             render_points_as_spheres=True, style="points")
            points = pv.PolyData(net["points"][moved])
        plotter.add_mesh(points, color=NET_COLOR, point_size=8, render_points_as_spheres=True, style="points")
    if title:
        plotter.add_text(title, font_size=12, color="black")
    return actor


def render(path: str | os.PathLike, mesh, deformer=None, pose=None, title: str | None = None,
           window_size=(900, 800), direction=(1.0, 0.7, 1.6), view_up=(0.0, 1.0, 0.0), *,
           net: bool = True, moved_only: bool = False, scalars=None) -> Path:
    """Render ``mesh`` (and the control net of ``deformer`` at ``pose``) to a PNG.

    The camera looks along ``-direction`` at everything drawn, with
    ``view_up`` pointing up.  ``net``, ``moved_only`` and ``scalars`` are as
    in `panels`.  Returns the path written.
    """
    return panels(path, [(mesh, deformer, pose, title, scalars)], window_size, direction, view_up,
                  net=net, moved_only=moved_only)


def panels(path: str | os.PathLike, items, window_size=None, direction=(1.0, 0.7, 1.6),
           view_up=(0.0, 1.0, 0.0), *, net: bool = True, moved_only: bool = False,
           label: str = "displacement", frame=None, show_edges: bool = False) -> Path:
    """Several views side by side in one PNG, all under one camera.

    Parameters
    ----------
    path : str or PathLike
        PNG file to write (folders are created).
    items : sequence of (mesh, deformer, pose, title) or (mesh, deformer, pose, title, scalars)
        One panel each; ``deformer`` (or None) is what to draw beside the
        model at ``pose`` (None: its rest pose): its control net, its curve,
        or nothing for a deformer driven by parameters (a dict from `net_of`
        is drawn as it is).  ``scalars`` (n,)
        float, optional, colour the model (with a scale bar; one colour range
        over all panels).
    window_size : (int, int), optional
        Default: 800 x 800 pixels per panel.  With ``scalars``, the scale
        bar takes a column of its own right of the panels
        (`BAR_WEIGHT` / `PANEL_WEIGHT` of a panel's width, out of the same
        window), so it never covers a model or its net.
    direction, view_up : (3,) float
        Camera direction (from the model towards the eye) and up vector; the
        camera frames everything drawn in every panel.
    net : bool
        Draw the control nets and curves (False: the models alone).
    moved_only : bool
        Draw only the controls that moved from rest, and the net lines
        touching them.
    label : str
        Title of the scale bar.
    frame : (k, 3) float, optional
        Points the camera frames instead of everything drawn (a close-up of
        part of the model).
    show_edges : bool
        Draw the triangle edges with flat shading (uncoloured models), to show a
        mesh's resolution.
    """
    plotter = _panels_plotter(items, window_size, direction, view_up, net=net, moved_only=moved_only, label=label,
                              frame=frame, show_edges=show_edges)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        plotter.screenshot(str(path))
    finally:
        plotter.close()
    return path


def _panels_plotter(items, window_size=None, direction=(1.0, 0.7, 1.6), view_up=(0.0, 1.0, 0.0), *,
                    net: bool = True, moved_only: bool = False, label: str = "displacement", frame=None,
                    show_edges: bool = False):
    """The off-screen plotter `panels` takes its picture of (not yet rendered); the caller closes it.

    Coloured models get their scale bar in a narrow column of its own right
    of the panels, so that it never covers a model or its net (in a corner
    of a panel it hid the cow's tail).
    """
    pv = _pyvista()
    prepared = []
    for item in items:
        if len(item) not in (4, 5):
            raise InputError(f"`items` entries must be (mesh, deformer, pose, title[, scalars]), got {len(item)} values")
        mesh, deformer, pose, title, scalars = (*item, None)[:5]
        mesh = Mesh.coerce(mesh)
        if isinstance(deformer, dict):                # a net from `net_of`, already drawn
            drawn = dict(net_of(None), **deformer) if net else net_of(None)
        else:
            drawn = net_of(deformer, pose, moved_only) if net else net_of(None)
        if scalars is not None:
            scalars = np.asarray(scalars, dtype=np.float64)
            if scalars.shape != (mesh.n_vertices,) or not np.isfinite(scalars).all():
                raise InputError(f"`scalars` must be {mesh.n_vertices} finite values, got shape {scalars.shape}")
        prepared.append((mesh, drawn, title, scalars))
    if not prepared:
        raise InputError("`items` must hold at least one panel")
    coloured = [s for _, _, _, s in prepared if s is not None]
    scalar_range = None
    if coloured:
        scalar_range = (float(min(s.min() for s in coloured)), float(max(s.max() for s in coloured)))
        if scalar_range[1] <= scalar_range[0]:
            scalar_range = (scalar_range[0], scalar_range[0] + 1e-12)
    n_panels = len(prepared)
    window_size = window_size or (800 * n_panels, 800)
    weights = [PANEL_WEIGHT] * n_panels + ([BAR_WEIGHT] if coloured else [])
    panel_width = window_size[0] * PANEL_WEIGHT / sum(weights)
    drawn_points = [np.vstack([m.vertices, d["points"], *d["curves"]]) for m, d, _, _ in prepared]
    shown = np.vstack(drawn_points) if frame is None else as_points(frame, "frame")
    camera = _camera(shown, direction, view_up, aspect=panel_width / window_size[1])
    plotter = pv.Plotter(off_screen=True, window_size=window_size, shape=(1, len(weights)),
                         col_weights=weights if coloured else None)
    plotter.set_background("white")
    bar_mapper = None
    for column, (mesh, drawn, title, scalars) in enumerate(prepared):
        plotter.subplot(0, column)
        actor = _add(plotter, mesh, drawn, title, scalars, scalar_range, label, show_edges)
        if scalars is not None:
            bar_mapper = actor.mapper
        plotter.camera_position = camera
    if bar_mapper is not None:
        plotter.subplot(0, n_panels)
        plotter.set_background("white")
        plotter.add_scalar_bar(title=label, mapper=bar_mapper, color="black", vertical=True, fmt="%.3g",
                               position_x=0.12, position_y=0.1, width=0.5, height=0.75)
    return plotter


def before_after(path: str | os.PathLike, mesh, deformed, deformer=None, pose=None, title: str | None = None,
                 window_size=WINDOW, direction=(1.0, 0.7, 1.6), view_up=(0.0, 1.0, 0.0), *,
                 net: bool = True, moved_only: bool = False, color_by: str | None = None) -> Path:
    """Side-by-side PNG: the rest model with the rest net, and the deformed model with the posed net.

    Parameters
    ----------
    path : str or PathLike
        PNG file to write (folders are created).
    mesh : Mesh, (vertices, faces), pyvista mesh or object with vertices and faces
        The rest model.
    deformed : (n, 3) float or a mesh
        Deformed vertices (or the deformed mesh, as ``deformer(mesh, pose)`` returns it).
    deformer : Deformer or sequence of Deformer, optional
        Whose control net (or curve) to draw; a deformer driven by parameters
        draws none.  A sequence is a stack (`lattices.rig.apply`): the net
        of every deformer in it is drawn (see `net_of`).
    pose : optional
        The pose that produced ``deformed``; for a stack, one per deformer.
    direction, view_up : (3,) float
        As in `panels`.
    net, moved_only : bool
        As in `panels`: hide the nets, or draw only the moved controls.
    color_by : {None, "displacement"}
        ``"displacement"`` colours the deformed model by ``|deformed - rest|``
        per vertex, with a scale bar.

    Examples
    --------
    >>> import lattices, tempfile, os
    >>> mesh = lattices.data.load("bunny_coarse")
    >>> twist = lattices.Twist("y", rate=4.0)
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = before_after(os.path.join(folder, "twist.png"), mesh, twist(mesh), twist,
    ...                         color_by="displacement", window_size=(320, 160))
    ...     path.stat().st_size > 0
    True
    """
    if color_by not in (None, "displacement"):
        raise InputError(f"`color_by` must be None or 'displacement', got {color_by!r}")
    mesh = Mesh.coerce(mesh)
    if isinstance(deformed, np.ndarray) or isinstance(deformed, (list, tuple)) and np.ndim(deformed) == 2:
        deformed = mesh.with_vertices(deformed)
    else:
        deformed = Mesh.coerce(deformed)
    if deformed.n_vertices != mesh.n_vertices:
        raise InputError(f"`deformed` must have the {mesh.n_vertices} vertices of `mesh`, got {deformed.n_vertices}")
    scalars = None
    if color_by == "displacement":
        scalars = np.linalg.norm(deformed.vertices - mesh.vertices, axis=1)
    before = after = deformer
    stack = _stack_of(deformer, pose)
    if stack is not None:
        # Nets, not deformers, go to the panels: each panel draws every deformer of the stack.
        if moved_only:
            moved = [net_of(d, p, moved_only=True) for d, p in zip(*stack)]
            after, before = _merged(moved), _merged([_rest_of(d, m) for d, m in zip(stack[0], moved)])
        else:
            after, before = net_of(*stack), net_of(stack[0])
    elif moved_only and deformer is not None:
        after = net_of(deformer, pose, moved_only=True)
        before = _rest_of(deformer, after)
    return panels(path, [(mesh, before, None, "rest"), (deformed, after, pose, title or "deformed", scalars)],
                  window_size, direction, view_up, net=net, moved_only=moved_only)


# -- interactive editing ----------------------------------------------------------
def handles_of(deformer, pose):
    """The draggable points of a pose and how to put moved ones back.

    Returns ``(points, put)``: ``points`` ``(m, 3)`` are the control points
    (lattice nodes, wrap vertices, axis or wire curve points; a
    `WireDeformer`'s wires one after the other) and ``put(points)`` returns a
    new pose with them.  Raises `InputError` for deformers whose pose has no
    points (analytic deformers).
    """
    from .geometry.curves import Curve

    rest = deformer.rest
    if isinstance(rest, np.ndarray) and rest.ndim == 2:
        pose = np.array(deformer.check_pose(pose) if not isinstance(pose, np.ndarray) or pose.shape != rest.shape
                        else pose, dtype=np.float64)
        return pose.copy(), lambda points: np.array(points, dtype=np.float64)
    wires = getattr(deformer, "wires", None)
    if isinstance(rest, dict) and "curve" in rest:
        wires, pose = None, [pose]
    elif wires is None:
        raise InputError(f"{type(deformer).__name__} has no control points to drag (its pose is parameters)")
    parts = []
    for wire_pose in pose:
        curve = wire_pose["curve"] if isinstance(wire_pose, dict) else wire_pose
        parts.append((np.array(curve.control_points if isinstance(curve, Curve) else curve, dtype=np.float64),
                      wire_pose["strength"] if isinstance(wire_pose, dict) and "strength" in wire_pose else 1.0))
    sizes = np.cumsum([0] + [len(p) for p, _ in parts])

    def put(points):
        posed = [{"curve": np.array(points[a:b]), "strength": strength}
                 for (a, b), (_, strength) in zip(zip(sizes[:-1], sizes[1:]), parts)]
        return posed[0] if wires is None else posed

    return np.vstack([p for p, _ in parts]), put


def editable(deformers) -> list[int]:
    """Which deformers of a stack `Editor` can drag: the indices of those whose pose holds points.

    Lattices, wraps, axial deformers and wires are editable; analytic
    deformers (`Twist`, `Affine` ...), whose pose is parameters, are not and
    are kept as they are.

    Examples
    --------
    >>> import lattices
    >>> lattice = lattices.Parallelepiped([0, 0, 0], [[1, 0, 0], [0, 1, 0], [0, 0, 1]], shape=2)
    >>> editable([lattices.Twist(rate=1.0), lattice, lattices.Bend(rate=0.5)])
    [1]
    """
    found = []
    for index, deformer in enumerate(deformers):
        try:
            handles_of(deformer, deformer.rest)
        except InputError:
            continue
        found.append(index)
    return found


class Editor:
    """A pyvista window in which the control points of ``deformer`` are dragged and ``mesh`` follows.

    Built by `edit`.  Each control point is a sphere widget; releasing one
    calls `drag`, which moves that control, deforms the bound mesh (with the
    same binding, so the model is exactly ``deformer.deform(binding,
    pose)``) and redraws.  ``u`` undoes the last drag; closing the window
    (`close`) saves the rig to ``rig_path``.

    ``deformer`` may be a stack (a list, as `lattices.rig.load` returns it,
    with ``pose`` one pose per deformer): the controls of every `editable`
    deformer are dragged together and the window shows the whole stack
    applied in order (`lattices.rig.apply`), the others keep their poses.  A
    drag rebinds only the deformers after the edited one, whose input moved.

    Attributes
    ----------
    pose
        The current pose (for a stack, the list `poses`).
    poses : list
        The current pose of every deformer of the stack (one for a single deformer).
    editable : list of int
        The stack positions whose controls are handles (see `editable`).
    points : (n, 3) float
        The model's current vertices.
    history : list
        ``(index, previous position)`` of each drag, for `undo`.
    """

    def __init__(self, deformer, mesh, pose=None, rig_path=None, off_screen: bool = False,
                 window_size=(1000, 800)):
        from .core import Deformer

        stack = _stack_of(deformer, pose)
        self._single = stack is None
        deformers, poses = ([deformer], [pose]) if stack is None else stack
        if not deformers:
            raise InputError("`deformer` must be a Deformer or a non-empty stack of them, got an empty sequence")
        for index, item in enumerate(deformers):
            if not isinstance(item, Deformer):
                where = "" if self._single else f"[{index}]"
                raise InputError(f"`deformer{where}` must be a Deformer, got {type(item).__name__}")
        self.deformers = deformers
        self.editable = editable(deformers)
        if not self.editable:
            names = ", ".join(type(d).__name__ for d in deformers)
            raise InputError(f"{names} has no control points to drag (its pose is parameters)" if self._single else
                             f"no deformer of the stack has control points to drag (all are driven by parameters: "
                             f"{names})")
        self.mesh = Mesh.coerce(mesh)
        poses = [d.pose if p is None else p for d, p in zip(deformers, poses)]
        # Handles of every editable deformer, one after the other: (stack index, first row, end row, put).
        self._parts, handles = [], []
        for index in self.editable:
            points, put = handles_of(deformers[index], poses[index])
            start = sum(len(h) for h in handles)
            self._parts.append((index, start, start + len(points), put))
            handles.append(points)
            poses[index] = put(points)
        self.handles = np.vstack(handles)
        self.poses = poses
        self.bindings = [None] * len(deformers)
        self._inputs = [self.mesh.vertices] + [None] * len(deformers)
        self.points = self._run(0)
        self.history: list = []
        self.rig_path = None if rig_path is None else Path(rig_path)
        pv = _pyvista()
        self.plotter = pv.Plotter(off_screen=off_screen, window_size=window_size)
        self.surface = self.mesh.with_vertices(self.points).to_pyvista(data=False)
        self.plotter.add_mesh(self.surface, color=MODEL_COLOR, smooth_shading=True, specular=0.2)
        size = float(np.ptp(np.vstack([self.mesh.vertices, self.handles]), axis=0).max())
        self.widgets = self.plotter.add_sphere_widget(self._on_widget, center=self.handles, radius=0.015 * size,
                                                      color=NET_COLOR, selected_color=CURVE_COLOR,
                                                      test_callback=False)
        if not isinstance(self.widgets, list):
            self.widgets = [self.widgets]
        self.plotter.add_key_event("u", self.undo)
        self.plotter.add_text("drag the control points; u: undo; close the window to save", font_size=10,
                              color="black")
        self.plotter.set_background("white")

    @property
    def deformer(self):
        """The deformer edited (for a stack, the list `deformers`)."""
        return self.deformers[0] if self._single else self.deformers

    @property
    def pose(self):
        return self.poses[0] if self._single else self.poses

    @property
    def binding(self):
        """The binding of the model to the deformer (for a stack, the list of each stage's binding)."""
        return self.bindings[0] if self._single else self.bindings

    def _run(self, first: int) -> np.ndarray:
        """Apply the stack from position ``first`` on; the stages before it are unchanged.

        Stage ``first`` keeps its binding (its input did not move); every
        later stage binds what the stage before it produced, as
        `lattices.rig.apply` does.
        """
        for stage in range(first, len(self.deformers)):
            deformer, points = self.deformers[stage], self._inputs[stage]
            if stage > first or self.bindings[stage] is None:
                self.bindings[stage] = deformer.bind(points)
            self._inputs[stage + 1] = deformer.deform(self.bindings[stage], self.poses[stage])
        return self._inputs[-1]

    def _on_widget(self, center, index=0):
        self.drag(int(index), center)

    def drag(self, index: int, position) -> np.ndarray:
        """Move control point ``index`` to ``position`` and redraw; returns the model's vertices."""
        if isinstance(index, bool) or not 0 <= index < len(self.handles):
            raise InputError(f"`index` must lie in [0, {len(self.handles)}), got {index!r}")
        position = np.asarray(position, dtype=np.float64).reshape(3)
        if not np.isfinite(position).all():
            raise InputError(f"`position` must be finite, got {position.tolist()}")
        self.history.append((index, self.handles[index].copy()))
        return self._set(index, position)

    def _set(self, index, position):
        self.handles[index] = position
        stage, start, end, put = next(part for part in self._parts if part[1] <= index < part[2])
        self.poses[stage] = put(self.handles[start:end])
        self.points = self._run(stage)
        self.surface.points = self.points
        self.widgets[index].SetCenter(*position)
        self.plotter.render()
        return self.points

    def undo(self) -> bool:
        """Undo the last drag; False when there is nothing to undo."""
        if not self.history:
            return False
        index, position = self.history.pop()
        self._set(index, position)
        return True

    def save(self, path=None) -> Path:
        """Write the deformer (or the whole stack) at the current pose as a rig file (default: ``rig_path``)."""
        from . import rig

        path = self.rig_path if path is None else Path(path)
        if path is None:
            raise InputError("`path` is needed: the editor was opened without a rig path")
        return rig.save(path, self.deformers, self.poses)

    def show(self):
        """Open the window (blocks until it is closed)."""
        self.plotter.show()

    def close(self):
        """Save the rig (when there is a ``rig_path``) and close the window."""
        if self.rig_path is not None:
            self.save()
        self.plotter.close()


def edit(deformer, mesh, pose=None, rig_path=None, off_screen: bool = False) -> Editor:
    """Open an `Editor` on ``deformer`` and ``mesh``: drag its control points, the model follows.

    Call ``show()`` to interact (it blocks until the window closes) and
    ``close()`` to save the rig to ``rig_path``.  With ``off_screen=True``
    nothing is shown and the editor is driven by `Editor.drag` (or the
    widgets' callbacks), which is how it is tested.

    Parameters
    ----------
    deformer : Deformer or sequence of Deformer
        One whose pose holds points: a lattice, wrap, axial deformer, wire or
        wires; or a stack (as `lattices.rig.load` returns it), of which the
        `editable` deformers are dragged and the others kept.
    mesh : Mesh, (vertices, faces) or pyvista surface
    pose : optional
        Starting pose (default: the deformer's ``pose``); for a stack, one
        per deformer.
    rig_path : str or PathLike, optional
        Where `Editor.close` saves the rig (the whole stack).
    off_screen : bool

    Returns
    -------
    Editor
    """
    return Editor(deformer, mesh, pose, rig_path, off_screen)
