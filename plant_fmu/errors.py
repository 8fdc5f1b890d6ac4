"""Exceptions raised by swreg.

Every error that swreg raises on purpose derives from :class:`SwregError` and
from the standard exception a Python user would expect (``ValueError`` for bad
values, ``TypeError`` for values of the wrong kind), so ``except ValueError``
keeps working in code that does not know swreg.
"""

import os

__all__ = [
    "SwregError",
    "SpecError",
    "SpecTypeError",
    "DesignError",
    "NotSolvableError",
    "SolverError",
    "LMISizeError",
    "FMUError",
    "SimulationError",
    "OutputError",
    "ConfigError",
    "ParameterTypeError",
    "debug_enabled",
    "exit_status",
]


class SwregError(Exception):
    """Base class of all errors raised by swreg."""


class SpecError(SwregError, ValueError):
    """A switching-system spec (or one of its matrices) is invalid."""


class SpecTypeError(SwregError, TypeError):
    """A field of a spec has the wrong kind (a string where a matrix belongs, ...)."""


class DesignError(SwregError, ValueError):
    """A design file or regulator object is invalid or does not fit its spec."""


class NotSolvableError(SwregError, ValueError):
    """The regulator problem has no solution; ``report`` says which condition failed.

    Parameters
    ----------
    message : str
        What failed, in words.
    report : SolvabilityReport, optional
        The full report behind the verdict.
    """

    def __init__(self, message, report=None):
        super().__init__(message)
        self.report = report


class SolverError(SwregError, ValueError):
    """A convex solver did not return a result that passed the independent check."""


class LMISizeError(SwregError, ValueError):
    """An LMI is too large for the memory of this machine (``force=True`` tries anyway)."""


class FMUError(SwregError, ValueError):
    """Building, loading or stepping an FMU failed."""


class SimulationError(SwregError, ValueError):
    """A simulation or co-simulation could not be run with the given inputs."""


class OutputError(SwregError, ValueError):
    """An output file or folder cannot be written (exists already, folder missing or read-only, ...)."""


class ConfigError(SwregError, ValueError):
    """An option or an environment variable (``SWREG_BLAS_THREADS``, ...) has a value swreg cannot use."""


class ParameterTypeError(SwregError, TypeError):
    """A function of swreg's API was given an argument of the wrong type (the message names the parameter)."""


def debug_enabled():
    """True when ``SWREG_DEBUG`` is set to anything but empty or ``0``.

    Code that turns a foreign exception into a :class:`SwregError` chains the
    cause only then (``raise SwregError(...) from (exc if debug_enabled() else None)``),
    so a user sees one line and a developer sees the cause.
    """
    return os.environ.get("SWREG_DEBUG", "") not in ("", "0")


def exit_status(exc):
    """``(exit code, line)`` that report ``exc`` on the command line (the README's exit codes).

    1 for a problem that has no solution (:class:`NotSolvableError`), 2 for
    bad input (every :class:`SwregError`, an ``OSError``, a ``MemoryError``),
    3 for anything else: an internal error, with the hint to rerun with
    ``SWREG_DEBUG=1``.
    """
    if isinstance(exc, NotSolvableError):
        return 1, f"swreg: {exc}"
    if isinstance(exc, (SwregError, OSError)):
        return 2, f"swreg: error: {exc}"
    if isinstance(exc, MemoryError):
        return 2, "swreg: error: out of memory; use fewer samples or a smaller system"
    return 3, f"swreg: internal error ({type(exc).__name__}): {exc}; rerun with SWREG_DEBUG=1 for details"
