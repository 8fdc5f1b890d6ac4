"""swreg, plant side: switching-system specs and the plant + exosystem FMU.

The public API is re-exported here by name.
"""

from .exceptions import (
    DesignError,
    FMUError,
    NotSolvableError,
    SimulationError,
    SolverError,
    SpecError,
    SpecTypeError,
    SwregError,
)
from .spec import (
    Experiment,
    Mode,
    SwitchingSystem,
    default_spec,
    load_spec,
    parse_sigma,
    schedule_to_sigma,
    spec_from_dict,
)

__version__ = "0.2.0"

__all__ = [
    "Experiment",
    "Mode",
    "SwitchingSystem",
    "default_spec",
    "load_spec",
    "parse_sigma",
    "schedule_to_sigma",
    "spec_from_dict",
    "SwregError",
    "SpecError",
    "SpecTypeError",
    "DesignError",
    "NotSolvableError",
    "SolverError",
    "FMUError",
    "SimulationError",
]
