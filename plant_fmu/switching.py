"""The switching-signal FMU: sigma(k) from a per-sample table, as an FMI 2.0 co-simulation FMU."""

from pathlib import Path

import numpy as np

from .exceptions import SpecError
from .fmu_build import build_fmu
from .spec import parse_sigma

__all__ = ["build_switching_fmu"]

SLAVE = Path(__file__).with_name("swreg_switching_slave.py")
DATA_NAME = "swreg_switching_data.json"


def build_switching_fmu(sigma, sampling_time, dest, n_modes=None, overwrite=False):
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
    """
    if isinstance(sigma, dict):
        samples = sigma.get("samples")
        sigma = parse_sigma({k: v for k, v in sigma.items() if k != "samples"}, n_modes, samples)
    else:
        sigma = parse_sigma(list(np.asarray(sigma).tolist()), n_modes)
    if not (np.isfinite(sampling_time) and sampling_time > 0):
        raise SpecError(f"sampling time must be a positive number of seconds; got {sampling_time!r}")
    data = {"format": "swreg-switching-fmu", "version": 1, "Ts": float(sampling_time), "sigma": sigma.tolist()}
    return build_fmu(SLAVE, data, DATA_NAME, dest, outputs={"sigma": []},
                     initial_unknowns={"sigma": [], "samples": [], "Ts": []}, overwrite=overwrite)
