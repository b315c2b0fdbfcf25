"""Off-screen pictures with pyvista.

Everything here renders without a display (pyvista falls back to OSMesa or
EGL on a headless machine) and writes PNG files.

* `lattice_lines` -- a deformer's control net as a pyvista line set;
* `render` -- one view of some meshes and control nets;
* `panels` -- several views side by side under one camera;
* `before_after` -- the rest and the deformed model side by side, each with its
  control net.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .geometry.mesh import Mesh

__all__ = ["lattice_lines", "render", "panels", "before_after"]

MODEL_COLOR = "#d9c7a3"
NET_COLOR = "#2f5d8a"
WINDOW = (1600, 800)


def _pyvista():
    import pyvista as pv

    pv.OFF_SCREEN = True
    try:
        from vtkmodules.vtkCommonCore import vtkLogger

        vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    except ImportError:  # pragma: no cover - older VTK
        pass
    return pv


def lattice_lines(deformer, pose=None):
    """The control net of ``deformer`` (at ``pose``, default rest) as ``pyvista.PolyData``.

    Deformers with a ``control_edges`` property ``(E, 2)`` are drawn as lines;
    others as their control points alone.
    """
    pv = _pyvista()
    points = np.asarray(deformer.rest if pose is None else pose, dtype=np.float64)
    if points.shape[1] == 2:
        points = np.hstack([points, np.zeros((len(points), 1))])
    edges = getattr(deformer, "control_edges", None)
    net = pv.PolyData(points)
    if edges is not None and len(edges):
        net.lines = np.hstack([np.full((len(edges), 1), 2), np.asarray(edges)]).ravel()
    return net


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


def _drawn_points(mesh, deformer, pose):
    points = [Mesh.coerce(mesh).vertices]
    if deformer is not None:
        net = np.asarray(deformer.rest if pose is None else pose, dtype=np.float64)
        points.append(net if net.shape[1] == 3 else np.hstack([net, np.zeros((len(net), 1))]))
    return np.vstack(points)


def _add(plotter, mesh, deformer=None, pose=None, title=None, show_edges=False):
    plotter.add_mesh(Mesh.coerce(mesh).to_pyvista(), color=MODEL_COLOR, smooth_shading=not show_edges,
                     specular=0.2, show_edges=show_edges, edge_color="#555555", line_width=1)
    if deformer is not None:
        net = lattice_lines(deformer, pose)
        plotter.add_mesh(net, color=NET_COLOR, line_width=2, render_lines_as_tubes=False)
        plotter.add_mesh(net.extract_points(np.arange(net.n_points), adjacent_cells=False) if net.n_lines else net,
                         color=NET_COLOR, point_size=8, render_points_as_spheres=True, style="points")
    if title:
        plotter.add_text(title, font_size=12, color="black")


def render(path: str | os.PathLike, mesh, deformer=None, pose=None, title: str | None = None,
           window_size=(900, 800), direction=(1.0, 0.7, 1.6), view_up=(0.0, 1.0, 0.0)) -> Path:
    """Render ``mesh`` (and the control net of ``deformer`` at ``pose``) to a PNG.

    The camera looks along ``-direction`` at everything drawn, with
    ``view_up`` pointing up.  Returns the path written.
    """
    return panels(path, [(mesh, deformer, pose, title)], window_size, direction, view_up)


def panels(path: str | os.PathLike, items, window_size=None, direction=(1.0, 0.7, 1.6),
           view_up=(0.0, 1.0, 0.0), show_edges: bool = False) -> Path:
    """Several views side by side in one PNG, all under one camera.

    Parameters
    ----------
    path : str or PathLike
        PNG file to write (folders are created).
    items : sequence of (mesh, deformer, pose, title)
        One panel each; ``deformer`` (or None) is whose control net to draw at
        ``pose`` (None: its rest pose).
    window_size : (int, int), optional
        Default: 800 x 800 pixels per panel.
    direction, view_up : (3,) float
        Camera direction (from the model towards the eye) and up vector; the
        camera frames everything drawn in every panel.
    show_edges : bool
        Draw the triangle edges (flat shading), to show a mesh's resolution.
    """
    pv = _pyvista()
    items = [(Mesh.coerce(mesh), deformer, pose, title) for mesh, deformer, pose, title in items]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    window_size = window_size or (800 * len(items), 800)
    camera = _camera(np.vstack([_drawn_points(m, d, p) for m, d, p, _ in items]), direction, view_up,
                     aspect=window_size[0] / len(items) / window_size[1])
    plotter = pv.Plotter(off_screen=True, window_size=window_size, shape=(1, len(items)))
    plotter.set_background("white")
    for column, (mesh, deformer, pose, title) in enumerate(items):
        plotter.subplot(0, column)
        _add(plotter, mesh, deformer, pose, title, show_edges)
        plotter.camera_position = camera
    plotter.screenshot(str(path))
    plotter.close()
    return path


def before_after(path: str | os.PathLike, mesh, deformed, deformer=None, pose=None, title: str | None = None,
                 window_size=WINDOW, direction=(1.0, 0.7, 1.6), view_up=(0.0, 1.0, 0.0)) -> Path:
    """Side-by-side PNG: the rest model with the rest net, and the deformed model with the posed net.

    Parameters
    ----------
    path : str or PathLike
        PNG file to write (folders are created).
    mesh : Mesh, (vertices, faces) or pyvista mesh
        The rest model.
    deformed : (n, 3) float or Mesh
        Deformed vertices (or the deformed mesh).
    deformer : Deformer, optional
        Whose control net to draw.
    pose : optional
        The pose that produced ``deformed``.
    direction, view_up : (3,) float
        As in `panels`.
    """
    mesh = Mesh.coerce(mesh)
    deformed = deformed if isinstance(deformed, Mesh) else mesh.with_vertices(deformed)
    return panels(path, [(mesh, deformer, None, "rest"), (deformed, deformer, pose, title or "deformed")],
                  window_size, direction, view_up)
