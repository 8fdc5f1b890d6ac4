"""Proofs of quadratic-stability certificates in exact and verified arithmetic (python-flint).

A certificate found in double precision is only a candidate.  Here it is
*proved*: every matrix is read as the exact rational (dyadic) number its
doubles denote, the products ``rho^2 P - A_i^T P A_i`` are formed exactly
over the rationals (``flint.fmpq_mat``), and each is shown positive definite
by a **verified Cholesky factorisation**: a floating-point Cholesky factor
``R`` of ``Q - c I`` is computed in numpy, the residual
``E = Q - c I - R^T R`` is formed exactly, and ``||E||_F < c`` proves
``Q = R^T R + c I + E`` positive definite (``λ_min(Q) >= c - ||E||_2 > 0``).
No rounding enters the decision.  An exact ``LDL^T`` over the rationals
(fraction-free LU, ``fmpz_mat.fflu``) proves the same and is used as a
second method on small matrices; on the order-124 loop of n = 60 it takes
about 17 s per matrix against about 0.1 s for the verified Cholesky
(``benchmarks/bench_proof.py``).

The rate ``rho`` is a double (so a dyadic rational) just above the float
estimate, and the proven statement is exactly
``A_i^T P A_i < rho^2 P`` (common) or ``A_i^T P_j A_i < rho^2 P_i``
(switched, all ``i, j``) for the doubles given.
"""

import math
import time
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from scipy.linalg import eigh

from plant_fmu.errors import SolverError

__all__ = ["ProofResult", "exact", "is_positive_definite_exact", "prove_common", "prove_switched",
           "prove_norm_bound", "norm_estimate", "dyadic_up", "lambda_min_lower", "frobenius_squared", "METHOD",
           "EXACT_LDL_MAX_ORDER"]

METHOD = "verified Cholesky with exact residual (python-flint)"
#: matrices up to this order are also proved by an exact LDL^T over the rationals
EXACT_LDL_MAX_ORDER = 12
_RATE_BITS = 40


def _flint():
    import flint

    return flint


@dataclass(frozen=True)
class ProofResult:
    """The outcome of a proof.

    Attributes
    ----------
    ok : bool
        The proof passed.
    rate : float
        The rate proved (a dyadic rational, exactly this float), ``inf`` when none.
    method : str
        Which proof ran.
    reason : str
        Empty when ``ok``; otherwise which inequality could not be proved.
    seconds : float
        Time the proof took.
    """

    ok: bool
    rate: float
    method: str
    reason: str = ""
    seconds: float = 0.0

    def text(self):
        """One line."""
        if self.ok:
            return f"proved rate {self.rate:.7f} ({self.method}, {self.seconds:.2f} s)"
        return f"proof failed: {self.reason} ({self.method})"

    def to_dict(self):
        """JSON form."""
        return {"ok": self.ok, "rate": self.rate if math.isfinite(self.rate) else None, "method": self.method,
                "reason": self.reason, "seconds": self.seconds}


def exact(A):
    """The exact rational matrix (``flint.fmpq_mat``) of a float array (every double is a dyadic rational).

    Raises
    ------
    SolverError
        For a non-finite entry.
    """
    flint = _flint()
    A = np.atleast_2d(np.asarray(A, dtype=float))
    if not np.all(np.isfinite(A)):
        raise SolverError("a matrix to be proved has a non-finite entry")
    r, c = A.shape
    return flint.fmpq_mat(r, c, [flint.fmpq(*float(x).as_integer_ratio()) for x in A.ravel()])


def _to_float(Q):
    n = Q.nrows()
    return np.array([float(x) for x in Q.entries()], dtype=float).reshape(n, Q.ncols())


def _sym_exact(P):
    """Exact symmetric matrix from the lower triangle of ``P`` (mirrored, so symmetric exactly)."""
    P = np.asarray(P, dtype=float)
    L = np.tril(P)
    return exact(L + np.tril(L, -1).T)


