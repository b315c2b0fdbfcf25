"""Rig files: a stack of deformers with their poses, as versioned JSON.

A rig file holds, for each deformer of a stack, its *kind* (the class name),
the *parameters* that rebuild it, its *rest* pose (optional, checked on load)
and a *pose*::

    {"format": "lattices-rig", "version": 2,
     "deformers": [{"kind": "Parallelepiped", "params": {...}, "rest": ..., "pose": ...}, ...]}

Values are plain JSON: floats are written by ``repr`` (the shortest text that
reads back to the same double, so rebuilt deformers are bit-identical), and
the infinities JSON lacks as ``{"$float": "inf"}`` and ``{"$float": "-inf"}``
(NaN is never stored); arrays are ``{"$array": dtype, "shape": [...], "data":
nested lists}``; sparse matrices ``{"$sparse": "csr", ...}``; tuples
``{"$tuple": [...]}``; nested objects (curves, locators, the wires of a
`WireDeformer`, the parts of a `Compose`) ``{"$kind": name, "params":
{...}}``.  No pickle: loading a file cannot run code, only build the
registered kinds.  Bindings stay ``.npz`` (`lattices.Binding.save`).

Hand-written rigs: wherever an ``$array`` is read, a plain nested list of
numbers is read too (as float64, or int64 where indices are expected), and
``rest`` may be left out, since the deformer builds it from its parameters.
A ``rest`` that is given is a check that the file says what its author
meant: it must match the built one to `REST_TOLERANCE` of the rest's extent,
else loading names the first row that differs and by how much; within the
tolerance the built rest is used.  A pose written as a plain list comes back
as a float64 array for deformers whose rest is an array.

Which classes a rig can hold is `kinds()`: every class that declares its
parameters (`lattices.declared`), written by its ``to_params()`` and rebuilt
by its ``from_params``, so a new deformer needs no line here; other classes
join by `register_kind` (the registry `KINDS`).

Version 2 renamed parameters and choice strings to the glossary's names
(`lattices.glossary`); files of version 1 are migrated on read by the old
names each declared parameter lists (`_migrate`).

The stack is applied in order by `apply`: the points moved by the first
deformer are bound by the second, and so on.

PyGeM's FFD parameter files (``.prm``) are read and written by
`read_pygem_prm` and `write_pygem_prm`.
"""

from __future__ import annotations

import configparser
import inspect
import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .core import Deformer
from .declared import declared_classes
from .errors import MAX_ELEMENTS, InputError, LatticesError, UnknownNameError, as_shape

__all__ = ["FORMAT", "VERSION", "MAX_ELEMENTS", "REST_TOLERANCE", "KINDS", "RigKind", "kinds", "register_kind",
           "save", "load", "apply", "to_json", "from_json", "read_pygem_prm", "write_pygem_prm"]

#: The ``format`` field of every rig file.
FORMAT = "lattices-rig"
#: The format version this code writes; files of a newer version are refused.
VERSION = 2
#: Largest rig file read, in bytes.
MAX_BYTES = 1 << 30
#: How far a ``rest`` given in a file may be from the one the parameters build: this
#: fraction of the rest's extent (the longest side of its bounding box), plus four
#: units in the last place of each coordinate.  Loose enough for rests computed by
#: another program or printed to 12 digits, tight enough that an edited rest (a
#: moved control written into ``rest`` instead of ``pose``) is caught.
REST_TOLERANCE = 1e-9
_DTYPES = ("float64", "float32", "int64", "int32", "bool")


