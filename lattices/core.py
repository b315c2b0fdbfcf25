"""The deformer contract: ``Deformer``, ``Binding`` and ``LinearBinding``.

A *deformer* maps points of space to new points, driven by a *pose* (the moved
state of its controls).  Every deformer keeps the same contract::

    b = d.bind(points)          # once per point set: local coordinates, cached
    q = d.deform(b, pose)       # many times: cheap, vectorised
    q = d(points, pose)         # bind + deform

* identity at rest: ``d.deform(d.bind(P), d.rest)`` returns ``P``;
* linear deformers work in displacement form, ``P + W @ (pose - rest)``, with a
  sparse ``W = binding.weights`` of shape ``(n_points, n_controls)``;
* bindings are frozen plain data (read-only arrays) that can be saved and
  loaded, and binding never modifies its inputs;
* ``binding.inside`` says, per point, whether the deformer influences it;
* ``bind`` and calls accept meshes (`as_point_source`): ``d(mesh, pose)``
  returns a mesh of the same type with the same faces;
* sensitivities: ``d.vjp(b, pose, c)`` and ``d.jvp(b, pose, t)`` are the
  products with ``dq/dpose`` (exact ``W^T c`` and ``W t`` for linear
  deformers), ``d.point_vjp`` and ``d.point_jvp`` those with ``dq/dp``
  (`lattices.sensitivities`).

Functions that deform take the deformer, then the points, then the pose
(``deform_chunked(deformer, points, pose)``, ``lattices.dask.deform``), the
order of ``d(points, pose)``.
"""

from __future__ import annotations

import abc
import hashlib
import json
import os
import sys
import zipfile
import zlib
from collections.abc import Iterator, Mapping
from types import MappingProxyType

import numpy as np
import scipy.sparse as sp

from .arrays import read_only
from .declared import Declared, _short
from .errors import InputError, as_array, as_count, as_points
from .geometry.points import PointSource, as_point_source
from .sensitivities import (PoseLayout, difference_jvp, difference_vjp, point_differences, weights_product,
                            weights_transpose)

__all__ = ["Deformer", "LinearDeformer", "Binding", "LinearBinding", "DenseLinearBinding", "PointSource", "RestArray",
           "as_point_source", "chunks", "deform_chunked", "read_only"]

#: Points processed per kernel call; bounds the temporaries of bind and deform.
CHUNK = 1 << 16


