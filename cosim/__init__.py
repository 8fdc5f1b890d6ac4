"""swreg, co-simulation side: the numpy reference simulation, the fmpy master,
the paper's experiment, plots and the ``swreg`` command line.

The public API is re-exported here by name, loaded on first use (so that
``swreg --help`` starts without numpy, fmpy or cvxpy).
"""

import importlib

_EXPORTS = {"simulate_closed_loop": "numpy_sim", "Results": "results", "read_csv": "results"}

__all__ = list(_EXPORTS)


def __getattr__(name):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
