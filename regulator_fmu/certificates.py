"""Independent numpy checks of quadratic-stability certificates.

Nothing here calls a solver: a candidate common Lyapunov matrix ``P`` is
accepted only when its eigenvalues say so.
"""

import numpy as np
from scipy.linalg import eigh

__all__ = ["lyapunov_rate", "is_positive_definite", "common_lyapunov_margins"]


def is_positive_definite(P, rtol=1e-10):
    """True when the symmetric part of ``P`` has all eigenvalues above ``rtol * ||P||``."""
    P = 0.5 * (P + P.T)
    w = np.linalg.eigvalsh(P)
    return bool(w.size == 0 or w[0] > rtol * max(abs(w[-1]), 1e-300))


def lyapunov_rate(P, As):
    """The contraction rate ``max_i ||A_i||_P`` certified by ``P``.

    ``||A||_P = sqrt(lambda_max(A^T P A, P))``, the largest generalized
    eigenvalue, so ``A_i^T P A_i <= rate^2 P`` for every ``i``.  A rate below
    one proves quadratic stability under arbitrary switching, and the rate is
    an upper bound on the joint spectral radius.  Returns ``inf`` when ``P``
    is not positive definite.
    """
    P = 0.5 * (P + P.T)
    if P.shape[0] == 0:
        return 0.0
    if not is_positive_definite(P):
        return float("inf")
    worst = 0.0
    for A in As:
        Q = A.T @ P @ A
        Q = 0.5 * (Q + Q.T)
        lam = eigh(Q, P, eigvals_only=True)
        worst = max(worst, float(np.sqrt(max(lam[-1], 0.0))))
    return worst


def common_lyapunov_margins(P, As):
    """Largest eigenvalue of ``A_i^T P A_i - P`` for each mode (all negative: certified)."""
    P = 0.5 * (P + P.T)
    out = []
    for A in As:
        Q = A.T @ P @ A - P
        out.append(float(np.linalg.eigvalsh(0.5 * (Q + Q.T))[-1]) if P.shape[0] else -np.inf)
    return out
