"""The switching-signal FMU: sigma(k) from a per-sample table."""

from pathlib import Path

import numpy as np

from plant_fmu.errors import SpecError
from plant_fmu.fmi import DEFAULT_BACKEND, DEFAULT_FMI_VERSION, FMUModel, InterfaceBuilder, export_fmu
from plant_fmu.signals import as_sigma

__all__ = ["build_switching_fmu", "switching_interface", "switching_model"]

C_SOURCE = Path(__file__).resolve().with_name("switching.c")
SLAVE = Path(__file__).resolve().with_name("slave.py")


def switching_interface(samples, sampling_time):
    """The switching FMU's variables (one declaration for every backend).

    Output ``sigma`` (Integer, discrete); calculated parameters ``samples``
    (length of the table) and ``Ts``.
    """
    b = InterfaceBuilder("switching", "swreg_switching",
                         "Piecewise-constant switching signal sigma(k) from a per-sample table (swreg)")
    b.add("sigma", type="Integer", causality="output", variability="discrete", initial="calculated",
          description="active mode at the current sample")
    b.add("samples", type="Integer", causality="calculatedParameter", variability="fixed", initial="calculated",
          description="length of the switching table (the last mode is held after it)")
    b.add("Ts", causality="calculatedParameter", variability="fixed", initial="calculated",
          description="sampling time in seconds")
    b.outputs["sigma"] = []
    b.initial_unknowns.update({"sigma": [], "samples": [], "Ts": []})
    return b.build((0.0, samples * sampling_time, sampling_time))


def switching_model(sigma, sampling_time):
    """The switching signal (per-sample modes) as an :class:`~plant_fmu.fmi.FMUModel`."""
    sigma = [int(s) for s in sigma]
    data = {"format": "swreg-switching-fmu", "version": 1, "Ts": float(sampling_time), "sigma": sigma}
    return FMUModel(interface=switching_interface(len(sigma), float(sampling_time)),
                    model_identifier="swreg_switching", c_source=C_SOURCE, defines={"N_TABLE": len(sigma)},
                    arrays={"swreg_table": sigma}, state_size=1, slave_source=SLAVE, slave_data=data,
                    int_arrays=("swreg_table",))


def build_switching_fmu(sigma, sampling_time, dest, n_modes=None, overwrite=False, backend=DEFAULT_BACKEND,
                        fmi_version=DEFAULT_FMI_VERSION, platforms=None):
    """Export a switching signal as ``switching.fmu`` (Integer output ``sigma``).

    Parameters
    ----------
    sigma : sequence of int or dict
        Mode per sample, or ``{"schedule": [[k0, mode], ...]}`` with ``samples``.
    sampling_time : float
        Seconds per sample.
    dest : path
        The ``.fmu`` file; an existing one is kept unless ``overwrite``.
    n_modes : int, optional
        Check the modes against ``1..n_modes``.
    backend : {"native", "pythonfmu"}
    fmi_version : {2, 3}
        FMI 2.0 (default) or FMI 3.0 Co-Simulation with Event Mode (native backend only).
    platforms : None, str or sequence of str
        Native backend: the binaries' platforms, ``"all"`` (default), ``"host"`` or FMI 3.0
        platform tuples (see :func:`plant_fmu.fmi.export_fmu`).
    """
    sigma = as_sigma(sigma, n_modes)
    if not (np.isfinite(sampling_time) and sampling_time > 0):
        raise SpecError(f"sampling time must be a positive number of seconds; got {sampling_time!r}")
    return export_fmu(switching_model(sigma.tolist(), sampling_time), dest, backend=backend, overwrite=overwrite,
                      fmi_version=fmi_version, platforms=platforms)