@dataclass(frozen=True)
class RigKind:
    """How one class goes into a rig file and comes back.

    Parameters
    ----------
    cls : type
        The class; its name is the ``kind`` written.
    params : callable
        ``obj -> dict`` of constructor arguments (JSON-able values, arrays,
        registered objects).
    build : callable
        ``dict -> obj``; default ``cls(**params)``.
    """

    cls: type
    params: Callable
    build: Callable

    @property
    def name(self) -> str:
        return self.cls.__name__

    def signature(self) -> tuple[set, set]:
        """(all constructor argument names, the required ones)."""
        parameters = inspect.signature(self.cls).parameters.values()
        names = {p.name for p in parameters if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
        required = {p.name for p in parameters
                    if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.default is p.empty}
        return names, required


#: The registered kinds: class name -> `RigKind`.
KINDS: dict[str, RigKind] = {}


def register_kind(cls: type, params: Callable | Sequence[str] | None = None, build: Callable | None = None) -> type:
    """Let rig files hold instances of ``cls``.

    Parameters
    ----------
    cls : type
        The class (a deformer, a curve, a locator ...), registered under its name.
    params : callable or sequence of str, optional
        ``obj -> dict`` of constructor arguments, or the attribute names to
        read (each the name of a constructor argument).  Default: every
        constructor argument, read from the attribute of the same name.
    build : callable, optional
        ``dict -> obj`` (default ``cls(**params)``).

    Returns
    -------
    type
        ``cls``, so that this can decorate a class.
    """
    if params is None or not callable(params):
        names = tuple(inspect.signature(cls).parameters) if params is None else tuple(params)

        def params(obj, names=names):
            return {name: getattr(obj, name) for name in names}
    KINDS[cls.__name__] = RigKind(cls, params, build or (lambda values, cls=cls: cls(**values)))
    return cls


def kinds() -> dict[str, RigKind]:
    """Every kind a rig can hold: the declared classes (`lattices.declared`) and `KINDS`."""
    found = {name: _declared_kind(cls) for name, cls in declared_classes().items()}
    found.update({name: kind for name, kind in KINDS.items() if name not in found})
    return found


def _declared_kind(cls) -> RigKind:
    return RigKind(cls, lambda obj: obj.to_params(), cls.from_params)


def _kind_named(name: str) -> RigKind | None:
    cls = declared_classes().get(name)
    return _declared_kind(cls) if cls is not None else KINDS.get(name)


def kind_of(obj) -> RigKind:
    """The kind of ``obj`` (its own class, declared or registered); `UnknownNameError` listing the kinds if none."""
    name = type(obj).__name__
    declared = declared_classes().get(name)
    for kind in (None if declared is None else _declared_kind(declared), KINDS.get(name)):
        if kind is not None and kind.cls is type(obj):
            return kind
    raise UnknownNameError(f"{name} has no rig kind: declare its parameters (lattices.declared) or register "
                           f"one with lattices.rig.register_kind (known: {', '.join(sorted(kinds()))})")


# -- values <-> JSON -----------------------------------------------------------
def _encode(value, field: str):
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, np.bool_):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        if math.isinf(value):                   # JSON has no infinities: a marker, as for arrays and tuples
            return {"$float": "inf" if value > 0 else "-inf"}
        if not math.isfinite(value):
            raise InputError(f"`{field}` must not be NaN to be stored in a rig, got {value!r}")
        return float(value)
    if isinstance(value, np.ndarray):
        if value.dtype.name not in _DTYPES:
            raise InputError(f"`{field}` has dtype {value.dtype}, which a rig cannot store ({', '.join(_DTYPES)})")
        if value.dtype.kind == "f" and not np.isfinite(value).all():
            raise InputError(f"`{field}` must be finite to be stored in a rig")
        return {"$array": value.dtype.name, "shape": list(value.shape), "data": value.tolist()}
    if sp.issparse(value):
        csr = sp.csr_matrix(value)
        return {"$sparse": "csr", "shape": list(csr.shape), "data": _encode(csr.data, f"{field}.data"),
                "indices": _encode(csr.indices.astype(np.int64), f"{field}.indices"),
                "indptr": _encode(csr.indptr.astype(np.int64), f"{field}.indptr")}
    if isinstance(value, tuple):
        return {"$tuple": [_encode(v, f"{field}[{i}]") for i, v in enumerate(value)]}
    if isinstance(value, list):
        return [_encode(v, f"{field}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, Mapping):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str) or key.startswith("$"):
                raise InputError(f"`{field}` keys must be strings not starting with '$', got {key!r}")
            out[key] = _encode(item, f"{field}.{key}")
        return out
    if callable(value) and not isinstance(value, type) and _kind_named(type(value).__name__) is None:
        raise InputError(f"`{field}` is a function ({getattr(value, '__name__', type(value).__name__)}), which a rig "
                         "cannot store: rig files hold data only")
    kind = kind_of(value)
    return {"$kind": kind.name, "params": _encode(kind.params(value), f"{field}.params")}


def _fail(field: str, message: str):
    raise InputError(f"`{field}` {message}")


def _decode_array(value: Mapping, field: str) -> np.ndarray:
    unknown = set(value) - {"$array", "shape", "data"}
    if unknown:
        _fail(field, f"has unknown fields {sorted(unknown)}")
    dtype = value["$array"]
    if dtype not in _DTYPES:
        _fail(f"{field}.$array", f"must be one of {', '.join(_DTYPES)}, got {dtype!r}")
    shape = value.get("shape")
    if not isinstance(shape, list) or len(shape) > 8 or \
            not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in shape):
        _fail(f"{field}.shape", f"must be a list of at most 8 non-negative integers, got {shape!r}")
    if math.prod(shape) > MAX_ELEMENTS:
        _fail(f"{field}.shape", f"declares {math.prod(shape)} elements, more than the {MAX_ELEMENTS} a rig may hold")
    if "data" not in value:
        _fail(field, "is missing field 'data'")
    data = value["data"]
    try:
        array = np.array(data, dtype=dtype)
    except (TypeError, ValueError, OverflowError) as exc:
        _fail(f"{field}.data", f"must be nested lists of {dtype} numbers of shape {tuple(shape)}: {exc}")
    if array.shape != tuple(shape):
        _fail(f"{field}.data", f"has shape {array.shape}, but `shape` declares {tuple(shape)}")
    if dtype == "bool" and not all(isinstance(v, bool) for v in np.ravel(np.array(data, dtype=object))):
        _fail(f"{field}.data", "must hold true/false values")
    if dtype.startswith("int") and array.size and not all(
            isinstance(v, int) and not isinstance(v, bool) for v in np.ravel(np.array(data, dtype=object))):
        _fail(f"{field}.data", f"must hold integers for dtype {dtype}")
    if array.dtype.kind == "f" and not np.isfinite(array).all():
        _fail(f"{field}.data", "must be finite")
    return array


_INFINITIES = {"inf": math.inf, "-inf": -math.inf}


def _decode_vector(value, field: str, dtype: str):
    """A 1-D array given as an ``$array`` or as a plain list (read as ``dtype``)."""
    if isinstance(value, list):        # sized by _decode_array, like an $array
        return _decode_array({"$array": dtype, "shape": [len(value)], "data": value}, field)
    return _decode(value, field)


def _decode(value, field: str):
    if value is None or isinstance(value, (bool, str, int)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            _fail(field, f"must be finite, got {value!r}")
        return value
    if isinstance(value, list):
        return [_decode(v, f"{field}[{i}]") for i, v in enumerate(value)]
    if not isinstance(value, dict):
        _fail(field, f"holds a value of unexpected type {type(value).__name__}")
    special = [key for key in value if key.startswith("$")]
    if not special:
        return {key: _decode(item, f"{field}.{key}") for key, item in value.items()}
    if len(special) > 1:
        _fail(field, f"mixes the markers {special}")
    marker = special[0]
    if marker == "$array":
        return _decode_array(value, field)
    if marker == "$float":
        if len(value) != 1 or value["$float"] not in _INFINITIES:
            _fail(field, f"must be {{\"$float\": \"inf\"}} or {{\"$float\": \"-inf\"}} (finite numbers are "
                         f"plain JSON numbers, NaN is never stored), got {value!r}")
        return _INFINITIES[value["$float"]]
    if marker == "$tuple":
        items = value["$tuple"]
        if not isinstance(items, list) or len(value) != 1:
            _fail(field, "must be {\"$tuple\": [...]}")
        return tuple(_decode(v, f"{field}[{i}]") for i, v in enumerate(items))
    if marker == "$sparse":
        if value["$sparse"] != "csr":
            _fail(f"{field}.$sparse", f"must be 'csr', got {value['$sparse']!r}")
        for key in ("shape", "data", "indices", "indptr"):
            if key not in value:
                _fail(field, f"is missing field {key!r}")
        shape = value["shape"]
        if not isinstance(shape, list) or len(shape) != 2 or \
                not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= MAX_ELEMENTS for s in shape):
            _fail(f"{field}.shape", f"must be two non-negative integers, got {shape!r}")
        parts = [_decode_vector(value[key], f"{field}.{key}", dtype)
                 for key, dtype in (("data", "float64"), ("indices", "int64"), ("indptr", "int64"))]
        if not all(isinstance(p, np.ndarray) and p.ndim == 1 for p in parts):
            _fail(field, "data, indices and indptr must be 1-D arrays")
        data, indices, indptr = parts
        if indptr.size != shape[0] + 1 or indices.size != data.size or indptr[0] != 0 or indptr[-1] != data.size \
                or np.any(np.diff(indptr) < 0) or (indices.size and (indices.min() < 0 or indices.max() >= shape[1])):
            _fail(field, f"is not a valid CSR matrix of shape {tuple(shape)}")
        return sp.csr_matrix((data.astype(np.float64), indices, indptr), shape=tuple(shape))
    if marker == "$kind":
        return _build(value, field, marker="$kind")
    _fail(field, f"has the unknown marker {marker!r}")


def _build(entry: Mapping, field: str, marker: str = "kind"):
    name = entry.get(marker)
    if not isinstance(name, str):
        _fail(f"{field}.{marker}", f"must be a kind name (a string), got {name!r}")
    kind = _kind_named(name)
    if kind is None:
        raise UnknownNameError(f"`{field}.{marker}` is {name!r}, which is not a rig kind "
                               f"({', '.join(sorted(kinds()))})")
    params = entry.get("params")
    if not isinstance(params, dict):
        _fail(f"{field}.params", f"must be an object of constructor arguments, got {type(params).__name__}")
    names, required = kind.signature()
    unknown = sorted(set(params) - names)
    if unknown:
        _fail(f"{field}.params", f"has unknown fields {unknown} for kind {name} (known: {sorted(names)})")
    missing = sorted(required - set(params))
    if missing:
        _fail(f"{field}.params", f"is missing field {missing[0]!r} of kind {name}")
    values = {key: _decode(item, f"{field}.params.{key}") for key, item in params.items()}
    try:
        return kind.build(values)
    except LatticesError as exc:
        raise InputError(f"`{field}.params` do not build a {name}: {exc}") from None
    except (TypeError, ValueError, IndexError, KeyError, np.linalg.LinAlgError, MemoryError) as exc:
        raise InputError(f"`{field}.params` do not build a {name}: {type(exc).__name__}: {exc}") from None


# -- rig documents ---------------------------------------------------------------
def _stack(deformers, poses):
    if isinstance(deformers, Deformer):
        deformers = [deformers]
        poses = None if poses is None else [poses]
    if not isinstance(deformers, Sequence) or isinstance(deformers, str) or not deformers:
        raise InputError(f"`deformers` must be a deformer or a non-empty sequence of deformers, "
                         f"got {type(deformers).__name__}")
    for i, deformer in enumerate(deformers):
        if not isinstance(deformer, Deformer):
            raise InputError(f"`deformers[{i}]` must be a Deformer, got {type(deformer).__name__}")
    if poses is None:
        poses = [d.pose for d in deformers]
    if not isinstance(poses, Sequence) or isinstance(poses, str) or len(poses) != len(deformers):
        raise InputError(f"`poses` must hold one pose per deformer ({len(deformers)}), got "
                         f"{type(poses).__name__}{f' of length {len(poses)}' if isinstance(poses, Sequence) else ''}")
    return list(deformers), list(poses)


def to_json(deformers, poses=None) -> dict:
    """The rig document (a JSON-able dict) of ``deformers`` at ``poses`` (default: each one's ``pose``).

    Every pose is validated by its deformer's ``check_pose`` first, and
    stored as given (the form a user wrote, not the internal one).
    """
    deformers, poses = _stack(deformers, poses)
    entries = []
    for i, (deformer, pose) in enumerate(zip(deformers, poses)):
        kind = kind_of(deformer)
        field = f"deformers[{i}]"
        try:
            deformer.check_pose(pose)
        except LatticesError as exc:
            raise InputError(f"`poses[{i}]`: {exc}") from None
        entries.append({"kind": kind.name, "params": _encode(kind.params(deformer), f"{field}.params"),
                        "rest": _encode(_plain(deformer.rest), f"{field}.rest"),
                        "pose": _encode(_plain(pose), f"{field}.pose")})
    return {"format": FORMAT, "version": VERSION, "deformers": entries}


def _plain(value):
    """Poses and rest states with read-only rest arrays as plain arrays."""
    if isinstance(value, np.ndarray):
        return np.array(value.view(np.ndarray) if type(value) is not np.ndarray else value)
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return tuple(_plain(v) for v in value)
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def _extent(rest: np.ndarray) -> float:
    """Longest side of the bounding box of a rest array's rows (its largest entry, or 1, if that is 0)."""
    rows = rest.reshape(-1, rest.shape[-1] if rest.ndim else 1).astype(np.float64)
    if rows.size == 0:
        return 1.0
    side = float((rows.max(axis=0) - rows.min(axis=0)).max())
    return side if side > 0 else (float(np.abs(rows).max()) or 1.0)


def _check_rest(built, given, field: str) -> None:
    """Refuse a ``given`` rest state (decoded from a file) that differs from the ``built`` one.

    Arrays (given as ``$array`` or plain lists) and numbers agree within
    `REST_TOLERANCE`; the error names the first row that differs, by how
    much, and the tolerance.  Other values (names, curves, deformers) must
    be equal.
    """
    if isinstance(built, np.ndarray):
        try:
            array = given if isinstance(given, np.ndarray) else np.array(given, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            _fail(field, f"must be an array of shape {built.shape} like the rest the parameters build, "
                         f"got {type(given).__name__}")
        if array.shape != built.shape or array.dtype.kind not in "fiu":
            _fail(field, f"has shape {array.shape} (dtype {array.dtype}), but the parameters build a rest of shape "
                         f"{built.shape}")
        if built.size == 0:
            return
        built64 = built.astype(np.float64)
        extent = _extent(built64)
        allowed = REST_TOLERANCE * extent + 4 * np.spacing(np.abs(built64))
        difference = np.abs(array.astype(np.float64) - built64)
        outside = (~(difference <= allowed)).reshape(len(built64) if built64.ndim else 1, -1)
        rows = np.flatnonzero(outside.any(axis=1))
        if rows.size:
            row = int(rows[0])
            where = (row,) if built64.ndim else ()
            worst = float(difference[where].max())
            _fail(field, f"row {row} differs by {worst:.3g} from the rest the parameters build "
                         f"({built64[where].tolist()}), beyond the tolerance {REST_TOLERANCE:g} x extent "
                         f"{extent:.6g}; {rows.size} of {outside.shape[0]} rows differ.  Leave `rest` out (it is "
                         f"built from `params`), or put moved controls in `pose`")
        return
    if isinstance(built, Mapping):
        if not isinstance(given, Mapping) or set(given) != set(built):
            _fail(field, f"must hold the fields {sorted(built)} like the rest the parameters build, got "
                         f"{sorted(given) if isinstance(given, Mapping) else type(given).__name__}")
        for key in built:
            _check_rest(built[key], given[key], f"{field}.{key}")
        return
    if isinstance(built, (list, tuple)):
        if not isinstance(given, (list, tuple)) or len(given) != len(built):
            _fail(field, f"must hold {len(built)} entries like the rest the parameters build, got "
                         f"{len(given) if isinstance(given, (list, tuple)) else type(given).__name__}")
        for i, (a, b) in enumerate(zip(built, given)):
            _check_rest(a, b, f"{field}[{i}]")
        return
    number = (int, float, np.integer, np.floating)
    if isinstance(built, number) and not isinstance(built, (bool, np.bool_)):
        if isinstance(given, bool) or not isinstance(given, number):
            _fail(field, f"must be a number like the rest the parameters build ({built!r}), got {given!r}")
        allowed = REST_TOLERANCE * max(1.0, abs(float(built))) if math.isfinite(built) else 0.0
        try:
            difference = abs(float(given) - float(built))
        except OverflowError:                   # a JSON integer beyond float range
            difference = math.inf
        if not (given == built or difference <= allowed):
            _fail(field, f"is {given!r}, but the parameters build {built!r} (tolerance {allowed:.3g})")
        return
    if isinstance(built, Deformer) or isinstance(given, Deformer):
        same = type(built) is type(given) and built.fingerprint == given.fingerprint
    elif hasattr(built, "control_points") and hasattr(given, "control_points"):
        same = type(built) is type(given) and np.array_equal(np.asarray(built.control_points),
                                                               np.asarray(given.control_points))
    else:
        same = type(built) is type(given) and built == given
    if not same:
        _fail(field, f"differs from the rest the parameters build ({built!r}, got {given!r})")


def from_json(document) -> tuple[list, list]:
    """``(deformers, poses)`` from a rig document; the inverse of `to_json`."""
    if not isinstance(document, dict):
        _fail("rig", f"must be a JSON object, got {type(document).__name__}")
    if document.get("format") != FORMAT:
        _fail("format", f"must be {FORMAT!r} (is this a rig file?), got {document.get('format')!r}")
    version = document.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        _fail("version", f"must be a positive integer, got {version!r}")
    if version > VERSION:
        _fail("version", f"is {version}, newer than the {VERSION} this lattices reads: upgrade lattices")
    unknown = sorted(set(document) - {"format", "version", "deformers"})
    if unknown:
        _fail("rig", f"has unknown fields {unknown}")
    entries = document.get("deformers")
    if version < VERSION and isinstance(entries, list):
        entries = [_migrate(entry, "kind") for entry in entries]
    if not isinstance(entries, list) or not entries:
        _fail("deformers", f"must be a non-empty list, got {type(entries).__name__}")
    deformers, poses = [], []
    for i, entry in enumerate(entries):
        field = f"deformers[{i}]"
        if not isinstance(entry, dict):
            _fail(field, f"must be an object, got {type(entry).__name__}")
        for key in ("kind", "params", "pose"):          # `rest` is optional: the parameters build it
            if key not in entry:
                _fail(field, f"is missing field {key!r}")
        unknown = sorted(set(entry) - {"kind", "params", "rest", "pose"})
        if unknown:
            _fail(field, f"has unknown fields {unknown}")
        deformer = _build(entry, field)
        if not isinstance(deformer, Deformer):
            _fail(f"{field}.kind", f"must name a deformer, {entry['kind']!r} is not one")
        if "rest" in entry:
            _check_rest(_plain(deformer.rest), _decode(entry["rest"], f"{field}.rest"), f"{field}.rest")
        pose = _decode(entry["pose"], f"{field}.pose")
        try:
            deformer.check_pose(pose)
        except LatticesError as exc:
            raise InputError(f"`{field}.pose`: {exc}") from None
        if isinstance(pose, list) and isinstance(deformer.rest, np.ndarray):
            pose = np.array(pose, dtype=np.float64)     # a hand-written list: the array an $array gives
        deformers.append(deformer)
        poses.append(pose)
    return deformers, poses


def _migrate(value, marker: str = "$kind"):
    """A version-1 entry (or any value inside one) in today's names.

    Version 2 renamed parameters and choice strings to the glossary's names;
    each declared `Param` lists its old names (``formerly``) and old choice
    spellings (``formerly_choices``), and this applies them to every object
    of a known kind, nested ones (``$kind``) included.  Unknown kinds and
    fields are left for the reader to refuse by name.
    """
    if isinstance(value, list):
        return [_migrate(item) for item in value]
    if not isinstance(value, dict):
        return value
    if "$array" in value or "$sparse" in value:
        return value
    out = {key: (item if key == "params" else _migrate(item)) for key, item in value.items()}
    cls = declared_classes().get(value.get(marker)) if isinstance(value.get(marker), str) else None
    params = value.get("params")
    if cls is not None and isinstance(params, dict):
        params = {key: _migrate(item) for key, item in params.items()}
        for p in cls.parameters:
            for old in p.formerly:
                if old in params and p.name not in params:
                    params[p.name] = params.pop(old)
            if p.formerly_choices and isinstance(params.get(p.name), str):
                params[p.name] = p.formerly_choices.get(params[p.name], params[p.name])
        out["params"] = params
    return out


def _atomic_write(path, text: str) -> None:
    path = Path(os.fspath(path))
    folder = path.resolve().parent
    if not folder.is_dir():
        raise InputError(f"`path` is in a folder that does not exist: {str(folder)!r}")
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as file:
            file.write(text)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def save(path, deformers, poses=None) -> Path:
    """Write a rig file: ``deformers`` (one or a sequence) at ``poses`` (default: each one's ``pose``).

    The whole document is built and checked before anything is written, and
    it is written to a temporary file renamed over ``path``: a failure never
    leaves a half-written rig.

    Parameters
    ----------
    path : str or os.PathLike
        The rig file (``.json`` by convention).
    deformers : Deformer or sequence of Deformer
        The stack, applied in order by `apply`.
    poses : pose or sequence of poses, optional
        One pose per deformer.

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import os, tempfile, numpy as np, lattices
    >>> lat = lattices.Parallelepiped([0, 0, 0], np.eye(3), shape=3)
    >>> pose = lat.rest + 0.1
    >>> path = os.path.join(tempfile.mkdtemp(), "rig.json")
    >>> _ = lattices.rig.save(path, lat, pose)
    >>> (again,), (pose_again,) = lattices.rig.load(path)
    >>> again.fingerprint == lat.fingerprint, bool(np.array_equal(pose_again, pose))
    (True, True)
    """
    text = json.dumps(to_json(deformers, poses), allow_nan=False, indent=1)
    _atomic_write(path, text + "\n")
    return Path(path)


def _no_constant(name):
    raise InputError(f"`rig` holds the bare JSON constant {name}; write infinities as {{\"$float\": \"inf\"}} or "
                     "{\"$float\": \"-inf\"} (NaN is never stored)")


def load(path) -> tuple[list, list]:
    """Read a rig file written by `save`: ``(deformers, poses)``, lists in stack order.

    Raises
    ------
    InputError
        Naming the field, for a file that is not JSON, of another format or
        a newer version, with unknown kinds or fields, missing fields, wrong
        shapes or dtypes, NaN, shapes over `MAX_ELEMENTS` (checked from
        the parameters, before anything is built), or a rest state that
        differs from the one its parameters build by more than
        `REST_TOLERANCE` (naming the first row that differs).
    """
    path = Path(os.fspath(path))
    if not path.is_file():
        raise InputError(f"`path` does not name a rig file: {str(path)!r}")
    if path.stat().st_size > MAX_BYTES:
        raise InputError(f"`path` is {path.stat().st_size} bytes, more than the {MAX_BYTES} a rig may be")
    try:
        text = path.read_text(encoding="utf-8")
        document = json.loads(text, parse_constant=_no_constant)
    except UnicodeDecodeError as exc:
        raise InputError(f"`path` is not a UTF-8 rig file: {exc}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"`path` is not valid JSON (line {exc.lineno}, column {exc.colno}): {exc.msg}") from None
    except RecursionError:
        raise InputError("`path` nests JSON too deeply to be a rig file") from None
    try:
        return from_json(document)
    except RecursionError:
        raise InputError("`rig` nests values too deeply") from None


def apply(deformers, poses, points):
    """The stack applied in order: each deformer binds what the previous one moved.

    ``points`` may be anything a deformer call takes (arrays, meshes); the
    result has the input's type.
    """
    deformers, poses = _stack(deformers, poses)
    for deformer, pose in zip(deformers, poses):
        points = deformer(points, pose)
    return points


# -- PyGeM .prm ------------------------------------------------------------------
def _pygem_rotation(angles_degrees) -> np.ndarray:
    """PyGeM's box rotation ``R = Rx(a_x) @ Ry(a_y) @ Rz(a_z)`` (right-handed, angles in degrees)."""
    ax, ay, az = np.radians(np.asarray(angles_degrees, dtype=np.float64))
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return rx @ ry @ rz


_BOX = "Box info"
_WEIGHTS = "Parameters weights"


def _prm_float(config, key, name):
    try:
        value = config.getfloat(_BOX, key)
    except configparser.NoOptionError:
        raise InputError(f"`{name}`: the [{_BOX}] section is missing {key!r}") from None
    except ValueError:
        raise InputError(f"`{name}`: [{_BOX}] {key!r} must be a number, got {config.get(_BOX, key)!r}") from None
    if not math.isfinite(value):
        raise InputError(f"`{name}`: [{_BOX}] {key!r} must be finite, got {value!r}")
    return value


def _read_ffd(path, config):
    """Read a PyGeM FFD parameter file as an equivalent Bernstein `Parallelepiped` and pose.

    PyGeM's FFD box has an ``origin``, edge ``length`` per axis, ``rotation
    angle x/y/z`` in degrees and ``n control points x/y/z``; its weights
    ``mu_x[i, j, k]`` (and y, z) are the control-point displacements
    normalised by the box length of that axis.  The conventions, as in
    PyGeM's ``FFD``:

    * the box rotation is ``R = Rx(a_x) @ Ry(a_y) @ Rz(a_z)`` (right-handed,
      counter-clockwise, applied to column vectors; z first, then y, then
      x), about the box origin;
    * the lattice's edge vectors are the columns of ``R @ diag(length)``
      (``axes[k] = length[k] * R[:, k]``);
    * the displacement arrays are indexed ``[i, j, k]`` along the box's own
      x, y, z axes, and ``mu_*`` are displacements along the *box's* axes:
      control ``(i, j, k)`` moves to
      ``origin + R @ (length * ((i, j, k) / (n - 1) + mu[i, j, k]))``;
    * points outside the box are not moved (``outside="identity"``).

    The pose is ``(n_controls, 3)`` in the lattice's C order over ``(i, j,
    k)`` (``lattice.grid(pose)[i, j, k]`` is control ``(i, j, k)``).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    lattice : Parallelepiped
    pose : (n_controls, 3) float

    References
    ----------
    PyGeM, Python Geometrical Morphing, the ``FFD`` class and its
    ``parameters.prm`` files (SISSA mathLab).
    """
    for section in (_BOX, _WEIGHTS):
        if not config.has_section(section):
            raise InputError(f"`path`: the PyGeM parameter file has no [{section}] section")
    name = str(path)
    counts = []
    for axis in "xyz":
        key = f"n control points {axis}"
        try:
            counts.append(config.getint(_BOX, key))
        except configparser.NoOptionError:
            raise InputError(f"`{name}`: the [{_BOX}] section is missing {key!r}") from None
        except ValueError:
            raise InputError(f"`{name}`: [{_BOX}] {key!r} must be an integer, got {config.get(_BOX, key)!r}") from None
    shape = as_shape(counts, "n control points", 3, minimum=2)
    if math.prod(shape) > MAX_ELEMENTS // 3:
        raise InputError(f"`n control points` {shape} declares more controls than a rig may hold")
    length = np.array([_prm_float(config, f"box length {a}", name) for a in "xyz"])
    origin = np.array([_prm_float(config, f"box origin {a}", name) for a in "xyz"])
    angles = np.array([_prm_float(config, f"rotation angle {a}", name) for a in "xyz"])
    if np.any(length <= 0):
        raise InputError(f"`box length` must be positive, got {length.tolist()}")
    mu = np.zeros((3, *shape))
    for c, axis in enumerate("xyz"):
        key = f"parameter {axis}"
        if not config.has_option(_WEIGHTS, key):
            continue
        for number, line in enumerate(config.get(_WEIGHTS, key).splitlines()):
            words = line.split()
            if not words:
                continue
            if len(words) != 4:
                raise InputError(f"`{name}`: [{_WEIGHTS}] {key!r} line {number + 1} must be 'i j k weight', "
                                 f"got {line.strip()!r}")
            try:
                i, j, k = (int(w) for w in words[:3])
                weight = float(words[3])
            except ValueError:
                raise InputError(f"`{name}`: [{_WEIGHTS}] {key!r} line {number + 1} must be 'i j k weight', "
                                 f"got {line.strip()!r}") from None
            if not all(0 <= v < n for v, n in zip((i, j, k), shape)):
                raise InputError(f"`{name}`: [{_WEIGHTS}] {key!r} line {number + 1}: index {(i, j, k)} is outside "
                                 f"the {shape} control points")
            if not math.isfinite(weight):
                raise InputError(f"`{name}`: [{_WEIGHTS}] {key!r} line {number + 1}: weight must be finite")
            mu[c, i, j, k] = weight
    from .backends.parallelepiped import Parallelepiped

    rotation = _pygem_rotation(angles)
    lattice = Parallelepiped(origin, (rotation * length).T, shape)
    local = np.moveaxis(mu, 0, -1).reshape(-1, 3) * length        # box-frame displacements
    pose = lattice.rest + local @ rotation.T
    return lattice, pose


def _angles_of(rotation: np.ndarray) -> np.ndarray:
    """Degrees ``(a_x, a_y, a_z)`` with ``Rx(a_x) Ry(a_y) Rz(a_z) = rotation``."""
    ay = math.asin(max(-1.0, min(1.0, rotation[0, 2])))
    if abs(rotation[0, 2]) < 1 - 1e-12:
        ax = math.atan2(-rotation[1, 2], rotation[2, 2])
        az = math.atan2(-rotation[0, 1], rotation[0, 0])
    else:                                   # gimbal lock: put everything on x
        ax, az = math.atan2(rotation[2, 1], rotation[1, 1]), 0.0
    return np.degrees([ax, ay, az]) + 0.0          # no negative zeros in files


def _write_ffd(path, lattice, pose=None) -> Path:
    """Write a Bernstein `Parallelepiped` and pose as a PyGeM FFD parameter file (see `read_pygem_prm`).

    The lattice must be 3-D, Bernstein, ``outside="identity"``, with
    orthogonal edge vectors forming a right-handed frame (a rotated box:
    PyGeM's boxes are rotated, never sheared or mirrored).  Written
    atomically; numbers by ``repr``, so that reading the file back gives the
    same lattice to rounding of the rotation angles.
    """
    if lattice.dim != 3 or lattice.basis != "bernstein":
        raise InputError("`lattice` must be a 3-D Bernstein Parallelepiped to be written as PyGeM FFD parameters")
    if lattice.outside != "identity":
        raise InputError(f"`lattice.outside` must be 'identity' (PyGeM leaves outside points alone), "
                         f"got {lattice.outside!r}")
    axes = np.asarray(lattice.axes)
    length = np.linalg.norm(axes, axis=1)
    rotation = (axes / length[:, None]).T
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-9) or np.linalg.det(rotation) < 0:
        raise InputError("`lattice.axes` must be orthogonal and right-handed (a rotated box) for a PyGeM file")
    pose = lattice.check_pose(lattice.rest if pose is None else pose)
    mu = ((pose - lattice.rest) @ rotation) / length               # box-frame, normalised
    mu = mu.reshape(*lattice.shape, 3)
    angles = _angles_of(rotation)
    lines = ["[Box info]", "# written by lattices.rig.write_pygem_prm: a Bernstein FFD box"]
    lines += [f"n control points {a}: {n}" for a, n in zip("xyz", lattice.shape)]
    lines += [f"box length {a}: {float(v)!r}" for a, v in zip("xyz", length)]
    lines += [f"box origin {a}: {float(v)!r}" for a, v in zip("xyz", lattice.origin)]
    lines += [f"rotation angle {a}: {float(v)!r}" for a, v in zip("xyz", angles)]
    lines += ["", "[Parameters weights]",
              "# displacements along the box's x, y, z axes, normalised by the box length"]
    for c, axis in enumerate("xyz"):
        rows = [f"{i} {j} {k} {float(mu[i, j, k, c])!r}" for i, j, k in np.ndindex(*lattice.shape)]
        lines.append(f"parameter {axis}: " + "\n    ".join(rows))
    _atomic_write(path, "\n".join(lines) + "\n")
    return Path(path)


_RBF, _IDW, _POINTS = "Radial Basis Functions", "Inverse Distance Weighting", "Control points"


def read_pygem_prm(path):
    """Read a PyGeM parameter file: FFD (``parameters.prm``), RBF (``parameters_rbf.prm``) or IDW.

    The kind is told by the file's sections: ``[Box info]`` is an FFD box,
    read as an equivalent Bernstein `Parallelepiped` (conventions in
    `_read_ffd`, repeated here):

    * the box rotation is ``R = Rx(a_x) @ Ry(a_y) @ Rz(a_z)`` (right-handed,
      angles in degrees, applied to column vectors: z first, then y, then x),
      about the box origin; the lattice's edge vectors are
      ``axes[k] = length[k] * R[:, k]``;
    * ``parameter x/y/z`` lines ``i j k mu`` index the box's own x, y, z
      axes, and ``mu`` is a displacement along the *box's* axis, normalised
      by its length: control ``(i, j, k)`` moves to
      ``origin + R @ (length * ((i, j, k) / (n - 1) + mu[i, j, k]))``;
    * points outside the box stay put (``outside="identity"``); the pose is
      in the lattice's C order over ``(i, j, k)``.

    ``[Radial Basis Functions]`` is an `lattices.RBF` (PyGeM's kernel names,
    its ``radius`` as ``length_scale``, an extra ``k`` as ``order``) and
    ``[Inverse Distance Weighting]`` an `lattices.IDW` with ``exponent=1,
    norm=p`` (PyGeM's power is the order of the norm); their pose is the
    ``deformed control points``.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    deformer : Parallelepiped, RBF or IDW
    pose : (n_controls, 3) float

    References
    ----------
    PyGeM, Python Geometrical Morphing (SISSA mathLab): the ``FFD``, ``RBF``
    and ``IDW`` classes and their parameter files.
    """
    path = Path(os.fspath(path))
    if not path.is_file():
        raise InputError(f"`path` does not name a .prm file: {str(path)!r}")
    config = configparser.RawConfigParser()
    try:
        config.read_string(path.read_text(encoding="utf-8"), source=str(path))
    except (configparser.Error, UnicodeDecodeError) as exc:
        raise InputError(f"`path` is not a PyGeM parameter file: {str(exc).splitlines()[0]}") from None
    if config.has_section(_BOX):
        return _read_ffd(path, config)
    if config.has_section(_RBF) or config.has_section(_IDW):
        return _read_scattered(path, config)
    raise InputError(f"`path` {str(path)!r} is not a PyGeM parameter file: no [{_BOX}] ([{_WEIGHTS}]), "
                     f"[{_RBF}] or [{_IDW}] section")


def _prm_points(config, key, name):
    if not config.has_section(_POINTS) or not config.has_option(_POINTS, key):
        raise InputError(f"`{name}`: the [{_POINTS}] section is missing {key!r}")
    rows = [line.split() for line in config.get(_POINTS, key).splitlines() if line.strip()]
    if not rows or any(len(row) != 3 for row in rows):
        raise InputError(f"`{name}`: [{_POINTS}] {key!r} must be lines of 'x y z'")
    if len(rows) > MAX_ELEMENTS // 3:
        raise InputError(f"`{name}`: [{_POINTS}] {key!r} holds more points than a rig may")
    try:
        points = np.array(rows, dtype=np.float64)
    except ValueError:
        raise InputError(f"`{name}`: [{_POINTS}] {key!r} must hold numbers") from None
    if not np.isfinite(points).all():
        raise InputError(f"`{name}`: [{_POINTS}] {key!r} must be finite")
    return points


def _read_scattered(path, config):
    from .deformers.scattered import IDW, RBF

    name = str(path)
    rest = _prm_points(config, "original control points", name)
    pose = _prm_points(config, "deformed control points", name)
    if pose.shape != rest.shape:
        raise InputError(f"`{name}`: {len(pose)} deformed control points for {len(rest)} original ones")
    try:
        if config.has_section(_RBF):
            options = dict(config.items(_RBF))
            for key in ("basis function", "radius"):
                if key not in options:
                    raise InputError(f"`{name}`: the [{_RBF}] section is missing {key!r}")
            extra = sorted(set(options) - {"basis function", "radius", "k"})
            if extra:
                raise InputError(f"`{name}`: [{_RBF}] has unknown keys {extra}")
            order = None if "k" not in options else int(options["k"])
            # PyGeM's RBF radius is the kernel's length scale.
            deformer = RBF(rest, kernel=options["basis function"].strip(), length_scale=float(options["radius"]),
                           order=order)
        else:
            if not config.has_option(_IDW, "power"):
                raise InputError(f"`{name}`: the [{_IDW}] section is missing 'power'")
            # PyGeM's IDW power is the order of the distance's norm; its weights' exponent is 1.
            deformer = IDW(rest, exponent=1.0, norm=float(config.get(_IDW, "power")))
    except ValueError as exc:
        if isinstance(exc, LatticesError):
            raise InputError(f"`{name}`: {exc}") from None
        raise InputError(f"`{name}`: a number is malformed: {exc}") from None
    return deformer, pose


def _rbf_params(d) -> dict:
    """An RBF's declared parameters, refused when its kernel is a function (files hold data only)."""
    params = d.to_params()
    if callable(params["kernel"]):
        raise InputError(f"`RBF.kernel` is a function ({d.kernel_name}), which a file cannot store: use a named kernel")
    return params


def write_pygem_prm(path, deformer, pose=None) -> Path:
    """Write a deformer and pose as a PyGeM parameter file (see `read_pygem_prm` for the conventions).

    ``deformer`` is a 3-D Bernstein `Parallelepiped` with ``outside="identity"``
    and orthogonal, right-handed edge vectors (PyGeM's boxes are rotated,
    never sheared or mirrored), an `RBF` with a named kernel and no
    polynomial or neighbourhood options PyGeM lacks, or an `IDW` with
    ``exponent=1`` and no radius.  Numbers are written by ``repr`` and the file
    atomically; reading it back gives the same deformer (FFD boxes to the
    rounding of the rotation angles).
    """
    from .backends.parallelepiped import Parallelepiped
    from .deformers.scattered import IDW, PYGEM_KERNELS, RBF

    if isinstance(deformer, Parallelepiped):
        return _write_ffd(path, deformer, pose)
    if not isinstance(deformer, (RBF, IDW)) or deformer.dim != 3:
        raise InputError(f"`deformer` must be a 3-D Parallelepiped, RBF or IDW to be written as PyGeM parameters, "
                         f"got {type(deformer).__name__}")
    pose = deformer.check_pose(deformer.rest if pose is None else pose)
    if isinstance(deformer, RBF):
        params = _rbf_params(deformer)
        names = {v: k for k, v in PYGEM_KERNELS.items()}
        if params["neighbors"] is not None or params["smoothing"] != 0 or params["stencil"] != "point":
            raise InputError("`deformer`: PyGeM's RBF has no neighbors, smoothing or stencil options")
        lines = ["[Radial Basis Functions]", f"basis function: {names[params['kernel']]}",
                 f"radius: {float(params['length_scale'])!r}"] + ([] if params["order"] is None else
                                                                [f"k: {params['order']}"])
        if RBF(np.asarray(deformer.rest), kernel=params["kernel"], length_scale=params["length_scale"],
               order=params["order"]).fingerprint != deformer.fingerprint:
            raise InputError("`deformer`: its polynomial degree differs from PyGeM's (affine) default")
    else:
        if deformer.exponent != 1.0 or deformer.radius is not None:
            raise InputError("`deformer`: PyGeM's IDW weights by 1 / |x - x_k|_p: use exponent=1 and no radius")
        lines = ["[Inverse Distance Weighting]", f"power: {deformer.norm!r}"]
    lines += ["", "[Control points]"]
    for key, points in (("original control points", np.asarray(deformer.rest)), ("deformed control points", pose)):
        rows = ["   ".join(repr(float(v)) for v in row) for row in points]
        lines.append(f"{key}: " + "\n    ".join(rows))
    _atomic_write(path, "\n".join(lines) + "\n")
    return Path(path)
