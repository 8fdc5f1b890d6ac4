"""swreg's RUN LAYER (over :mod:`regulator_fmu` and :mod:`plant_fmu`): simulate, co-simulate, campaigns,
and the ``swreg`` command.

Four sub-packages and the application beside them:

- :mod:`cosim.reference`: the numpy models of the loop, the independent oracle (no FMUs);
- :mod:`cosim.master`: swreg's fmpy master (FMI 2.0 and 3.0 as sibling instance classes);
- :mod:`cosim.interop`: other importers and formats (SSP, libcosim, C hosts);
- :mod:`cosim.campaign`: robustness campaigns (batched, Dask scale-out, worst-case search);
- the application: :mod:`cosim.workflows` (``reproduce``, ``export_fmus``), :mod:`cosim.cli`,
  :mod:`cosim.plots`, :mod:`cosim.results`, :mod:`cosim.doctor`.

The public API is re-exported here by name, loaded on first use (so that
``swreg --help`` starts without numpy, fmpy or cvxpy).
"""

from plant_fmu.lazy import lazy_exports

_EXPORTS = {"simulate_closed_loop": "reference.loop", "Results": "results", "read_csv": "results",
            # the errors the run layer raises, from the one error tree in the base layer
            **{name: "plant_fmu.errors" for name in ("SwregError", "FMUError", "SimulationError", "OutputError",
                                                      "ConfigError", "ParameterTypeError")}}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
