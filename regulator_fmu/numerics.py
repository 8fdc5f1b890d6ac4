"""Numerical building blocks with one home: matrix balancing, rate bisection, Kronecker least squares."""

import numpy as np
from scipy.linalg import matrix_balance

__all__ = ["balancing", "bisect_rate", "sylvester_lstsq"]


def balancing(As):
    """Diagonal ``D`` (powers of 2) with ``D^-1 A_i D`` balanced (``scipy.linalg.matrix_balance`` of ``sum |A_i|``).

    The scaling is exact in floating point.
    """
    S = sum(np.abs(np.asarray(A, dtype=float)) for A in As)
    _, (scale, _) = matrix_balance(S, permute=False, separate=True)
    return scale


def bisect_rate(solve, lo, hi, tol, max_steps=None):
    """Smallest feasible rate in ``(lo, hi]`` by bisection.

    ``solve(alpha)`` returns ``(result, certified_rate)`` or ``None``; it is
    called at ``hi`` first.  After every feasible solve the upper end moves
    to the certified rate (also reachable).  Returns ``(alpha, result)``:
    the smallest feasible rate found and the result with the smallest
    certified rate; ``None`` when ``hi`` is infeasible.
    """
    got = solve(hi)
    if got is None:
        return None
    best = got
    hi = min(hi, max(got[1], lo))
    steps = 0
    while hi - lo > tol and (max_steps is None or steps < max_steps):
        steps += 1
        mid = 0.5 * (lo + hi)
        got = solve(mid)
        if got is None:
            lo = mid
        else:
            hi = min(mid, max(got[1], lo))
            if got[1] < best[1]:
                best = got
    return hi, best[0]


def sylvester_lstsq(modes, n_common):
    """Least squares of ``A_i X + B_i Y_i - X Ag_i = R_i``, ``C_i X = S_i`` (common ``X``, per-mode ``Y_i``).

    Parameters
    ----------
    modes : sequence of (A, B, Ag, R, C, S)
        ``A`` (r x r), ``B`` (r x q_i, or ``None`` without ``Y_i``), ``Ag``
        (g x g), ``R`` (r x g), ``C`` (p x r), ``S`` (p x g).
    n_common : int
        ``r``, the rows of ``X``.

    Returns
    -------
    (X, Ys, residual, unknowns, equations, singular_values)
        ``residual`` is ``||M θ - b|| / max(1, ||b||)`` of the Kronecker form.
    """
    r = n_common
    g = modes[0][2].shape[0]
    n_x = r * g
    widths = [0 if B is None else B.shape[1] * g for _, B, *_ in modes]
    unknowns = n_x + sum(widths)
    blocks, rhs = [], []
    Ig, Ir = np.eye(g), np.eye(r)
    col = n_x
    for (A, B, Ag, R, C, S), w in zip(modes, widths):
        top = np.zeros((r * g, unknowns))
        top[:, :n_x] = np.kron(Ig, A) - np.kron(Ag.T, Ir)
        if w:
            top[:, col:col + w] = np.kron(Ig, B)
        col += w
        bot = np.zeros((C.shape[0] * g, unknowns))
        bot[:, :n_x] = np.kron(Ig, C)
        blocks += [top, bot]
        rhs += [R.reshape(-1, order="F"), S.reshape(-1, order="F")]
    M, b = np.vstack(blocks), np.concatenate(rhs)
    theta, _, _, s = np.linalg.lstsq(M, b, rcond=None)
    residual = float(np.linalg.norm(M @ theta - b) / max(1.0, np.linalg.norm(b)))
    X = theta[:n_x].reshape((r, g), order="F")
    Ys, col = [], n_x
    for (_, B, *_), w in zip(modes, widths):
        Ys.append(None if B is None else theta[col:col + w].reshape((B.shape[1], g), order="F"))
        col += w
    return X, Ys, residual, unknowns, M.shape[0], s
