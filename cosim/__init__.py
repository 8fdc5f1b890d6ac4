"""swreg, co-simulation side: the numpy reference simulation, the fmpy master,
the paper's experiment, plots and the ``swreg`` command line.

The public API is re-exported here by name.
"""

from .numpy_sim import simulate_closed_loop
from .results import Results, read_csv

__all__ = ["simulate_closed_loop", "Results", "read_csv"]
