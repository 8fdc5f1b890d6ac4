"""Numpy models of how other couplings transfer values around swreg's closed loop.

They are independent of the FMUs and of the master (numpy only), and each is
checked against the engine it models to 1e-12 in the tests.

:func:`jacobi_transfer_model`
    The conforming order of an FMI 2.0 master and of an FMI 3.0 importer that
    does not use Event Mode: every output is read right after a step (the
    initial values are exchanged in Initialization Mode) and transferred before
    the next one, so the value an output has at ``t_k`` is computed while the
    FMU's inputs still hold the values of step ``k-1``.  For swreg's FMUs,
    whose outputs use the current ``sigma`` (the paper's semantics): at a
    switching instant ``k`` the regulator's ``u(k)`` reaches the plant computed
    with the previous mode, ``u(k) = L_σ(k-1) x_r(k) + K_σ(k-1) e(k-1)``, and
    the plant's ``e(k)`` with ``C_σ(k-1)``, ``Eg_σ(k-1)``; the new ``σ(k)``
    arrives in the same transfer and governs the step from ``t_k``.  Between
    switches it equals the paper's loop.  libcosim, ``cosimulate(...,
    coupling="jacobi")`` (FMI 2.0 and FMI 3.0) and, with ``zero_start``,
    fmpy's SSP engine transfer so.

:func:`step_mode_open_loop`
    One FMU driven by an input table in Step Mode only (fmpy's
    ``simulate_fmu`` on an FMI 3.0 plant): the outputs recorded at ``t_k`` are
    those of the inputs held over the step from ``t_{k-1}``.
"""

import numpy as np

from plant_fmu.signals import as_sigma

from cosim.results import Results

__all__ = ["jacobi_transfer_model", "libcosim_transfer_model", "step_mode_open_loop"]


def jacobi_transfer_model(spec, design, sigma, x0=None, xg0=None, xr0=None, zero_start=False):
    """Numpy model of the closed loop under a Jacobi transfer (see the module docstring).

    Parameters
    ----------
    zero_start : bool
        Model an engine whose connections start at zero (fmpy's SSP engine):
        on the first step the plant gets ``u = 0`` and the regulator ``e = 0``
        (both in mode ``sigma(0)``, through ``sigma_when_unset``); afterwards
        it transfers like libcosim.

    Returns
    -------
    Results
        Rows ``t_k = k T_s``, ``k = 0 .. K-1``, with the values libcosim's observer records.
    """
    sigma = as_sigma(sigma, spec.n_modes)
    x, xg, xr = spec.initial_state(x0, xg0, xr0, nr=design.nr)
    K = sigma.shape[0]
    p, m = spec.p, spec.m
    e_out, y_out, r_out, u_out = np.empty((K, p)), np.empty((K, p)), np.empty((K, p)), np.empty((K, m))
    s_prev = int(sigma[0]) - 1  # the initialization transfers sigma(0) before the first read
    mo = spec.modes[s_prev]
    e_in = mo.Eg @ xg - mo.C @ x
    for k in range(K):
        mo_prev = spec.modes[s_prev]
        y, r = mo_prev.C @ x, mo_prev.Eg @ xg
        e = r - y
        u = design.L[s_prev] @ xr + design.K[s_prev] @ (e if k == 0 else e_in)
        e_out[k], y_out[k], r_out[k], u_out[k] = e, y, r, u
        i = int(sigma[k]) - 1
        mo = spec.modes[i]
        u_in, e_reg = (np.zeros(m), np.zeros(p)) if zero_start and k == 0 else (u, e)
        x, xg, xr = mo.A @ x + mo.B @ u_in + mo.D @ xg, mo.Ag @ xg, design.N[i] @ xr + design.M[i] @ e_reg
        s_prev, e_in = i, e
    return Results(time=spec.sampling_time * np.arange(K), sigma=sigma.copy(), e=e_out, y=y_out, r=r_out, u=u_out)


#: the name this model had first (libcosim was the first engine it described)
libcosim_transfer_model = jacobi_transfer_model


def step_mode_open_loop(sigma, inputs, state0, output, step, event_mode=False):
    """Rows an importer records from one FMU driven by a per-sample input table (fmpy's ``simulate_fmu``).

    Parameters
    ----------
    sigma : sequence of int
        The mode table, ``sigma(k)`` for ``k = 0 .. K-1``.
    inputs : array_like, shape (K, ...)
        The other inputs per sample (``u`` for the plant, ``e`` for the regulator).
    state0 : array_like
        The FMU's internal state at ``t_0``.
    output : callable
        ``output(i, state, inp) -> outputs`` in mode ``i`` (1-based).
    step : callable
        ``step(i, state, inp) -> next state``.
    event_mode : bool
        False: the importer stays in Step Mode (``eventModeUsed = false``);
        it sets the inputs of ``t_k`` before the step from ``t_k`` and records
        after the step, so row ``k >= 1`` holds the outputs of the state at
        ``t_k`` with the inputs of ``t_{k-1}`` still held (row 0: after
        initialization, with the inputs of ``t_0``).
        True: the importer enters Event Mode where ``sigma`` changes and sets
        every input there; the row recorded last at ``t_k`` holds the outputs
        of the state at ``t_k`` with the inputs of ``t_k``, the paper's
        semantics (returned here: one row per sample).  fmpy enters Event Mode
        only where a discrete input changes, so this holds for outputs without
        direct feedthrough from the continuous inputs (swreg's plant; the
        regulator when every ``K_i = 0``, as in the worked example).

    Returns
    -------
    numpy.ndarray, shape (K, n_outputs)
    """
    sigma = [int(s) for s in sigma]
    inputs = np.asarray(inputs, dtype=float)
    state = np.asarray(state0, dtype=float)
    rows = []
    for k, i in enumerate(sigma):
        if event_mode or k == 0:
            rows.append(np.asarray(output(i, state, inputs[k]), dtype=float))
        else:
            rows.append(np.asarray(output(sigma[k - 1], state, inputs[k - 1]), dtype=float))
        state = step(i, state, inputs[k])
    return np.array(rows)