def _pd_ldl(Q):
    """Exact test: all leading principal minors positive (fraction-free LU without pivoting)."""
    Z, _den = Q.numer_denom()
    n = Z.nrows()
    perm, _L, _D, U = Z.fflu()
    if not perm.is_one():
        return False
    return all(U[i, i] > 0 for i in range(n))


def lambda_min_lower(Q):
    """A proven lower bound of ``λ_min(Q)`` (float, rounded down), or ``0.0`` when none is proved."""
    got = _pd_cholesky(Q, margin=True)
    return got if got else 0.0


def frobenius_squared(Q):
    """``||Q||_F^2`` exactly (a Fraction)."""
    Z, den = Q.numer_denom()
    return Fraction(sum(int(z) ** 2 for z in Z.entries()), int(den) ** 2)


def _pd_cholesky(Q, Qf=None, margin=False):
    """Verified Cholesky: ``Q - cI = R^T R + E`` exactly with ``||E||_F < c``.

    Returns a bool, or with ``margin`` the proven ``λ_min(Q) >= c - ||E||_F`` (rounded down; 0.0 if none).
    """
    flint = _flint()
    n = Q.nrows()
    Qf = _to_float(Q) if Qf is None else Qf
    if not np.all(np.isfinite(Qf)):
        return False
    Qf = 0.5 * (Qf + Qf.T)
    try:
        lam = float(np.linalg.eigvalsh(Qf)[0])
    except np.linalg.LinAlgError:
        return False
    if not lam > 0:
        return 0.0 if margin else False
    # c: a power of two near lambda_min / 2, so c I is exact and Q - cI keeps half the margin
    c = 2.0 ** math.floor(math.log2(lam / 2))
    try:
        R = np.linalg.cholesky(Qf - c * np.eye(n)).T
    except np.linalg.LinAlgError:
        return 0.0 if margin else False
    Rq = exact(R)
    E = Q - Rq.transpose() * Rq
    cq = flint.fmpq(*c.as_integer_ratio())
    for i in range(n):
        E[i, i] -= cq
    Z, den = E.numer_denom()
    sumsq = sum(int(z) ** 2 for z in Z.entries())
    num, dd = c.as_integer_ratio()
    # ||E||_F^2 = sumsq / den^2 < c^2 = num^2 / dd^2
    ok = sumsq * dd * dd < num * num * int(den) ** 2
    if not margin:
        return ok
    if not ok:
        return 0.0
    e_up = math.nextafter(math.sqrt(float(Fraction(sumsq, int(den) ** 2))), math.inf) * (1 + 1e-15)
    return max(0.0, math.nextafter(c - e_up, 0.0) * (1 - 1e-15))


def is_positive_definite_exact(Q, method="auto"):
    """Prove the exact symmetric rational matrix ``Q`` (fmpq_mat) positive definite.

    ``method`` is ``"cholesky"`` (verified Cholesky), ``"ldl"`` (exact) or
    ``"auto"`` (verified Cholesky; the exact LDL^T when that fails on a
    matrix of order at most ``EXACT_LDL_MAX_ORDER``).
    """
    if Q.nrows() == 0:
        return True
    if method == "ldl":
        return _pd_ldl(Q)
    if _pd_cholesky(Q):
        return True
    return method == "auto" and Q.nrows() <= EXACT_LDL_MAX_ORDER and _pd_ldl(Q)


def dyadic_up(x, bits=_RATE_BITS):
    """The smallest multiple of ``2^-bits`` not below ``x`` (a float, exact)."""
    return math.ceil(x * 2.0 ** bits) / 2.0 ** bits


def _q(x):
    return _flint().fmpq(*Fraction(x).as_integer_ratio())


def _as_exact(A):
    flint = _flint()
    return A if isinstance(A, flint.fmpq_mat) else exact(A)


def _contracts(Pfrom, Pto, A, rho):
    """Prove ``A^T Pto A < rho^2 Pfrom`` (all exact)."""
    Q = _q(rho) ** 2 * Pfrom - A.transpose() * Pto * A
    return is_positive_definite_exact(Q)


