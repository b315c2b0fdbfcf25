"""Pluggable lattice back-ends and their registry.

Each back-end is one class in this package, registered under a name with
`register`.  `available_backends()` returns the registry (name -> class, in the
order of the design table) and `create(name, **params)` builds one.  Every
back-end class has ``around(points, controls=None, padding=0.05,
**constructor_options)``, which builds a lattice enclosing a point set (an
array, a `lattices.Mesh`, a pyvista dataset or a trimesh); experiments and the
contract test suite run every back-end through it.  Names are lower-case words
joined by underscores, like every choice string.
"""

from __future__ import annotations

import re
from types import MappingProxyType

from ..errors import UnknownNameError

__all__ = ["register", "available_backends", "create"]

_REGISTRY: dict[str, type] = {}


def register(name: str):
    """Class decorator: register a back-end under ``name`` (lower-case words joined by underscores)."""
    if not re.fullmatch(r"[a-z][a-z0-9]*(_[a-z0-9]+)*", name):
        raise ValueError(f"back-end name {name!r} must be lower-case words joined by underscores")

    def decorate(cls):
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"back-end name {name!r} is already registered to {_REGISTRY[name].__name__}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls
    return decorate


def available_backends() -> MappingProxyType:
    """The registered back-ends: a read-only ordered mapping from name to class.

    Named so that ``lattices.backends`` stays this subpackage.

    Examples
    --------
    >>> import lattices
    >>> list(lattices.available_backends())
    ['parallelepiped', 'extended', 'tetrahedral', 'catmull_clark', 'dirichlet']
    """
    return MappingProxyType(dict(_REGISTRY))


def create(name: str, **params):
    """Build the back-end registered as ``name`` with ``params``.

    Raises
    ------
    UnknownNameError
        If ``name`` is not registered; the message lists the valid names.
    """
    if name not in _REGISTRY:
        raise UnknownNameError(f"`name` must be one of {', '.join(repr(k) for k in _REGISTRY)}; got {name!r}")
    return _REGISTRY[name](**params)


# Registration order is the order of the design table.
from . import parallelepiped  # noqa: E402,F401
from . import extended  # noqa: E402,F401
from . import tetrahedral  # noqa: E402,F401
from . import catmull_clark  # noqa: E402,F401
from . import dirichlet  # noqa: E402,F401