def chunks(n: int, size: int = CHUNK, label: str | None = None) -> Iterator[slice]:
    """Slices covering ``range(n)`` in pieces of ``size``.

    With a ``label`` and a terminal on stderr, long loops draw a progress bar;
    otherwise they stay quiet.
    """
    count = max(1, -(-n // size))
    show = label is not None and count > 8 and sys.stderr.isatty()
    for index, start in enumerate(range(0, max(n, 1), size)):
        if show:
            done = (index + 1) * 30 // count
            sys.stderr.write(f"\r{label} [{'#' * done}{'.' * (30 - done)}] {index + 1}/{count}")
            sys.stderr.flush()
        yield slice(start, min(n, start + size))
    if show:
        sys.stderr.write("\n")


def deform_chunked(deformer, points, pose=None, size: int = CHUNK, label: str | None = None,
                   out: np.ndarray | None = None) -> np.ndarray:
    """``deformer(points, pose)`` in bounded memory: bind and deform ``size`` points at a time.

    Only one chunk's binding is alive at a time, so the memory is the output
    plus a few hundred bytes per chunk point, whatever the number of points;
    ``points`` and ``out`` may be memory-mapped arrays (`numpy.memmap`) for
    inputs larger than memory.  Every point's result is the one of the
    in-memory call, bit for bit (bind and deform work point by point).

    Parameters
    ----------
    deformer : Deformer
    points : (n, dim) float array_like
        Never modified.
    pose : optional
        As in ``deform`` (default: the deformer's ``pose``).
    size : int
        Points per chunk.
    label : str, optional
        Draw a progress bar with this label on a terminal (see `chunks`).
    out : (n, dim) float array, optional
        Where to write the result (default: a new array).

    Returns
    -------
    (n, dim) float
        ``out``.

    Examples
    --------
    >>> import numpy as np, lattices
    >>> twist = lattices.Twist(axis="z", rate=1.0)
    >>> points = np.random.default_rng(0).normal(size=(1000, 3))
    >>> bool(np.array_equal(deform_chunked(twist, points, size=64), twist(points)))
    True
    """
    if not isinstance(deformer, Deformer):
        raise InputError(f"`deformer` must be a Deformer, got {type(deformer).__name__}")
    size = as_count(size, "size", 1)
    if not isinstance(points, np.ndarray) or points.ndim != 2:
        points = as_points(points, "points", dim=deformer.dim)
    n, dim = points.shape
    if dim != deformer.dim or n == 0:
        raise InputError(f"`points` must have shape (n, {deformer.dim}) with n >= 1, got shape {points.shape}")
    pose = deformer.check_pose(deformer.pose if pose is None else pose)
    if out is None:
        out = np.empty((n, dim))
    elif not isinstance(out, np.ndarray) or out.shape != (n, dim) or out.dtype != np.float64:
        raise InputError(f"`out` must be a float64 array of shape {(n, dim)}")
    for rows in chunks(n, int(size), label):
        out[rows] = deformer._deform(deformer.bind(points[rows]), pose)
    return out


class RestArray(np.ndarray):
    """A deformer's rest pose: a read-only array whose write errors say what to do.

    Arithmetic on it gives plain arrays, and ``copy()`` a plain writable
    array: the way to make a moved pose.
    """

    def __array_finalize__(self, parent):
        self._owner = getattr(parent, "_owner", "deformer")

    def _refuse(self):
        owner = self._owner
        raise InputError(f"`{owner}.rest` is read-only: a {owner} is immutable and its bindings depend on it. "
                         f"Make a moved pose instead, `pose = lattice.rest.copy()`, edit `pose` and pass it to "
                         f"`deform(binding, pose)` (or build a new {owner} from it)")

    def __setitem__(self, key, value):
        if not self.flags.writeable:
            self._refuse()
        super().__setitem__(key, value)

    def __array_ufunc__(self, ufunc, method, *inputs, out=None, **kwargs):
        if out is not None:
            if any(isinstance(o, RestArray) and not o.flags.writeable for o in out):
                self._refuse()
            kwargs["out"] = tuple(o.view(np.ndarray) if isinstance(o, RestArray) else o for o in out)
        inputs = tuple(x.view(np.ndarray) if isinstance(x, RestArray) else x for x in inputs)
        return getattr(ufunc, method)(*inputs, **kwargs)

    def copy(self, order="C"):
        """A plain, writable copy (a pose to edit)."""
        return np.array(self.view(np.ndarray), order=order, copy=True)

    def __reduce__(self):
        return (np.array, (self.view(np.ndarray),))


def _rest_view(array, owner: str):
    """``array`` as a read-only `RestArray` view naming ``owner`` in its errors."""
    view = np.asarray(array).view(RestArray)
    view.flags.writeable = False
    view._owner = owner
    return view


def _normal_map(deformer, binding, pose):
    """``normals -> deformed normals`` through ``deformer.jacobian`` (cofactor rule), or None without one."""
    jacobian = getattr(deformer, "jacobian", None)
    if jacobian is None or binding.points.shape[1] != 3:
        return None
    from .geometry.normals import cofactor_normals

    def transform(normals):
        if normals.shape != binding.points.shape:
            raise InputError(f"`normals` must have shape {binding.points.shape}, got shape {normals.shape}")
        return cofactor_normals(jacobian(binding, pose), normals)
    return transform


def _check_npz(path: str) -> None:
    """Refuse an ``.npz`` whose arrays declare more data than the file holds, or hold Python objects."""
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise InputError(f"`path` {path!r} is not an .npz archive: {exc}") from None
    with archive:
        for info in archive.infolist():
            with archive.open(info) as member:
                try:
                    version = np.lib.format.read_magic(member)
                    reader = {(1, 0): np.lib.format.read_array_header_1_0,
                              (2, 0): np.lib.format.read_array_header_2_0}.get(version)
                    if reader is None:
                        raise ValueError(f"unsupported .npy version {version}")
                    shape, _, dtype = reader(member)
                except (ValueError, EOFError, OSError, zipfile.BadZipFile, zlib.error) as exc:
                    raise InputError(f"`path` {path!r}: member {info.filename!r} is not a numpy array: {exc}") from None
            if dtype.hasobject:
                raise InputError(f"`path` {path!r}: member {info.filename!r} holds Python objects, which are refused")
            needed = int(np.prod(shape, dtype=object)) * dtype.itemsize
            if needed > info.file_size:
                raise InputError(f"`path` {path!r}: member {info.filename!r} declares shape {shape} ({needed} bytes) "
                                 f"but holds {info.file_size} bytes (truncated or forged)")


class Binding:
    """What a deformer computed once for a point set: frozen plain data.

    Parameters
    ----------
    kind : str
        Name of the deformer class that made it.
    fingerprint : str
        Digest of the deformer's rest state and parameters; ``deform`` refuses
        a binding made by a different deformer.
    points : (n, d) float
        The bound points (a read-only copy; float32 stays float32, anything
        else becomes float64).
    inside : (n,) bool
        Which points the deformer influences.
    arrays : dict of str to ndarray, optional
        Everything ``deform`` needs (local coordinates, indices, basis values),
        stored read-only and reachable as attributes (``binding.params``).
    meta : dict, optional
        JSON-serialisable scalars describing the binding.
    """

    _classes: dict[str, type] = {}

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        Binding._classes[cls.__name__] = cls

    def __init__(self, kind: str, fingerprint: str, points: np.ndarray, inside: np.ndarray,
                 arrays: Mapping[str, np.ndarray] | None = None, meta: Mapping | None = None):
        points = read_only(points, copy=False, dtype=np.float32 if np.asarray(points).dtype == np.float32 else np.float64)
        inside = read_only(inside, copy=False, dtype=bool)
        if inside.shape != (points.shape[0],):
            raise InputError(f"`inside` must have shape ({points.shape[0]},), got {inside.shape}")
        object.__setattr__(self, "kind", str(kind))
        object.__setattr__(self, "fingerprint", str(fingerprint))
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "inside", inside)
        object.__setattr__(self, "arrays", MappingProxyType({k: read_only(v, copy=False) for k, v in (arrays or {}).items()}))
        object.__setattr__(self, "meta", MappingProxyType(dict(meta or {})))

    def __setattr__(self, name, value):
        raise AttributeError(f"{type(self).__name__} is frozen; bind again instead of setting `{name}`")

    @property
    def cache(self) -> dict:
        """Values a deformer derives from this binding on first use (evaluation plans): part of no saved state."""
        return self.__dict__.setdefault("_cache", {})

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(f"{type(self).__name__} has no attribute or array `{name}`")

    @property
    def n_points(self) -> int:
        """Number of bound points."""
        return self.points.shape[0]

    @property
    def nbytes(self) -> int:
        """Memory held by the binding's arrays, in bytes."""
        return self.points.nbytes + self.inside.nbytes + sum(a.nbytes for a in self.arrays.values())

    def __repr__(self) -> str:
        meta = ", ".join(f"{k}={_short(v)}" for k, v in self.meta.items())
        return (f"{type(self).__name__}(kind={self.kind!r}, n_points={self.n_points}, "
                f"inside={int(self.inside.sum())}{', ' + meta if meta else ''}, arrays={sorted(self.arrays)}, "
                f"fingerprint={self.fingerprint!r})")

    # -- persistence -------------------------------------------------------
    def _state(self) -> dict[str, np.ndarray]:
        return {"points": self.points, "inside": self.inside,
                **{f"array:{k}": v for k, v in self.arrays.items()}}

    def save(self, path: str | os.PathLike) -> None:
        """Write the binding to the file ``path``, exactly that name (compressed ``.npz`` content).

        `Binding.load` with the same ``path`` reads it back.
        """
        header = {"class": type(self).__name__, "kind": self.kind,
                  "fingerprint": self.fingerprint, "meta": dict(self.meta)}
        folder = os.path.dirname(os.path.abspath(os.fspath(path)))
        if not os.path.isdir(folder):
            raise InputError(f"`path` is in a folder that does not exist: {folder!r}")
        with open(path, "wb") as file:       # a file object: numpy appends no ".npz"
            np.savez_compressed(file, header=np.array(json.dumps(header)), **self._state())

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Binding":
        """Read a binding written by `Binding.save` to the same ``path``.

        The file is checked before anything large is read: a truncated or
        foreign file, arrays declaring more data than the file holds, object
        dtypes (no pickle), a malformed header or arrays of the wrong shape or
        dtype raise `InputError` naming what was wrong.
        """
        if not os.path.isfile(path):
            raise InputError(f"`path` does not name a file: {os.fspath(path)!r}")
        name = os.fspath(path)
        try:
            _check_npz(name)
            with np.load(name, allow_pickle=False) as data:
                header = json.loads(str(data["header"]))
                if not isinstance(header, dict) or not {"class", "kind", "fingerprint", "meta"} <= set(header) \
                        or not isinstance(header["meta"], dict):
                    raise InputError(f"`path` {name!r}: the binding header lacks class, kind, fingerprint or meta")
                for key in ("points", "inside"):
                    if key not in data.files:
                        raise InputError(f"`path` {name!r} holds no `{key}` array: not a binding file")
                points, inside = data["points"], data["inside"]
                if points.dtype not in (np.float64, np.float32) or points.ndim != 2 or not np.isfinite(points).all():
                    raise InputError(f"`points` in {name!r} must be finite float64 or float32 (n, d), got {points.dtype} "
                                     f"shape {points.shape}")
                if inside.dtype != bool or inside.shape != (points.shape[0],):
                    raise InputError(f"`inside` in {name!r} must be bool ({points.shape[0]},), got {inside.dtype} "
                                     f"shape {inside.shape}")
                arrays = {k[6:]: data[k] for k in data.files if k.startswith("array:")}
                extra = {k: data[k] for k in data.files if k.startswith("extra:")}
                target = Binding._classes.get(header["class"], Binding)
                return target._from_state(header, points, inside, arrays, extra)
        except InputError:
            raise
        except (OSError, EOFError, ValueError, KeyError, TypeError, IndexError, zipfile.BadZipFile,
                json.JSONDecodeError, zlib.error) as exc:
            raise InputError(f"`path` {name!r} is not a readable binding file: {type(exc).__name__}: {exc}") from None

    @classmethod
    def _from_state(cls, header, points, inside, arrays, extra):
        return cls(header["kind"], header["fingerprint"], points, inside, arrays, header["meta"])


class LinearBinding(Binding):
    """A binding of a linear deformer: ``deform = P + W @ (pose - rest)``.

    ``weights`` is a scipy CSR matrix ``(n_points, n_controls)``.  Either it is
    given, or a subclass assembles it on first request from its own compact
    arrays (tensor lattices keep per-point parameters grouped by cell, and
    evaluate their basis on each re-pose).
    """

    def __init__(self, kind, fingerprint, points, inside, n_controls: int, weights=None,
                 arrays=None, meta=None):
        super().__init__(kind, fingerprint, points, inside, arrays, {**dict(meta or {}), "n_controls": int(n_controls)})
        if weights is not None:
            weights = sp.csr_matrix(weights, dtype=np.float64)
            if weights.shape != (self.n_points, n_controls):
                raise InputError(f"`weights` must have shape {(self.n_points, n_controls)}, got {weights.shape}")
            for part in (weights.data, weights.indices, weights.indptr):
                part.flags.writeable = False
        object.__setattr__(self, "_weights", weights)

    @property
    def n_controls(self) -> int:
        """Number of control points (columns of ``weights``)."""
        return int(self.meta["n_controls"])

    @property
    def weights(self) -> sp.csr_matrix:
        """Sparse weight matrix ``W``, ``(n_points, n_controls)``, built on request."""
        if self._weights is not None:
            return self._weights
        weights = self.cache.get("weights")
        if weights is None:               # assembled once, on first request, into the binding's cache slot
            weights = sp.csr_matrix(self._assemble_weights(), dtype=np.float64)
            for part in (weights.data, weights.indices, weights.indptr):
                part.flags.writeable = False
            self.cache["weights"] = weights
        return weights

    def _assemble_weights(self) -> sp.csr_matrix:
        raise NotImplementedError(f"{type(self).__name__} has no weight matrix")

    def _state(self):
        state = super()._state()
        if self._weights is not None and type(self)._assemble_weights is LinearBinding._assemble_weights:
            state.update({"extra:data": self._weights.data, "extra:indices": self._weights.indices,
                          "extra:indptr": self._weights.indptr})
        return state

    @classmethod
    def _from_state(cls, header, points, inside, arrays, extra):
        meta = dict(header["meta"])
        n_controls = meta.pop("n_controls")
        weights = None
        if "extra:data" in extra:
            weights = sp.csr_matrix((extra["extra:data"], extra["extra:indices"], extra["extra:indptr"]),
                                    shape=(points.shape[0], n_controls))
        return cls(header["kind"], header["fingerprint"], points, inside, n_controls, weights, arrays, meta)


class DenseLinearBinding(LinearBinding):
    """A linear binding whose weights are dense: every control moves every point.

    Scattered-data and cage coordinates (inverse distance, mean value) give a
    weight to every control at every point.  The binding keeps them as one
    dense array ``dense_weights`` of shape ``(n_controls, n_points)`` (a row
    per control, so that `displacement` reads only the rows of the controls
    that moved); ``weights`` is the same matrix as CSR, built on request.
    """

    def _assemble_weights(self) -> sp.csr_matrix:
        return sp.csr_matrix(self.arrays["dense_weights"].T)

    def displacement(self, delta: np.ndarray) -> np.ndarray:
        """``W @ delta`` for a ``(n_controls, dim)`` control displacement, skipping unmoved controls."""
        moved = np.flatnonzero(np.any(delta != 0, axis=1))
        if moved.size == 0:
            return np.zeros_like(self.points)
        dense = self.arrays["dense_weights"]
        if moved.size == dense.shape[0]:
            return (delta.T @ dense).T
        return (delta[moved].T @ dense[moved]).T


class Deformer(Declared, abc.ABC):
    """Base of every deformer: ``bind`` once, ``deform`` many times.

    The subclass protocol.  A deformer declares its constructor parameters
    once (``parameters``, see `lattices.declared`; checking, immutability,
    the fingerprint, ``repr``, equality and the rig round trip follow from
    it) and implements:

    * ``rest`` (property): the rest pose; ``deform(bind(P), rest)`` is ``P``;
    * ``_bind(points)``: a `Binding` of validated ``(n, dim)`` points (made
      by ``self._binding`` or ``self._linear_binding``);
    * ``_deform(binding, pose)``: the deformed points for a validated pose;
    * ``check_pose(pose)`` where poses are not arrays shaped like ``rest``:
      the validated pose, idempotent (``check_pose(check_pose(p))`` equals
      ``check_pose(p)``).

    and may offer, each found by name by the analysis, pictures and rigs:

    * ``jacobian(binding, pose=None)``: the ``(n, dim, dim)`` spatial
      Jacobian ``dF/dx`` at the bound points (one signature everywhere;
      `lattices.analysis.jacobian` falls back to central differences);
    * ``_vjp(binding, pose, cotangent)`` and ``_jvp(binding, pose,
      tangent)``: the exact products with the pose Jacobian on validated
      arguments (see `vjp`, `jvp`).  The defaults here are central
      differences of ``_deform`` (`lattices.sensitivities`, which states the
      step); `LinearDeformer` replaces them by ``W^T c`` and ``W t`` and
      `lattices.Blend` and `lattices.Compose` chain their members', and
      `lattices.Affine` (linear in its pose) has its exact products.  Every
      other deformer of the library uses the differences today: `Twist`,
      `Bend`, `Taper`, `AxialDeformer`, `Wire`, `WireDeformer`, `Wrap` and
      `LinearBlendSkinning`;
    * ``_point_vjp`` and ``_point_jvp`` (same arguments): the products with
      the spatial Jacobian; the defaults contract `lattices.analysis.jacobian`
      (the deformer's ``jacobian`` where it has one, central differences
      otherwise);
    * for linear deformers (`LinearDeformer`): ``binding.weights``, and a
      control grid through ``_grid_index`` (then ``grid(pose)``,
      ``index(*position)`` and grid-shaped poses follow);
    * ``control_edges``: ``(E, 2)`` pairs of control rows, the control net
      `lattices.viz` draws; or ``picture_net(pose)`` for controls that are
      not rows of the pose (curves, bones);
    * a classmethod ``around(points, controls=None, padding=0.05,
      **constructor_options)`` where the deformer can be fitted to a point
      set, taking the same point sources as ``bind``.

    ``pose`` is the pose used when none is given: the rest pose for
    deformers whose controls are moved, the construction's parameters for
    the analytic maps (whose rest is the identity's parameters).

    Everything else is inherited:

    * ``bind`` and ``__call__`` take arrays, `lattices.Mesh`, pyvista datasets
      and objects with ``vertices``/``points`` (`as_point_source`), and a call
      returns the input's type with the deformed points;
    * an array ``rest`` is handed out read-only (`RestArray`), its write
      errors saying how to make a moved pose.
    """

    #: Spatial dimension of the points this deformer accepts (2 or 3).
    dim: int = 3
    #: Whether float32 points stay float32 (binding and results; see `bind`).
    #: Deformers without it convert every input to float64 and return float64.
    float32: bool = False

    def __init_subclass__(cls, **kwargs):
        # Every array rest pose is handed out read-only, as a RestArray whose
        # write errors tell how to make a moved pose.
        super().__init_subclass__(**kwargs)
        rest = cls.__dict__.get("rest")
        if isinstance(rest, property) and not getattr(rest.fget, "_rest_view", False):
            getter = rest.fget

            def fget(self, getter=getter):
                value = getter(self)
                return _rest_view(value, type(self).__name__) if isinstance(value, np.ndarray) else value

            fget.__doc__, fget._rest_view = getter.__doc__, True
            cls.rest = property(fget, doc=rest.__doc__)

    @property
    @abc.abstractmethod
    def rest(self):
        """The rest pose: ``deform(bind(P), rest)`` returns ``P``."""

    @property
    def pose(self):
        """The pose used when none is given (the rest pose unless the deformer stores one)."""
        return self.rest

    def bind(self, points, **options) -> Binding:
        """Bind points once; the result is cached local coordinates.

        Parameters
        ----------
        points : (n, dim) float, Mesh, pyvista dataset, or object with ``vertices``/``points``
            Points to bind (a mesh's vertices); never modified.  Deformers
            with ``float32 = True`` keep float32 points in float32 (the
            binding and the deformed points; half the memory and traffic),
            the others compute in float64 and return float64.
        **options
            Passed to the deformer's ``_bind`` (for example ``method=`` of `Extended`).

        Returns
        -------
        Binding
        """
        return self._bind(as_point_source(points, "points", dim=self.dim, float32=self.float32).points, **options)

    def deform(self, binding: Binding, pose=None) -> np.ndarray:
        """Deformed positions of the bound points under ``pose``.

        Parameters
        ----------
        binding : Binding
            From ``self.bind``.
        pose : optional
            The moved controls (shape of ``rest``); ``None`` uses ``self.pose``.

        Returns
        -------
        (n, dim) float
            A new array.
        """
        self._check_binding(binding)
        return self._deform(binding, self.check_pose(self.pose if pose is None else pose))

    def _check_binding(self, binding) -> None:
        """Refuse anything but a binding made by this deformer (the checks of `deform`)."""
        if not isinstance(binding, Binding):
            raise InputError(f"`binding` must be a Binding from {type(self).__name__}.bind, got {type(binding).__name__}")
        if binding.kind != type(self).__name__:
            raise InputError(f"`binding` was made by a different deformer ({binding.kind}, not "
                             f"{type(self).__name__}); bind the points with this one")
        if binding.fingerprint != self.fingerprint:
            raise InputError(f"`binding` was made by another {binding.kind} whose rest state or parameters differ "
                             f"(fingerprint {binding.fingerprint}, this one {self.fingerprint}); bind the points "
                             "with this one")

    # -- sensitivities -------------------------------------------------------
    def _checked(self, binding, pose, field, name):
        """The validated ``(pose, field)`` of a product: ``field`` is an ``(n, dim)`` finite float array."""
        self._check_binding(binding)
        pose = self.check_pose(self.pose if pose is None else pose)
        if field is None:
            return pose, None
        return pose, as_array(field, name, shape=(binding.n_points, self.dim))

    def vjp(self, binding: Binding, pose, cotangent):
        """The pose gradient ``(dq/dpose)^T c`` of ``<c, deform(binding, pose)>``.

        Parameters
        ----------
        binding : Binding
            From ``self.bind``.
        pose
            As in ``deform`` (``None``: ``self.pose``).
        cotangent : (n, dim) float
            ``c``, one row per bound point (a loss gradient with respect to
            the deformed points).

        Returns
        -------
        pose-shaped
            In the structure of ``check_pose(pose)``: an array for array
            poses, a dict of arrays and floats for dict poses, a tuple for
            tuple poses; ``None`` where the pose holds something that is
            not a float (a callable profile); see `lattices.sensitivities`.
            Exact for linear deformers (``W^T c``); central differences for
            the deformers listed in the class notes.

        Examples
        --------
        >>> import numpy as np, lattices
        >>> lat = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=2)
        >>> b = lat.bind([[0.5, 0.5, 0.5]])
        >>> lat.vjp(b, lat.rest, [[1.0, 0.0, 0.0]])[:, 0].tolist()      # each corner's weight
        [0.125, 0.125, 0.125, 0.125, 0.125, 0.125, 0.125, 0.125]
        """
        pose, cotangent = self._checked(binding, pose, cotangent, "cotangent")
        return self._vjp(binding, pose, cotangent)

    def jvp(self, binding: Binding, pose, tangent) -> np.ndarray:
        """The change ``(dq/dpose) t`` of the deformed points for a pose tangent ``t``.

        Parameters
        ----------
        binding : Binding
            From ``self.bind``.
        pose
            As in ``deform`` (``None``: ``self.pose``).
        tangent : pose-shaped
            In the structure of ``check_pose(pose)`` (see `vjp`); ``None``
            at places that are not differentiable, and dict keys may be
            left out (zero).

        Returns
        -------
        (n, dim) float
            Exact for linear deformers (``W t``); central differences for
            the deformers listed in the class notes.
        """
        pose, _ = self._checked(binding, pose, None, "tangent")
        layout = PoseLayout(pose)
        tangent = layout.unflatten(layout.check_tangent(tangent), keep=False)
        return self._jvp(binding, pose, tangent)

    def point_vjp(self, binding: Binding, pose, cotangent) -> np.ndarray:
        """``(dq/dp)^T c`` per point: the gradient of ``<c, deform(binding, pose)>`` with respect to the bound points.

        Uses the spatial Jacobian ``J = dq/dp`` of `lattices.analysis.jacobian`
        (the deformer's ``jacobian`` where it has one, central differences of
        bind-and-deform otherwise); row ``p`` of the result is ``J_p^T c_p``.
        The rest of the chain through the points (a mesh's vertices, a
        sampler) is the caller's.

        Returns
        -------
        (n, dim) float
        """
        pose, cotangent = self._checked(binding, pose, cotangent, "cotangent")
        return self._point_vjp(binding, pose, cotangent)

    def point_jvp(self, binding: Binding, pose, tangent) -> np.ndarray:
        """``(dq/dp) t`` per point: the change of the deformed points when the bound points move by ``t`` (n, dim)."""
        pose, tangent = self._checked(binding, pose, tangent, "tangent")
        return self._point_jvp(binding, pose, tangent)

    def _vjp(self, binding, pose, cotangent):
        return difference_vjp(self, binding, pose, cotangent)

    def _jvp(self, binding, pose, tangent):
        return difference_jvp(self, binding, pose, tangent)

    def _point_jacobian(self, binding, pose) -> np.ndarray:
        """``dq/dp`` at the bound points: the class's ``jacobian`` where it has one, central differences otherwise."""
        hook = getattr(self, "jacobian", None)
        if callable(hook):
            return np.asarray(hook(binding, pose), dtype=np.float64)
        return point_differences(self, binding.points, pose)

    def _point_vjp(self, binding, pose, cotangent):
        return np.einsum("pij,pi->pj", self._point_jacobian(binding, pose), cotangent)

    def _point_jvp(self, binding, pose, tangent):
        return np.einsum("pij,pj->pi", self._point_jacobian(binding, pose), tangent)

    def __call__(self, points, pose=None, **options):
        """``deform(bind(points), pose)``, returning what was given.

        ``points`` may be an array (an array comes back), a `Mesh`, a pyvista
        dataset or an object with ``vertices``/``points``: the result is then
        of the same type, with the same faces, cells and point data and the
        deformed points; point normals the input carries are transformed by
        the deformer's ``jacobian`` where it has one (``n' ~ cof(J) n``) and
        recomputed from the deformed surface otherwise.  ``options`` go to
        `bind`.

        Examples
        --------
        >>> import lattices
        >>> tri = lattices.Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
        >>> moved = lattices.Affine(offset=[0, 0, 1])(tri)
        >>> type(moved).__name__, moved.vertices[:, 2].tolist()
        ('Mesh', [1.0, 1.0, 1.0])
        """
        source = as_point_source(points, "points", dim=self.dim, float32=self.float32)
        binding = self.bind(source.points, **options)
        moved = self.deform(binding, pose)
        if not source.has_normals:
            return source.with_points(moved)
        return source.with_points(moved, _normal_map(self, binding, self.pose if pose is None else pose))

    def check_pose(self, pose):
        """Validate a pose; the default expects an array shaped like ``rest``."""
        rest = np.asarray(self.rest)
        return as_array(pose, "pose", shape=rest.shape)

    @property
    def fingerprint(self) -> str:
        """Digest of the rest state and parameters, stamped on every binding."""
        cached = self.__dict__.get("_fingerprint")
        if cached is None:
            digest = hashlib.sha1(type(self).__name__.encode())
            digest.update(json.dumps(self._identity(), sort_keys=True, default=str).encode())
            rest = self.rest
            if isinstance(rest, np.ndarray):
                digest.update(np.ascontiguousarray(rest).tobytes())
            cached = digest.hexdigest()[:16]
            self.__dict__["_fingerprint"] = cached
        return cached

    def _identity(self) -> dict:
        """What decides what a binding means: the declared parameters (less the pose ones)."""
        return {"parameters": self.identity_digest()} if "_arguments" in self.__dict__ else {}

    def _binding(self, points, inside, arrays=None, meta=None) -> Binding:
        return Binding(type(self).__name__, self.fingerprint, points, inside, arrays, meta)

    @abc.abstractmethod
    def _bind(self, points: np.ndarray) -> Binding:
        ...

    @abc.abstractmethod
    def _deform(self, binding: Binding, pose) -> np.ndarray:
        ...


class LinearDeformer(Deformer):
    """A deformer in displacement form, ``F(P) = P + W(P) @ (pose - rest)``.

    ``rest`` is a ``(n_controls, dim)`` array.  The default ``_deform`` uses
    ``binding.weights``; back-ends may keep faster paths behind it.  The
    pose products are exact and never form a dense Jacobian: ``vjp`` is
    ``W^T c`` and ``jvp`` is ``W t`` (`lattices.sensitivities.weights_transpose`
    and `weights_product`, which use a binding's dense rows, a tensor
    lattice's basis values and fused re-pose where they exist).
    """

    @property
    def n_controls(self) -> int:
        """Number of control points."""
        return int(np.asarray(self.rest).shape[0])

    # -- control grids -----------------------------------------------------
    def _grid_index(self) -> np.ndarray | None:
        """``(*grid_shape)`` int: the row of ``rest`` at each grid position, or None (no grid).

        Lattices whose controls lie on a grid override this; the grid methods
        and grid-shaped poses follow from it.
        """
        return None

    def _need_grid(self) -> np.ndarray:
        index = self._grid_index()
        if index is None:
            raise InputError(f"{type(self).__name__} controls are not on a grid: use (n_controls, dim) poses")
        return index

    @property
    def grid_shape(self) -> tuple[int, ...] | None:
        """Shape of the control grid (None when the controls are not on one)."""
        index = self._grid_index()
        return None if index is None else tuple(int(n) for n in index.shape)

    def index(self, *position) -> int:
        """Row of ``rest`` (and of every pose) holding the control at grid ``position``.

        Parameters
        ----------
        *position : int
            One index per grid axis (negative indices count from the end).

        Returns
        -------
        int
            For a tensor lattice of ``shape`` the C order,
            ``numpy.ravel_multi_index(position, shape)``.
        """
        index = self._need_grid()
        if len(position) != index.ndim or not all(isinstance(i, (int, np.integer)) for i in position):
            raise InputError(f"`position` must be {index.ndim} integers, got {position!r}")
        for axis, (i, n) in enumerate(zip(position, index.shape)):
            if not -n <= i < n:
                raise InputError(f"`position` axis {axis} must lie in [0, {n}), got {i}")
        return int(index[tuple(position)])

    def grid(self, pose=None) -> np.ndarray:
        """A pose (default: rest) as a ``(*grid_shape, dim)`` array.

        For a tensor lattice this is a view: editing ``lattice.grid(pose)``
        edits ``pose``.  Where several grid positions share one control (the
        collapsed axis of a cylinder) it is a gathered copy; pass it back as a
        pose and it is scattered again.
        """
        index = self._need_grid()
        pose = self.rest if pose is None else pose
        if not isinstance(pose, np.ndarray):
            pose = self.check_pose(pose)
        rest_shape = np.shape(self.rest)
        if pose.shape != rest_shape:
            raise InputError(f"`pose` must have shape {rest_shape}, got shape {pose.shape}")
        if index.size == rest_shape[0] and np.array_equal(index.ravel(), np.arange(index.size)):
            return pose.reshape(*index.shape, rest_shape[1])
        return pose[index]

    def check_pose(self, pose):
        """Validate a pose: ``(n_controls, dim)``, or ``(*grid_shape, dim)`` for a control grid."""
        index = self._grid_index()
        rest_shape = np.shape(self.rest)
        try:
            ndim = np.ndim(pose)
        except ValueError:            # ragged nesting: the shape checks below say what is wrong
            ndim = -1
        if index is not None and ndim == index.ndim + 1 and ndim != 2:
            grid = as_array(pose, "pose", shape=(*index.shape, rest_shape[1]))
            flat = np.empty(rest_shape)
            flat[index.ravel()] = grid.reshape(-1, rest_shape[1])
            spread = np.abs(flat[index] - grid).max()
            if spread > 0:
                raise InputError(f"`pose` gives different points ({spread:.3g} apart) to grid positions that share "
                                 "one control (a collapsed face); move them together")
            return flat
        return super().check_pose(pose)

    def _linear_binding(self, points, inside, weights=None, arrays=None, meta=None,
                        cls: type = LinearBinding) -> LinearBinding:
        return cls(type(self).__name__, self.fingerprint, points, inside, self.n_controls, weights, arrays, meta)

    def _deform(self, binding, pose):
        return binding.points + binding.weights @ (pose - self.rest)

    def _vjp(self, binding, pose, cotangent):
        # dq/dpose = W whatever the pose: W^T c, from the binding's own arrays (never a dense Jacobian).
        return weights_transpose(self, binding, cotangent)

    def _jvp(self, binding, pose, tangent):
        return weights_product(self, binding, tangent)
