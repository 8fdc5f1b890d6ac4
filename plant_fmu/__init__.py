"""swreg's BASE LAYER: switching-system specs, signals, errors, files, the FMU toolkit, the plant-side FMUs.

Everything the design layer (:mod:`regulator_fmu`) and the run layer (:mod:`cosim`) share lives here,
and nothing here imports them:

- :mod:`plant_fmu.spec`, :mod:`plant_fmu.signals`: switching systems and switching signals;
- :mod:`plant_fmu.errors`: the one error tree of swreg; :mod:`plant_fmu.validate`: input checks;
- :mod:`plant_fmu.files`: the only way swreg writes a user's files (checked first, staged, atomic);
- :mod:`plant_fmu.fmi`: the model-agnostic FMU toolkit (interfaces as data, native C and pythonfmu backends);
- :mod:`plant_fmu.models`: the plant and switching FMUs, one folder per model.

The public API is re-exported here by name and loaded on first use, so that ``import plant_fmu`` (and
``plant_fmu.__version__``) costs no numpy.
"""

from .lazy import lazy_exports

#: swreg's version: the one place it is written (pyproject.toml, ``swreg --version``, campaign files and
#: every FMU's generationTool read it from here)
__version__ = "0.3.1"

_ERRORS = ("SwregError", "SpecError", "SpecTypeError", "DesignError", "NotSolvableError", "SolverError",
           "LMISizeError", "FMUError", "SimulationError", "OutputError", "ConfigError",
           "ParameterTypeError")
_EXPORTS = {
    **{name: "errors" for name in _ERRORS},
    **{name: "spec" for name in ("Experiment", "Mode", "SwitchingSystem", "default_spec", "load_spec",
                                  "parse_sigma", "schedule_to_sigma", "spec_from_dict")},
    "as_sigma": "signals",
    "build_plant_fmu": "models.plant",
    "build_switching_fmu": "models.switching",
}

__all__ = ["__version__", *_EXPORTS]

__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
