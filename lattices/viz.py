"""Off-screen pictures with pyvista.

Everything here renders without a display (pyvista falls back to OSMesa or
EGL on a headless machine) and writes PNG files.

* `lattice_lines` -- a deformer's control net as a pyvista line set;
* `render` -- one view of some meshes and control nets;
* `before_after` -- the rest and the deformed model side by side, each with its
  control net.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .geometry.mesh import Mesh

__all__ = ["lattice_lines", "render", "before_after"]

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


def _camera(points, direction=(1.0, 0.7, 1.6), view_up=(0.0, 1.0, 0.0)):
    """A camera looking at all of ``points`` from ``direction``, with ``view_up`` up."""
    low, high = points.min(axis=0), points.max(axis=0)
    center = (low + high) / 2
    radius = np.linalg.norm(high - low) / 2
    direction = np.asarray(direction, dtype=np.float64)
    direction /= np.linalg.norm(direction)
    return [tuple(center + direction * radius * 3.2), tuple(center), tuple(view_up)]


def _drawn_points(mesh, deformer, pose):
    points = [Mesh.coerce(mesh).vertices]
    if deformer is not None:
        net = np.asarray(deformer.rest if pose is None else pose, dtype=np.float64)
        points.append(net if net.shape[1] == 3 else np.hstack([net, np.zeros((len(net), 1))]))
    return np.vstack(points)


def _add(plotter, mesh, deformer=None, pose=None, title=None):
    plotter.add_mesh(Mesh.coerce(mesh).to_pyvista(), color=MODEL_COLOR, smooth_shading=True,
                     specular=0.2)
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
    pv = _pyvista()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plotter = pv.Plotter(off_screen=True, window_size=window_size)
    plotter.set_background("white")
    _add(plotter, mesh, deformer, pose, title)
    plotter.camera_position = _camera(_drawn_points(mesh, deformer, pose), direction, view_up)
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
        Camera direction (from the model towards the eye) and up vector; both
        views share one camera that frames everything drawn.
    """
    pv = _pyvista()
    mesh = Mesh.coerce(mesh)
    deformed = deformed if isinstance(deformed, Mesh) else mesh.with_vertices(deformed)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plotter = pv.Plotter(off_screen=True, window_size=window_size, shape=(1, 2))
    plotter.set_background("white")
    camera = _camera(np.vstack([_drawn_points(mesh, deformer, None), _drawn_points(deformed, deformer, pose)]),
                     direction, view_up)
    plotter.subplot(0, 0)
    _add(plotter, mesh, deformer, None, "rest")
    plotter.camera_position = camera
    plotter.subplot(0, 1)
    _add(plotter, deformed, deformer, pose, title or "deformed")
    plotter.camera_position = camera
    plotter.screenshot(str(path))
    plotter.close()
    return path
