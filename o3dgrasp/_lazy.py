"""Lazily imported names for a package's ``__init__``: ``o3dgrasp --help`` stays instant.

A package lists where each public name lives; the name is imported on first use and then
kept in the package's namespace::

    __getattr__, __dir__ = lazy_names(globals(), {"Part": "part"}, __all__)
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping

__all__ = ["lazy_names"]


def lazy_names(
    namespace: dict, where: Mapping[str, str], public: Iterable[str]
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of a package whose names live in submodules.

    Parameters
    ----------
    namespace : dict
        The package's ``globals()``.
    where : mapping of str to str
        Public name -> the submodule (relative to the package) that defines it.
    public : iterable of str
        The package's ``__all__``.
    """
    package = namespace["__name__"]
    names = sorted(public)

    def __getattr__(name: str):
        if name in where:
            value = getattr(importlib.import_module(f".{where[name]}", package), name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return names

    return __getattr__, __dir__
