"""Float screen of quadratic-stability certificates, and the tolerance policy.

Nothing here calls a solver, and nothing here certifies: a candidate
Lyapunov matrix ``P`` (common) or family ``P_1, ..., P_N`` (switched) is
screened by its eigenvalues, and what passes is then *proved* in exact or
verified arithmetic (:mod:`regulator_fmu.proof`); "certified" means that proof passed.  The same policy (:func:`check_certificate`,
:func:`check_switched_certificate`) decides in synthesis and in
verification, so synthesis never calls certified what verification rejects:

- the certified rate must satisfy ``rate <= 1 - RATE_MARGIN``; a rate closer
  to one than that is reported as *not certified* (the eigenvalue check
  itself has relative errors around ``cond(P) * 1e-16``, and a loop that
  contracts by less than one part in a million per sample is of no use);
- the certificate's condition number must be at most ``COND_MAX``; above
  it the generalized eigenvalues are not trustworthy in double precision.
"""

from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh

__all__ = ["lyapunov_rate", "is_positive_definite", "common_lyapunov_margins", "switched_lyapunov_rate",
           "CertificateCheck", "check_certificate", "check_switched_certificate", "RATE_MARGIN", "COND_MAX"]

RATE_MARGIN = 1e-6
COND_MAX = 1e10


def is_positive_definite(P, rtol=1e-10):
    """True when the symmetric part of ``P`` has all eigenvalues above ``rtol * ||P||``."""
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(P)):
        return False
    w = np.linalg.eigvalsh(P)
    return bool(w.size == 0 or w[0] > rtol * max(abs(w[-1]), 1e-300))


def _rate_pair(P_from, P_to, A):
    """``sqrt(lambda_max(A^T P_to A, P_from))``: the contraction of ``x^T P x`` along ``A``."""
    Q = A.T @ P_to @ A
    Q = 0.5 * (Q + Q.T)
    try:
        lam = eigh(Q, P_from, eigvals_only=True)
    except (np.linalg.LinAlgError, ValueError):  # P_from numerically singular: nothing is certified
        return float("inf")
    return float(np.sqrt(max(lam[-1], 0.0)))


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
    return max((_rate_pair(P, P, A) for A in As), default=0.0)


def switched_lyapunov_rate(Ps, As):
    """Rate certified by a switched quadratic Lyapunov function ``V(x, i) = x^T P_i x``.

    ``max_{i,j} sqrt(lambda_max(A_i^T P_j A_i, P_i))``: with it
    ``A_i^T P_j A_i <= rate^2 P_i`` for all modes ``i`` (now) and ``j``
    (next), so ``V`` decays by ``rate^2`` per sample under arbitrary switching
    (Daafouz, Riedinger and Iung 2002), and the rate bounds the joint spectral
    radius.  ``inf`` when some ``P_i`` is not positive definite.
    """
    Ps = [0.5 * (P + P.T) for P in Ps]
    if Ps and Ps[0].shape[0] == 0:
        return 0.0
    if not all(is_positive_definite(P) for P in Ps):
        return float("inf")
    return max((_rate_pair(Ps[i], Pj, A) for i, A in enumerate(As) for Pj in Ps), default=0.0)


def common_lyapunov_margins(P, As):
    """Largest eigenvalue of ``A_i^T P A_i - P`` for each mode (all negative: certified)."""
    P = 0.5 * (P + P.T)
    out = []
    for A in As:
        Q = A.T @ P @ A - P
        out.append(float(np.linalg.eigvalsh(0.5 * (Q + Q.T))[-1]) if P.shape[0] else -np.inf)
    return out


@dataclass(frozen=True)
class CertificateCheck:
    """The verdict of the tolerance policy on one certificate.

    Attributes
    ----------
    ok : bool
        ``rate <= 1 - RATE_MARGIN`` and ``condition <= COND_MAX``.
    rate : float
        The certified contraction rate (``inf`` if not positive definite).
    condition : float
        Largest condition number of the matrices of the certificate.
    reason : str
        Empty when ``ok``; otherwise why not, in words.
    """

    ok: bool
    rate: float
    condition: float
    reason: str = ""


def _condition(Ps):
    """Largest condition number of the symmetric parts of ``Ps`` (``inf`` if one is not positive definite)."""
    worst = 1.0
    for P in Ps:
        if not np.all(np.isfinite(P)):
            return float("inf")
        w = np.linalg.eigvalsh(0.5 * (P + P.T))
        if w.size == 0:
            continue
        worst = max(worst, float("inf") if w[0] <= 0 else float(w[-1] / w[0]))
    return worst


def _verdict(rate, cond, what):
    if not np.isfinite(cond):
        return CertificateCheck(False, float("inf"), cond, f"{what} is not positive definite")
    if cond > COND_MAX:
        return CertificateCheck(False, rate, cond, f"{what} has condition number {cond:.1e} > {COND_MAX:.0e}: "
                                                   "its eigenvalue check is not trustworthy")
    if rate > 1.0 - RATE_MARGIN:
        return CertificateCheck(False, rate, cond, f"certified rate {rate:.7f} is not below 1 - {RATE_MARGIN:g}"
                                                   + (" (above 1: no contraction is certified)" if rate > 1 else
                                                      " (within the margin of 1: not certified)"))
    return CertificateCheck(True, rate, cond)


def check_certificate(P, As):
    """Apply the tolerance policy to a common quadratic Lyapunov matrix ``P`` for ``As``."""
    P = 0.5 * (P + P.T)
    cond = _condition([P])
    if not np.isfinite(cond):
        return _verdict(float("inf"), cond, "the Lyapunov matrix")
    rate = max((_rate_pair(P, P, A) for A in As), default=0.0) if P.shape[0] else 0.0
    return _verdict(rate, cond, "the Lyapunov matrix")


def check_switched_certificate(Ps, As):
    """Apply the tolerance policy to switched Lyapunov matrices ``P_i`` (one per mode of ``As``)."""
    Ps = [0.5 * (P + P.T) for P in Ps]
    cond = _condition(Ps)
    if not np.isfinite(cond):
        return _verdict(float("inf"), cond, "a Lyapunov matrix")
    rate = max((_rate_pair(Ps[i], Pj, A) for i, A in enumerate(As) for Pj in Ps), default=0.0) \
        if Ps and Ps[0].shape[0] else 0.0
    return _verdict(rate, cond, "a Lyapunov matrix")
