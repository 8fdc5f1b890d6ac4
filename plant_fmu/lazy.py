"""Names re-exported by a package and loaded on first use: :func:`lazy_exports`, the one loader of swreg's packages.

``plant_fmu``, ``regulator_fmu``, ``cosim`` and ``cosim.campaign`` publish their API by name from an export
table, so that importing the package costs nothing (no numpy, fmpy or cvxpy) until a name is used.  This
module imports nothing but :mod:`importlib`.
"""

import importlib

__all__ = ["lazy_exports"]

#: the first parts of a table entry that name a module absolutely (the others are relative to the package)
_PACKAGES = ("plant_fmu", "regulator_fmu", "cosim")


def lazy_exports(namespace, exports):
    """The ``(__getattr__, __dir__)`` of a package that loads the names of ``exports`` on first use.

    Parameters
    ----------
    namespace : dict
        The package's ``globals()``; a name, once loaded, is stored there (the next use is a plain lookup).
    exports : mapping of str to str or None
        Name -> the module that defines it: relative to the package (``"spec"``, ``"models.plant"``), or
        absolute when it starts with one of swreg's packages (``"plant_fmu.errors"``).  ``None``: the name
        is the package's submodule of that name.

    Returns
    -------
    (callable, callable)
        The module-level ``__getattr__`` and ``__dir__`` (:pep:`562`).
    """
    package = namespace["__name__"]

    def __getattr__(name):
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = exports[name]
        if module is None:
            value = importlib.import_module(f"{package}.{name}")
        else:
            path = module if module.split(".")[0] in _PACKAGES else f"{package}.{module}"
            value = getattr(importlib.import_module(path), name)
        namespace[name] = value
        return value

    def __dir__():
        return sorted(set(namespace) | set(namespace.get("__all__", ())))

    return __getattr__, __dir__
