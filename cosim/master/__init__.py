"""swreg's fmpy master: plant.fmu + regulator.fmu, FMI 2.0 or FMI 3.0, in the paper's loop or Jacobi.

:func:`cosimulate` is the entry point and doubles as a test harness for any
FMU pair with swreg's variable names.
"""

from .fmi2 import COUPLINGS, ExactCouplingWarning, FMUInstance, cosimulate, indexed_count, is_swreg_fmu, switching_table

__all__ = ["cosimulate", "FMUInstance", "indexed_count", "COUPLINGS", "ExactCouplingWarning", "is_swreg_fmu",
           "switching_table"]
