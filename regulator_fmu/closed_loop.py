"""The closed-loop matrices of plant + regulator: the one home of their formulas.

With ``e = Eg_i xg - C_i x`` and ``u = L_i xr + K_i e``:
``x+ = A_i x + B_i u + D_i xg``, ``xg+ = Ag_i xg``, ``xr+ = N_i xr + M_i e``.
:func:`closed_loop_matrices` gives the loop in ``[x; xr]`` with ``xg`` as its
input (verification), :func:`augmented_loop` the autonomous map of
``[x; xg; xr]`` (the batched simulation), and :func:`exact_loop_matrices` the
exosystem-off loop ``Â_i`` exactly over the rationals (the proofs).
"""

import numpy as np

__all__ = ["closed_loop_matrices", "augmented_loop", "exact_loop_matrices", "error_coordinates", "sub"]


def closed_loop_matrices(spec, design):
    """``(A_cl, B_cl, C_cl, D_cl)`` per mode of plant + regulator, state ``[x; x_r]``.

    ``ζ(t+1) = A_cl ζ + B_cl xg``, ``e = C_cl ζ + D_cl xg``; with the
    exosystem off the loop matrices are the ``A_cl`` (the ``Â_i``).
    """
    out = []
    for i, mo in enumerate(spec.modes):
        N, M, L, K = design.N[i], design.M[i], design.L[i], design.K[i]
        A_cl = np.block([[mo.A - mo.B @ K @ mo.C, mo.B @ L], [-M @ mo.C, N]])
        B_cl = np.vstack([mo.D + mo.B @ K @ mo.Eg, M @ mo.Eg])
        C_cl = np.hstack([-mo.C, np.zeros((spec.p, design.nr))])
        D_cl = mo.Eg
        out.append((A_cl, B_cl, C_cl, D_cl))
    return out


def augmented_loop(spec, design):
    """``(Phi, E)``: arrays ``(N, d, d)`` and ``(N, p, d)`` of ``z+ = Phi_i z``, ``e = E_i z``, ``z = [x; xg; xr]``."""
    n, ng, nr, p, m = spec.n, spec.ng, design.nr, spec.p, spec.m
    d = n + ng + nr
    Phi, E = np.zeros((spec.n_modes, d, d)), np.zeros((spec.n_modes, p, d))
    for i, mo in enumerate(spec.modes):
        Ei = np.hstack([-mo.C, mo.Eg, np.zeros((p, nr))])
        U = np.hstack([np.zeros((m, n + ng)), design.L[i]]) + design.K[i] @ Ei
        Phi[i, :n] = np.hstack([mo.A, mo.D, np.zeros((n, nr))]) + mo.B @ U
        Phi[i, n:n + ng, n:n + ng] = mo.Ag
        Phi[i, n + ng:] = np.hstack([np.zeros((nr, n + ng)), design.N[i]]) + design.M[i] @ Ei
        E[i] = Ei
    return Phi, E


def exact_loop_matrices(spec, design):
    """The ``Â_i`` of :func:`closed_loop_matrices` exactly (``flint.fmpq_mat``), from the doubles of spec and design."""
    from .proof import exact

    out = []
    for i, mo in enumerate(spec.modes):
        A, B, C = exact(mo.A), exact(mo.B), exact(mo.C)
        N, M, L, K = (exact(X) for X in (design.N[i], design.M[i], design.L[i], design.K[i]))
        top = _hcat(A - B * K * C, B * L)
        bottom = _hcat(-(M * C), N)
        out.append(_vcat(top, bottom))
    return out


def error_coordinates(n, nr):
    """``(T, T^-1)`` exact with ``(z, ε) = T (x, x_r)``, ``z = x``, ``ε = x_r - [x; 0]`` (needs ``nr >= n``)."""
    import flint

    d = n + nr
    T, Ti = flint.fmpq_mat(d, d), flint.fmpq_mat(d, d)
    for k in range(d):
        T[k, k] = Ti[k, k] = 1
    for k in range(n):
        T[n + k, k] = -1
        Ti[n + k, k] = 1
    return T, Ti


def _hcat(X, Y):
    import flint

    r = X.nrows()
    out = flint.fmpq_mat(r, X.ncols() + Y.ncols())
    for i in range(r):
        for j in range(X.ncols()):
            out[i, j] = X[i, j]
        for j in range(Y.ncols()):
            out[i, X.ncols() + j] = Y[i, j]
    return out


def _vcat(X, Y):
    import flint

    c = X.ncols()
    out = flint.fmpq_mat(X.nrows() + Y.nrows(), c)
    for i in range(X.nrows()):
        for j in range(c):
            out[i, j] = X[i, j]
    for i in range(Y.nrows()):
        for j in range(c):
            out[X.nrows() + i, j] = Y[i, j]
    return out


def sub(X, rows, cols):
    """The block ``X[rows, cols]`` of an fmpq_mat (``rows``, ``cols``: ranges)."""
    import flint

    out = flint.fmpq_mat(len(rows), len(cols))
    for a, i in enumerate(rows):
        for b, j in enumerate(cols):
            out[a, b] = X[i, j]
    return out