def norm_estimate(A, Pfrom, Pto):
    """Float ``sqrt(λ_max(A^T Pto A, Pfrom))`` (``inf`` when ``Pfrom`` is not positive definite)."""
    A, Pfrom, Pto = (np.asarray(X, dtype=float) for X in (A, Pfrom, Pto))
    if A.size == 0:
        return 0.0
    Q = A.T @ Pto @ A
    try:
        lam = eigh(0.5 * (Q + Q.T), 0.5 * (Pfrom + Pfrom.T), eigvals_only=True)
    except (np.linalg.LinAlgError, ValueError):
        return float("inf")
    return float(np.sqrt(max(lam[-1], 0.0)))


def _ladder(estimate, ceiling):
    """Rates to try: just above the float estimate, then further towards ``ceiling``."""
    if not math.isfinite(estimate):
        return []
    out = []
    for f in (1e-9, 1e-6, 1e-3, 0.1, 0.5):
        # every double is a dyadic rational: the rate tried is exactly this float
        r = math.nextafter(estimate * (1 + f), math.inf) if estimate > 0 else 2.0 ** -1000
        if ceiling is not None:
            r = min(r, ceiling)
        if not out or r > out[-1]:
            out.append(r)
    return out


def _prove(pairs, pds, estimate, ceiling, what):
    """``pairs``: (Pfrom, Pto, A) exact; ``pds``: matrices to prove positive definite."""
    t0 = time.perf_counter()
    for k, P in enumerate(pds):
        if not is_positive_definite_exact(P):
            return ProofResult(False, float("inf"), METHOD, f"{what} {k + 1} is not proved positive definite",
                               time.perf_counter() - t0)
    last = f"no rate below {ceiling}" if ceiling is not None else "no finite rate"
    for rho in _ladder(estimate, ceiling):
        if all(_contracts(Pf, Pt, A, rho) for Pf, Pt, A in pairs):
            return ProofResult(True, rho, METHOD, "", time.perf_counter() - t0)
        last = f"A^T P A < {rho:.7f}^2 P not proved"
    return ProofResult(False, float("inf"), METHOD, last, time.perf_counter() - t0)


def prove_common(P, As, estimate, ceiling=None):
    """Prove ``P > 0`` and ``A_i^T P A_i < rho^2 P`` for every ``A_i``, ``rho`` just above ``estimate``.

    Parameters
    ----------
    P : ndarray
        Symmetric (its lower triangle is read).
    As : sequence of ndarray or fmpq_mat
    estimate : float
        The float rate; the proof tries dyadic rates slightly above it, up to ``ceiling``.
    ceiling : float, optional
        Largest rate worth proving (e.g. ``1 - RATE_MARGIN``).
    """
    try:
        Pq = _sym_exact(P)
        Aq = [_as_exact(A) for A in As]
    except SolverError:
        return ProofResult(False, float("inf"), METHOD, "a matrix has a non-finite entry")
    return _prove([(Pq, Pq, A) for A in Aq], [Pq], estimate, ceiling, "the Lyapunov matrix")


def prove_switched(Ps, As, estimate, ceiling=None):
    """Prove ``P_i > 0`` and ``A_i^T P_j A_i < rho^2 P_i`` for all modes ``i`` and ``j``."""
    try:
        Pq = [_sym_exact(P) for P in Ps]
        Aq = [_as_exact(A) for A in As]
    except SolverError:
        return ProofResult(False, float("inf"), METHOD, "a matrix has a non-finite entry")
    pairs = [(Pq[i], Pj, A) for i, A in enumerate(Aq) for Pj in Pq]
    return _prove(pairs, Pq, estimate, ceiling, "Lyapunov matrix")


def prove_norm_bound(A, Pfrom, Pto, estimate):
    """Smallest proven dyadic ``c`` on the ladder above ``estimate`` with ``A^T Pto A < c^2 Pfrom`` (exact inputs).

    Returns ``inf`` when none is proved; ``0.0`` when ``A`` is exactly zero.
    """
    if all(x == 0 for x in A.entries()):
        return 0.0
    for c in _ladder(estimate, None):
        if _contracts(Pfrom, Pto, A, c):
            return c
    return float("inf")
