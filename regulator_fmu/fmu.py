"""The regulator FMU (FMI 2.0 co-simulation, pythonfmu)."""

from pathlib import Path

import numpy as np

from plant_fmu._checks import as_vector
from plant_fmu.fmu_build import build_fmu

__all__ = ["build_regulator_fmu", "regulator_fmu_data"]

SLAVE = Path(__file__).with_name("swreg_regulator_slave.py")
DATA_NAME = "swreg_regulator_data.json"


def regulator_fmu_data(design, xr0=None, stop_time=None):
    """The resource data of the regulator FMU."""
    xr0 = np.zeros(design.nr) if xr0 is None else as_vector(xr0, "xr0", size=design.nr)
    if stop_time is None:
        spec = design.spec
        samples = spec.experiment.samples if spec is not None and spec.experiment is not None \
            and spec.experiment.samples else 100
        stop_time = samples * design.sampling_time
    modes = [{k: getattr(design, k)[i].tolist() for k in ("N", "M", "L", "K")} for i in range(design.n_modes)]
    return {"format": "swreg-regulator-fmu", "version": 1, "Ts": design.sampling_time, "modes": modes,
            "xr0": xr0.tolist(), "stop_time": float(stop_time)}


def build_regulator_fmu(design, dest, xr0=None, overwrite=False, stop_time=None):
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

    Notes
    -----
    Variables: inputs ``e[1..p]`` (Real), ``sigma`` (Integer, discrete);
    outputs ``u[1..m]``; parameters ``xr0[1..nr]``, ``sigma_when_unset`` (as in
    the plant FMU); calculated parameter ``Ts``.  ``u`` depends directly on ``sigma`` and, where some ``K_i`` is
    nonzero, on ``e``.
    """
    data = regulator_fmu_data(design, xr0, stop_time)
    feedthrough = any(np.any(K) for K in design.K)
    es = [f"e[{j + 1}]" for j in range(design.p)] if feedthrough else []
    xrs = [f"xr0[{j + 1}]" for j in range(design.nr)]
    outputs = {f"u[{j + 1}]": ["sigma"] + es for j in range(design.m)}
    initial = {f"u[{j + 1}]": ["sigma", "sigma_when_unset"] + es + xrs for j in range(design.m)}
    initial["Ts"] = []
    return build_fmu(SLAVE, data, DATA_NAME, dest, outputs, initial, overwrite)
