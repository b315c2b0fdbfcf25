"""Parameters declared once: `Param` and the `Declared` base of every deformer, curve and locator.

A class lists its constructor parameters once, as ``parameters = (Param(...),
...)``, and everything else follows from that list:

* **checking**: each argument goes through its declared check (a choice set,
  or a validator from `lattices.errors`) before ``__init__`` sees it; the
  constructor keeps only the checks that relate several arguments;
* **immutability**: once the outermost ``__init__`` returns, assignment to
  any attribute is refused, so a binding can trust the state it was made
  from.  What a class computes lazily lives in `Declared._cache`, a
  dictionary that is part of no identity;
* **the fingerprint** (`Declared.identity_digest`): a digest of the checked
  arguments, except those declared ``pose=True`` (the default pose of an
  analytic map, which no binding depends on);
* **repr**: ``Kind(name=value, ...)`` with the required arguments and the
  optional ones that differ from their default, arrays of more than nine
  values summarised by their shape;
* **equality**: two objects are equal when they are of one class and were
  built from equal arguments (a hash follows);
* **the rig round trip**: ``to_params()`` gives the arguments that rebuild the
  object and ``from_params(params)`` rebuilds it; `lattices.rig` finds every
  declared class in `declared_classes` and needs no line per class.  A
  parameter renamed since an older rig format names its old spellings in
  ``formerly`` and ``formerly_choices``; the rig reader migrates old files by
  them.

Arguments are recorded as checked, after a defensive copy: arrays become
read-only copies, sparse matrices, lists, tuples and dicts are copied, so that editing an
array after construction changes neither the object nor its fingerprint.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import json
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import scipy.sparse as sp

from .errors import check_choice

__all__ = ["Param", "Declared", "REQUIRED", "ROLES", "declared_classes"]


class _Required:
    def __repr__(self):
        return "REQUIRED"


#: The default of a parameter that must be given.
REQUIRED = _Required()

#: What a parameter's value is; the glossary (`lattices.glossary`) gives each name one role.
ROLES = {
    "points": "an (n, d) float array of positions (control points, vertices)",
    "indices": "an integer array indexing points (cells, faces, edges)",
    "vector": "a (d,) float array (a position or a direction)",
    "matrix": "a float array of two or more axes (a linear map, edge vectors, a table)",
    "distance": "a length in the points' units",
    "fraction": "a dimensionless number relative to a size (padding, a width)",
    "scalar": "a dimensionless real number (a factor, a rate, an angle, an exponent)",
    "count": "a non-negative integer (a number of things or of levels)",
    "shape": "one count per axis",
    "choice": "one of a fixed set of names",
    "profile": "a falloff profile: a name or a callable",
    "function": "a callable or a name of one",
    "flag": "a bool",
    "deformer": "a deformer",
    "deformers": "a sequence of deformers",
    "curve": "a curve (`lattices.Curve`)",
    "object": "another declared object or data structure (a locator, a mesh, a solution)",
    "sequence": "a sequence of values or objects",
}


@dataclass(frozen=True)
class Param:
    """One constructor parameter of a declared class.

    Parameters
    ----------
    name : str
        The argument's name (also in every error message about it).
    role : str
        What its value is, a key of `ROLES`; the glossary checks that one
        name has one role across the library.
    default : optional
        Its default, or `REQUIRED`.
    choices : tuple of str, optional
        The names it may take (checked by `lattices.errors.check_choice`).
    check : callable, optional
        ``check(value, name) -> value``: a validator from `lattices.errors`
        (or any callable raising `InputError`), applied before ``__init__``;
        ``None`` values skip it when the default is ``None``.
    pose : bool
        The argument is the default pose of the object (an analytic map's
        parameters): it is left out of the fingerprint.
    formerly : tuple of str
        Names the parameter had in older rig formats.
    formerly_choices : mapping, optional
        Old spellings of its choices, ``{old: new}``.
    doc : str
        One line for the glossary and the documentation.
    """

    name: str
    role: str
    default: object = REQUIRED
    choices: tuple = ()
    check: Callable | None = None
    pose: bool = False
    formerly: tuple = ()
    formerly_choices: Mapping = field(default_factory=dict)
    doc: str = ""

    def __post_init__(self):
        if self.role not in ROLES:
            raise ValueError(f"Param {self.name!r}: role {self.role!r} is not one of {sorted(ROLES)}")

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def validate(self, value):
        """The checked value of an argument (its choice, then its validator)."""
        if value is None and self.default is None:
            return None
        if self.choices and not (callable(value) and self.role in ("profile", "function")):
            value = check_choice(value, self.name, self.choices)
        if self.check is not None:
            value = self.check(value, self.name)
        return value


#: Every class that declares its parameters, by name (see `declared_classes`).
_DECLARED: dict[str, type] = {}


def declared_classes() -> Mapping[str, type]:
    """The public classes that declare their parameters: class name -> class (read-only)."""
    return MappingProxyType(_DECLARED)


def _copied(value, arrays: bool = False):
    """A copy of an argument's containers (lists, tuples, dicts, sparse matrices).

    With ``arrays`` (recording an argument) arrays become read-only copies too;
    without (handing recorded arguments out) the read-only arrays are shared.
    """
    if sp.issparse(value):
        return value.copy()            # (writable: scipy canonicalises some formats in place)
    if isinstance(value, np.ndarray) and arrays:
        copy = np.array(value, copy=True)
        copy.flags.writeable = False
        return copy
    if isinstance(value, list):
        return [_copied(v, arrays) for v in value]
    if isinstance(value, tuple) and type(value) is tuple:
        return tuple(_copied(v, arrays) for v in value)
    if isinstance(value, dict):
        return {k: _copied(v, arrays) for k, v in value.items()}
    return value


def _rebuild(cls, params):
    return cls.from_params(params)


def _register(cls) -> None:
    """Add a declared public class to `declared_classes`; a library class is never replaced by another."""
    if cls.__name__.startswith("_"):
        return
    known = _DECLARED.get(cls.__name__)
    if known is not None and known is not cls and known.__module__.split(".")[0] == "lattices" \
            and cls.__module__.split(".")[0] != "lattices":
        warnings.warn(f"{cls.__module__}.{cls.__qualname__} has the name of lattices' {cls.__name__}: rig files "
                      f"keep reading {cls.__name__} as lattices' class (register yours with "
                      "lattices.rig.register_kind under its own name)", stacklevel=3)
        return
    _DECLARED[cls.__name__] = cls


def _token(value):
    """A JSON-able stand-in for a value, exact for numbers and arrays (a digest of their bytes)."""
    if isinstance(value, Declared):
        return {"$": type(value).__name__, "digest": value.identity_digest(pose=True)}
    if isinstance(value, np.ndarray):
        array = np.ascontiguousarray(value)
        return {"$array": array.dtype.str, "shape": list(array.shape),
                "sha1": hashlib.sha1(array.tobytes()).hexdigest()}
    if sp.issparse(value):
        csr = sp.csr_matrix(value)
        return {"$sparse": list(csr.shape), "parts": [_token(np.asarray(part)) for part in
                                                     (csr.data, csr.indices, csr.indptr)]}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (list, tuple)):
        return [_token(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _token(v) for k, v in value.items()}
    if value is None or isinstance(value, str):
        return value
    if hasattr(value, "identity_digest"):
        return {"$": type(value).__name__, "digest": value.identity_digest()}
    # Callables and other objects: their type and identity within this process.
    return {"$object": f"{type(value).__module__}.{type(value).__qualname__}",
            "name": getattr(value, "__qualname__", None), "id": id(value)}


def _short(value) -> str:
    """A compact repr of an argument (arrays of more than nine values as their shape)."""
    if isinstance(value, np.ndarray):
        if value.size > 9:
            return f"<{value.shape} {value.dtype.name} array>"
        return repr(value.tolist())
    if isinstance(value, (list, tuple)):
        if len(value) > 9:
            return f"<{len(value)} {'items' if not all(isinstance(v, Declared) for v in value) else 'objects'}>"
        text = ", ".join(_short(v) for v in value)
        return f"({text}{',' if len(value) == 1 else ''})" if isinstance(value, tuple) else f"[{text}]"
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k!r}: {_short(v)}" for k, v in value.items()) + "}"
    if callable(value) and not isinstance(value, Declared):
        return getattr(value, "__qualname__", type(value).__name__)
    text = repr(value)
    return text if len(text) <= 60 or isinstance(value, Declared) else text[:57] + "..."


def _same(a, b) -> bool:
    try:
        return json.dumps(_token(a), sort_keys=True) == json.dumps(_token(b), sort_keys=True)
    except TypeError:
        return False


class Declared:
    """Base of the classes whose constructor parameters are declared once (see the module)."""

    #: The constructor's parameters, in signature order.
    parameters: tuple[Param, ...] = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        own_init = cls.__dict__.get("__init__")
        declares = "parameters" in cls.__dict__
        if declares:
            names = [p.name for p in cls.parameters]
            if len(set(names)) != len(names):
                raise TypeError(f"{cls.__name__}.parameters names a parameter twice: {names}")
            _register(cls)
        if own_init is None or getattr(own_init, "_declared", False):
            return
        if not declares and any(base.__dict__.get("parameters") for base in cls.__mro__[1:]):
            raise TypeError(f"{cls.__name__} has its own __init__ but no `parameters`: declare them (lattices.declared), "
                            "or its arguments would not reach its fingerprint, repr or rig")
        signature = inspect.signature(own_init)
        if declares:
            given = [n for n, p in signature.parameters.items() if n != "self"]
            if given != [p.name for p in cls.parameters]:
                raise TypeError(f"{cls.__name__}.parameters {[p.name for p in cls.parameters]} must list the "
                                f"constructor's arguments {given} in order")
            for p in cls.parameters:
                default = signature.parameters[p.name].default
                expected = REQUIRED if default is inspect.Parameter.empty else default
                if not _same(expected, p.default):
                    raise TypeError(f"{cls.__name__}: parameter {p.name!r} declares default {p.default!r} but the "
                                    f"constructor's is {expected!r}")
        params = cls.parameters if declares else None

        @functools.wraps(own_init)
        def __init__(self, *args, **kwargs):
            state = self.__dict__
            depth = state.get("_init_depth", 0)
            state["_init_depth"] = depth + 1
            try:
                if params is not None:
                    bound = signature.bind(self, *args, **kwargs)
                    bound.apply_defaults()
                    values = {p.name: p.validate(bound.arguments[p.name]) for p in params}
                    own_init(self, **values)
                    if depth == 0:
                        values = self._canonical_arguments(values)
                        state["_arguments"] = MappingProxyType({k: _copied(v, arrays=True) for k, v in values.items()})
                else:
                    own_init(self, *args, **kwargs)
            finally:
                state["_init_depth"] = depth
            if depth == 0:
                del state["_init_depth"]
                state["_sealed"] = True

        __init__._declared = True
        cls.__init__ = __init__

    # -- immutability ---------------------------------------------------------------------
    def _seal(self) -> None:
        """Refuse attribute assignment from now on (the constructor's end does this for every class)."""
        self.__dict__["_sealed"] = True

    def __setattr__(self, name, value):
        if self.__dict__.get("_sealed"):
            raise AttributeError(f"{type(self).__name__} is immutable; build a new one instead of setting `{name}`")
        object.__setattr__(self, name, value)

    def __delattr__(self, name):
        if self.__dict__.get("_sealed"):
            raise AttributeError(f"{type(self).__name__} is immutable; `{name}` cannot be deleted")
        object.__delattr__(self, name)

    @property
    def _cache(self) -> dict:
        """Values computed on first use (plans, clamped places, frame fields): part of no identity."""
        return self.__dict__.setdefault("_cached_values", {})

    # -- the declaration's products ----------------------------------------------------
    def _canonical_arguments(self, values: dict) -> dict:
        """The arguments to record, once ``__init__`` has run (default: as checked).

        A class whose arguments have several spellings of one value (a count
        for a shape, ``None`` for a default it computes) returns the one it
        built, so that equal objects have equal arguments and fingerprints.
        """
        return values

    def to_params(self) -> dict:
        """The checked constructor arguments: ``type(self).from_params(self.to_params())`` rebuilds ``self``.

        Lists, tuples, dicts and sparse matrices are fresh copies and arrays
        read-only, so editing the result never reaches the object.
        """
        arguments = self.__dict__.get("_arguments")
        if arguments is None:
            raise TypeError(f"{type(self).__name__} does not declare its parameters")
        return {key: _copied(value) for key, value in arguments.items()}

    def __reduce_ex__(self, protocol):
        # Pickle and deepcopy rebuild from the declaration (and so seal again).
        if "_arguments" in self.__dict__:
            return _rebuild, (type(self), self.to_params())
        return super().__reduce_ex__(protocol)

    @classmethod
    def from_params(cls, params: Mapping):
        """Build from ``to_params()``'s dictionary."""
        return cls(**params)

    def identity_digest(self, pose: bool = False) -> str:
        """A digest of the class and its declared arguments (``pose=False``: without the pose ones)."""
        key = ("identity_digest", pose)
        cached = self._cache.get(key)
        if cached is None:
            tokens = {p.name: _token(self.__dict__["_arguments"][p.name]) for p in type(self).parameters
                      if pose or not p.pose} if "_arguments" in self.__dict__ else {"id": id(self)}
            text = json.dumps([type(self).__name__, tokens], sort_keys=True)
            cached = self._cache[key] = hashlib.sha1(text.encode()).hexdigest()[:16]
        return cached

    def __repr__(self) -> str:
        arguments = self.__dict__.get("_arguments")
        if arguments is None:
            return object.__repr__(self)
        shown = [f"{p.name}={_short(arguments[p.name])}" for p in type(self).parameters
                 if p.required or not _same(arguments[p.name], p.default)]
        return f"{type(self).__name__}({', '.join(shown)})"

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        return self is other or ("_arguments" in self.__dict__
                                 and self.identity_digest(pose=True) == other.identity_digest(pose=True))

    def __hash__(self):
        return hash(self.identity_digest(pose=True)) if "_arguments" in self.__dict__ else id(self)
