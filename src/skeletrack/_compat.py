"""Old public names that moved, kept working for one version with a DeprecationWarning.

Each shim names its new home; CHANGELOG.md lists them all. The target is imported when the shim
is called, so that a module keeps importing only the stages before it.
"""

from __future__ import annotations

import importlib
import warnings

#: The version that removes the shims.
REMOVED_IN = "0.2"


def warn_moved(old: str, new: str, stacklevel: int = 3) -> None:
    """Warn that ``old`` is deprecated in favour of ``new`` (both dotted names)."""
    warnings.warn(f"{old} is deprecated and will be removed in skeletrack {REMOVED_IN}: use {new}",
                  DeprecationWarning, stacklevel=stacklevel)


def moved(old: str, new: str):
    """A function named like ``old`` that warns, then calls ``new`` (``"package.module.name"``)
    with the same arguments."""
    module, _, name = new.rpartition(".")

    def shim(*args, **kwargs):
        warn_moved(old, new)
        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    shim.__name__ = shim.__qualname__ = old.rpartition(".")[2]
    shim.__doc__ = f"Deprecated alias of :func:`{new}` (removed in {REMOVED_IN})."
    return shim


def deprecated_names(module: str, moved_to: dict[str, str]):
    """A module ``__getattr__`` that serves the names in ``moved_to`` from their new homes, with a
    DeprecationWarning (``from module import old_name`` warns once per import)."""

    def __getattr__(name: str):
        new = moved_to.get(name)
        if new is None:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        warn_moved(f"{module}.{name}", new)
        home, _, attr = new.rpartition(".")
        return getattr(importlib.import_module(home), attr)

    return __getattr__


class LazyModule:
    """A module imported on first attribute access: ``gtsam = LazyModule("gtsam")`` at the top of a
    module that needs GTSAM only when it builds a graph (its import takes a tenth of a second)."""

    def __init__(self, name: str):
        self.__name = name
        self.__module = None

    def __getattr__(self, attr: str):
        if self.__module is None:
            self.__module = importlib.import_module(self.__name)
        value = getattr(self.__module, attr)
        object.__setattr__(self, attr, value)  # later look-ups find it without this call
        return value

    def __repr__(self) -> str:
        return f"<lazy module {self.__name!r}{' (imported)' if self.__module is not None else ''}>"
