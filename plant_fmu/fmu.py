"""The plant + exosystem FMU (FMI 2.0 co-simulation, pythonfmu)."""

from pathlib import Path

from ._checks import as_vector
from .fmu_build import build_fmu

__all__ = ["build_plant_fmu", "plant_fmu_data"]

SLAVE = Path(__file__).with_name("swreg_plant_slave.py")
DATA_NAME = "swreg_plant_data.json"


def _stop_time(spec):
    ex = spec.experiment
    return (ex.samples if ex is not None and ex.samples else 100) * spec.sampling_time


def plant_fmu_data(spec, x0=None, xg0=None, stop_time=None):
    """The resource data of the plant FMU (matrices, default initial states, stop time)."""
    x0, xg0, _ = spec.initial_state(x0, xg0)
    stop_time = _stop_time(spec) if stop_time is None else float(stop_time)
    modes = [{k: getattr(mo, k).tolist() for k in ("A", "B", "C", "Ag", "Eg", "D")} for mo in spec.modes]
    return {"format": "swreg-plant-fmu", "version": 1, "name": spec.name, "Ts": spec.sampling_time,
            "modes": modes, "x0": x0.tolist(), "xg0": xg0.tolist(), "stop_time": stop_time}


def build_plant_fmu(spec, dest, x0=None, xg0=None, overwrite=False, stop_time=None):
    """Export the switching plant with its exosystem as ``plant.fmu``.

    Parameters
    ----------
    spec : SwitchingSystem
    dest : path
        File to write (``.fmu``); an existing file is kept unless ``overwrite``.
    x0, xg0 : array_like, optional
        Default values of the parameters ``x0[..]`` and ``xg0[..]`` (the spec's
        experiment or documented defaults otherwise).
    stop_time : float, optional
        Stop time of the DefaultExperiment (the spec's experiment length, else 100 samples).

    Returns
    -------
    pathlib.Path

    Notes
    -----
    Variables: inputs ``u[1..m]`` (Real), ``sigma`` (Integer, discrete);
    outputs ``e[1..p]``, ``y[1..p]``, ``r[1..p]``; parameters ``x0[1..n]``,
    ``xg0[1..ng]``, ``sigma_when_unset`` (Integer, default 0: a ``sigma`` of 0 is
    an error; a mode: used while ``sigma`` is 0); calculated parameter ``Ts``.  Every output depends on
    ``sigma`` directly (the output at ``t_k`` uses ``sigma(k)``) and on no
    ``u`` (no feedthrough).
    """
    n, p, ng = spec.n, spec.p, spec.ng
    if x0 is not None:
        x0 = as_vector(x0, "x0", size=n)
    if xg0 is not None:
        xg0 = as_vector(xg0, "xg0", size=ng)
    data = plant_fmu_data(spec, x0, xg0, stop_time)
    xs = [f"x0[{j + 1}]" for j in range(n)]
    xgs = [f"xg0[{j + 1}]" for j in range(ng)]
    outputs, initial = {}, {}
    for j in range(1, p + 1):
        outputs[f"e[{j}]"] = outputs[f"y[{j}]"] = outputs[f"r[{j}]"] = ["sigma"]
        initial[f"e[{j}]"] = ["sigma", "sigma_when_unset"] + xs + xgs
        initial[f"y[{j}]"] = ["sigma", "sigma_when_unset"] + xs
        initial[f"r[{j}]"] = ["sigma", "sigma_when_unset"] + xgs
    initial["Ts"] = []
    return build_fmu(SLAVE, data, DATA_NAME, dest, outputs, initial, overwrite)
