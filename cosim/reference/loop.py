"""A plain numpy simulation of plant + exosystem + regulator, the reference for co-simulation.

At sample ``k`` (``t_k = t0 + k T_s``, mode ``i = sigma(k)``):

    e(k)    = Eg_i xg(k) - C_i x(k),   y(k) = C_i x(k),   r(k) = Eg_i xg(k)
    u(k)    = L_i x_r(k) + K_i e(k)
    x(k+1)  = A_i x(k) + B_i u(k) + D_i xg(k)
    xg(k+1) = Ag_i xg(k)
    x_r(k+1) = N_i x_r(k) + M_i e(k)
"""

import numpy as np

from plant_fmu.errors import SimulationError
from plant_fmu.signals import as_sigma

from cosim.results import Results

__all__ = ["simulate_closed_loop"]


def simulate_closed_loop(spec, design, sigma=None, x0=None, xg0=None, xr0=None, t0=0.0):
    """Simulate the closed loop in numpy.

    Parameters
    ----------
    spec : SwitchingSystem
    design : Design
    sigma : sequence of int, optional
        Mode per sample; the spec's experiment signal when omitted.
    x0, xg0, xr0 : array_like, optional
        Initial states (defaults: see :meth:`SwitchingSystem.initial_state`).
    t0 : float
        Time of sample 0.

    Returns
    -------
    Results
    """
    design.check_against(spec)
    if sigma is None:
        if spec.experiment is None or spec.experiment.sigma is None:
            raise SimulationError("no switching signal: give sigma or a spec with an experiment")
        sigma = spec.experiment.sigma
    sigma = as_sigma(sigma, spec.n_modes)
    x, xg, xr = spec.initial_state(x0, xg0, xr0, nr=design.nr)
    x, xg, xr = x.copy(), xg.copy(), xr.copy()
    K = sigma.shape[0]
    p, m = spec.p, spec.m
    time = np.empty(K)
    e_out, y_out, r_out, u_out = np.empty((K, p)), np.empty((K, p)), np.empty((K, p)), np.empty((K, m))
    h = spec.sampling_time
    for k in range(K):
        i = int(sigma[k]) - 1
        mo = spec.modes[i]
        time[k] = t0 + k * h
        y = mo.C @ x
        r = mo.Eg @ xg
        e = r - y
        u = design.L[i] @ xr + design.K[i] @ e
        e_out[k], y_out[k], r_out[k], u_out[k] = e, y, r, u
        x, xg, xr = mo.A @ x + mo.B @ u + mo.D @ xg, mo.Ag @ xg, design.N[i] @ xr + design.M[i] @ e
    return Results(time=time, sigma=sigma.copy(), e=e_out, y=y_out, r=r_out, u=u_out)
