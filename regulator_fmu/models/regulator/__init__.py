"""The regulator FMU: its interface, its equations' data, and the export."""

from pathlib import Path

import numpy as np

from plant_fmu.validate import as_vector
from plant_fmu.fmi import DEFAULT_BACKEND, DEFAULT_FMI_VERSION, FMUModel, InterfaceBuilder, export_fmu

__all__ = ["build_regulator_fmu", "regulator_fmu_data", "regulator_interface", "regulator_model"]

C_SOURCE = Path(__file__).resolve().with_name("regulator.c")
SLAVE = Path(__file__).resolve().with_name("slave.py")


def _stop_time(design):
    spec = design.spec
    samples = spec.experiment.samples if spec is not None and spec.experiment is not None \
        and spec.experiment.samples else 100
    return samples * design.sampling_time


def regulator_interface(design, xr0, stop_time):
    """The regulator FMU's variables, dependencies and default experiment (one declaration for every backend).

    Inputs ``e[1..p]`` (Real), ``sigma`` (Integer, discrete); parameter
    ``sigma_when_unset``; outputs ``u[1..m]``; parameters ``xr0[1..nr]``;
    calculated parameter ``Ts``.  ``u`` depends directly on ``sigma`` and,
    where some ``K_i`` is nonzero, on ``e``.
    """
    b = InterfaceBuilder("regulator", "swreg_regulator",
                         "Switching regulator synthesized by swreg (geometric approach, quadratic stability)")
    es = b.add("e", design.p, causality="input", variability="continuous", start=0.0,
               description="error input {j} (reference minus output), held over each step")
    b.add_mode_input(design.n_modes)
    us = b.add("u", design.m, causality="output", variability="discrete", initial="calculated",
               description="control output {j} at the current sample")
    xrs = b.add("xr0", design.nr, causality="parameter", variability="fixed", initial="exact", start=list(xr0),
                description="initial regulator state {j}")
    b.add("Ts", causality="calculatedParameter", variability="fixed", initial="calculated",
          description="sampling time in seconds (fixed by the design)")
    feedthrough = es if any(np.any(K) for K in design.K) else []
    for name in us:
        b.outputs[name] = ["sigma"] + feedthrough
        b.initial_unknowns[name] = ["sigma", "sigma_when_unset"] + feedthrough + xrs
    b.initial_unknowns["Ts"] = []
    return b.build((0.0, stop_time, design.sampling_time))


def regulator_fmu_data(design, xr0=None, stop_time=None):
    """The data of the regulator FMU (matrices, default initial state, stop time), as JSON-able dict."""
    xr0 = np.zeros(design.nr) if xr0 is None else as_vector(xr0, "xr0", size=design.nr)
    stop_time = _stop_time(design) if stop_time is None else float(stop_time)
    modes = [{k: getattr(design, k)[i].tolist() for k in ("N", "M", "L", "K")} for i in range(design.n_modes)]
    return {"format": "swreg-regulator-fmu", "version": 1, "Ts": design.sampling_time, "modes": modes,
            "xr0": xr0.tolist(), "stop_time": float(stop_time)}


def regulator_model(design, xr0=None, stop_time=None):
    """The regulator as an :class:`~plant_fmu.fmi.FMUModel`, ready for any backend."""
    data = regulator_fmu_data(design, xr0, stop_time)
    itf = regulator_interface(design, data["xr0"], data["stop_time"])
    arrays = {f"swreg_{k}": [x for i in range(design.n_modes) for x in np.asarray(getattr(design, k)[i]).ravel()]
              for k in ("N", "M", "L", "K")}
    return FMUModel(interface=itf, model_identifier="swreg_regulator", c_source=C_SOURCE,
                    defines={"N_MODES": design.n_modes, "NR": design.nr, "NU": design.m, "NP": design.p},
                    arrays=arrays, state_size=design.nr, slave_source=SLAVE, slave_data=data)


def build_regulator_fmu(design, dest, xr0=None, overwrite=False, stop_time=None, backend=DEFAULT_BACKEND,
                        fmi_version=DEFAULT_FMI_VERSION, platforms=None):
    """Export a regulator design as ``regulator.fmu``.

    Parameters
    ----------
    design : Design
    dest : path
        File to write (``.fmu``); an existing file is kept unless ``overwrite``.
    xr0 : array_like, optional
        Default of the parameters ``xr0[..]`` (zeros).
    stop_time : float, optional
        Stop time of the DefaultExperiment (the spec's experiment length, else 100 samples).
    backend : {"native", "pythonfmu"}
        Generated C (default) or pythonfmu.
    fmi_version : {2, 3}
        FMI 2.0 (default) or FMI 3.0 Co-Simulation with Event Mode (native backend only).
    platforms : None, str or sequence of str
        Native backend: the binaries' platforms, ``"all"`` (default), ``"host"`` or FMI 3.0
        platform tuples (see :func:`plant_fmu.fmi.export_fmu`).

    Notes
    -----
    The variables are declared once in :func:`regulator_interface`.
    """
    return export_fmu(regulator_model(design, xr0, stop_time), dest, backend=backend, overwrite=overwrite,
                      fmi_version=fmi_version, platforms=platforms)
