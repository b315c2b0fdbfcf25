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
* ``binding.inside`` says, per point, whether the deformer influences it.
"""

from __future__ import annotations

import abc
import hashlib
import json
import os
import sys
from collections.abc import Iterator, Mapping
from types import MappingProxyType

import numpy as np
import scipy.sparse as sp

from .errors import InputError, as_array, as_points

__all__ = ["Deformer", "LinearDeformer", "Binding", "LinearBinding", "DenseLinearBinding", "chunks", "read_only"]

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


def read_only(array, copy: bool = True, dtype=None) -> np.ndarray:
    """A read-only C-ordered array of ``array``.

    With ``copy=False`` an array that owns its data is frozen in place (no
    copy; for the large arrays a binding builds itself); anything else is
    copied first, so that the caller's array is never frozen or shared.
    """
    array = np.asarray(array, dtype=dtype)
    if not copy and array.flags.c_contiguous and array.flags.writeable and array.base is None:
        array.flags.writeable = False
        return array
    array = np.array(array, dtype=dtype, order="C", copy=True)
    array.flags.writeable = False
    return array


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
        The bound points (a read-only copy).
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
        points = read_only(points, copy=False, dtype=np.float64)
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
        return (f"{type(self).__name__}(kind={self.kind!r}, n_points={self.n_points}, "
                f"inside={int(self.inside.sum())}, arrays={sorted(self.arrays)})")

    # -- persistence -------------------------------------------------------
    def _state(self) -> dict[str, np.ndarray]:
        return {"points": self.points, "inside": self.inside,
                **{f"array:{k}": v for k, v in self.arrays.items()}}

    def save(self, path: str | os.PathLike) -> None:
        """Write the binding to an ``.npz`` file (see `Binding.load`)."""
        header = {"class": type(self).__name__, "kind": self.kind,
                  "fingerprint": self.fingerprint, "meta": dict(self.meta)}
        np.savez_compressed(path, header=np.array(json.dumps(header)), **self._state())

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Binding":
        """Read a binding written by `Binding.save`."""
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            arrays = {k[6:]: data[k] for k in data.files if k.startswith("array:")}
            extra = {k: data[k] for k in data.files if k.startswith("extra:")}
            target = Binding._classes.get(header["class"], Binding)
            return target._from_state(header, data["points"], data["inside"], arrays, extra)

    @classmethod
    def _from_state(cls, header, points, inside, arrays, extra):
        return cls(header["kind"], header["fingerprint"], points, inside, arrays, header["meta"])


class LinearBinding(Binding):
    """A binding of a linear deformer: ``deform = P + W @ (pose - rest)``.

    ``weights`` is a scipy CSR matrix ``(n_points, n_controls)``.  Either it is
    given, or a subclass assembles it on first request from its own compact
    arrays (tensor lattices keep per-axis basis values instead).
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
        if self._weights is None:
            weights = sp.csr_matrix(self._assemble_weights(), dtype=np.float64)
            for part in (weights.data, weights.indices, weights.indptr):
                part.flags.writeable = False
            object.__setattr__(self, "_weights", weights)
        return self._weights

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


class Deformer(abc.ABC):
    """Base of every deformer: ``bind`` once, ``deform`` many times.

    Subclasses implement ``rest``, ``_bind(points)`` (points already
    validated) and ``_deform(binding, pose)`` (binding and pose already
    validated), and may override ``check_pose`` for poses that are not
    control-point arrays.
    """

    #: Spatial dimension of the points this deformer accepts (2 or 3).
    dim: int = 3

    def _seal(self) -> None:
        """Refuse attribute assignment from now on: bindings depend on this state."""
        self.__dict__["_sealed"] = True

    def __setattr__(self, name, value):
        if self.__dict__.get("_sealed"):
            raise AttributeError(f"{type(self).__name__} is immutable; build a new one instead of setting `{name}`")
        object.__setattr__(self, name, value)

    @property
    @abc.abstractmethod
    def rest(self):
        """The rest pose: ``deform(bind(P), rest)`` returns ``P``."""

    @property
    def pose(self):
        """The pose used when none is given (the rest pose unless the deformer stores one)."""
        return self.rest

    def bind(self, points) -> Binding:
        """Bind points once; the result is cached local coordinates.

        Parameters
        ----------
        points : (n, dim) float
            Points to bind; never modified.

        Returns
        -------
        Binding
        """
        return self._bind(as_points(points, "points", dim=self.dim))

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
        if not isinstance(binding, Binding):
            raise InputError(f"`binding` must be a Binding from {type(self).__name__}.bind, got {type(binding).__name__}")
        if binding.kind != type(self).__name__ or binding.fingerprint != self.fingerprint:
            raise InputError(f"`binding` was made by a different deformer ({binding.kind}); bind the points with this one")
        return self._deform(binding, self.check_pose(self.pose if pose is None else pose))

    def __call__(self, points, pose=None) -> np.ndarray:
        """``deform(bind(points), pose)``."""
        return self.deform(self.bind(points), pose)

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
        """Parameters that decide what a binding means (override in subclasses)."""
        return {}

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
    ``binding.weights``; back-ends may keep faster paths behind it.
    """

    @property
    def n_controls(self) -> int:
        """Number of control points."""
        return int(np.asarray(self.rest).shape[0])

    def _linear_binding(self, points, inside, weights=None, arrays=None, meta=None,
                        cls: type = LinearBinding) -> LinearBinding:
        return cls(type(self).__name__, self.fingerprint, points, inside, self.n_controls, weights, arrays, meta)

    def _deform(self, binding, pose):
        return binding.points + binding.weights @ (pose - self.rest)
