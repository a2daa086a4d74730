"""Lazy package attributes (PEP 562): submodules and named objects load on first use."""

from __future__ import annotations

import importlib

__all__ = ["lazy_attributes"]


def lazy_attributes(package: str, names: dict | None = None, submodules=None):
    """``(__getattr__, __dir__)`` for a package whose attributes load on first use.

    ``names`` maps an attribute to the submodule (relative to ``package``) that
    defines it; ``submodules`` lists the submodules reached as attributes (``None``:
    any submodule of the package). A name found is stored in the package's
    namespace, so later lookups skip the hook. An unknown name raises
    :class:`AttributeError` as a plain module would.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    names : dict, optional
        Attribute name -> defining submodule, e.g. ``{"AvisModel": "core.model"}``.
    submodules : iterable of str, optional
        The submodules reached as attributes (default: any).
    """
    names = dict(names or {})
    subs = None if submodules is None else tuple(submodules)

    def __getattr__(name):
        module = importlib.import_module(package)
        if name in names:
            value = getattr(importlib.import_module(f".{names[name]}", package), name)
            setattr(module, name, value)          # later lookups skip this function
            return value
        if subs is None or name in subs:
            try:
                return importlib.import_module(f"{package}.{name}")
            except ModuleNotFoundError as exc:
                if exc.name != f"{package}.{name}":
                    raise                         # a missing dependency, not this name
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        module = importlib.import_module(package)
        return sorted(set(vars(module)) | set(names) | set(subs or ()))

    return __getattr__, __dir__
