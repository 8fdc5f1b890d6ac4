"""One model ready for export: its interface and what each backend needs of it."""

from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["FMUModel"]


@dataclass(frozen=True, eq=False)
class FMUModel:
    """Everything a backend needs to export one FMU.

    Attributes
    ----------
    interface : Interface
        The variables, dependencies and default experiment (one declaration for every backend).
    model_identifier : str
        Base name of the binary (the pythonfmu backend appends swreg's version).
    c_source : Path
        Native backend: the model file with the equations (``plant.c``, ...).
    defines : dict
        Native backend: extra ``#define`` lines of ``model_config.h`` (sizes such as ``NX``).
    arrays : dict
        Native backend: name -> flat sequence of numbers, written to ``model_data.c``
        as ``const double`` (``const int`` for the names in ``int_arrays``).
    state_size : int
        Native backend: doubles of internal state.
    slave_source : Path
        pythonfmu backend: the slave module with the equations.
    slave_data : dict
        pythonfmu backend: JSON-able data the slave reads from its resources.
    int_arrays : tuple of str
    """

    interface: object
    model_identifier: str
    c_source: Path
    defines: dict
    arrays: dict
    state_size: int
    slave_source: Path
    slave_data: dict
    int_arrays: tuple = field(default=())
