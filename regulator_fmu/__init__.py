"""swreg, regulator side: geometric subspaces, solvability, LMIs, synthesis,
verification and the regulator FMU.

The public API is re-exported here by name; :mod:`regulator_fmu.subspaces`
holds the subspace toolkit.  The names are loaded on first use, so importing
the package (or :mod:`regulator_fmu.design`) does not import cvxpy: only the
commands that solve an LMI pay for it.
"""

import importlib
import sys
import types

_EXPORTS = {
    "subspaces": None,
    "sdp": None,
    "lyapunov_rate": "certificates",
    "common_lyapunov_margins": "certificates",
    "Design": "design",
    "design_from_dict": "design",
    "load_design": "design",
    "DecayRateWarning": "lmi",
    "GainResult": "lmi",
    "LMIOptions": "lmi",
    "output_injection_gains": "lmi",
    "state_feedback_gains": "lmi",
    "Condition": "solvability",
    "RegulatorEquations": "solvability",
    "SolvabilityReport": "solvability",
    "check_solvability": "solvability",
    "solve_regulator_equations": "solvability",
    "SynthesisOptions": "synthesis",
    "synthesize": "synthesis",
    "Verification": "verify",
    "closed_loop_matrices": "verify",
    "find_common_lyapunov": "verify",
    "find_switched_lyapunov": "verify",
    "structured_certificate": "verify",
    "jsr_lower_bound": "verify",
    "verify": "verify",
}

__all__ = list(_EXPORTS)


def __getattr__(name):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = _EXPORTS[name]
    if module is None:
        value = importlib.import_module(f"{__name__}.{name}")
    else:
        value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


class _Package(types.ModuleType):
    """Keeps a function that shares its submodule's name (``verify``) when the submodule is imported.

    Importing ``regulator_fmu.verify`` binds the package attribute ``verify``
    to the submodule; the eager ``from .verify import verify`` used to rebind
    it to the function, and this does the same for the lazy imports.
    """

    def __setattr__(self, name, value):
        if isinstance(value, types.ModuleType) and _EXPORTS.get(name) == name:
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __dir__():
    return sorted(set(globals()) | set(__all__))
