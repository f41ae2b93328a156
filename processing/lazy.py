"""Package exports imported on first use (PEP 562), for the packages' ``__init__``.

``import acquisition.cli`` must not pay for SciPy, OpenCV or Matplotlib when the command
being run needs none of them, and a package ``__init__`` that imported every submodule's
public names eagerly would. With :func:`export_lazily` the public API stays the same
(``from processing import factorize`` works) and each submodule loads when one of its names
is first touched.
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType
from typing import Any, Iterable, Mapping


class _LazyPackage(ModuleType):
    _lazy_where: dict[str, str]
    _lazy_submodules: frozenset[str]

    def __getattr__(self, name: str) -> Any:  # only called for names not yet in the namespace
        if name in self._lazy_submodules:
            return importlib.import_module(f".{name}", self.__name__)
        if name not in self._lazy_where:
            raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")
        return getattr(importlib.import_module(self._lazy_where[name], self.__name__), name)

    def __setattr__(self, name: str, value: Any) -> None:
        # Importing a submodule binds it on its package. Where the package exports a function
        # of the same name (``processing.factorize``), the export must keep winning, as it did
        # when the package imported it eagerly.
        if isinstance(value, ModuleType) and self._lazy_where.get(name, "").lstrip(".") == name:
            return
        super().__setattr__(name, value)

    def __dir__(self) -> list[str]:
        return sorted(set(super().__dir__()) | set(self.__all__))


def export_lazily(package: str, exports: Mapping[str, str], submodules: Iterable[str] = ()) -> None:
    """Make ``package`` export names that load from their submodules on first use.

    Parameters
    ----------
    package : str
        The package's ``__name__`` (call this from its ``__init__``).
    exports : mapping of str to str
        Relative submodule (``".models"``) → the space-separated names it exports.
    submodules : iterable of str
        Submodules reachable as attributes (``processing.models``) without an import.
    """
    module = sys.modules[package]
    where = {name: mod for mod, names in exports.items() for name in names.split()}
    object.__setattr__(module, "_lazy_where", where)
    object.__setattr__(module, "_lazy_submodules", frozenset(submodules))
    object.__setattr__(module, "__all__", sorted(module._lazy_submodules | where.keys()))
    module.__class__ = _LazyPackage
