"""LMIs for common-Lyapunov state feedback and output injection.

State feedback (Lemma 2 of the method): find ``W = W^T >= I`` and ``Y_i`` with

    [[alpha^2 W, (A_i W + B_i Y_i)^T], [A_i W + B_i Y_i, W]] >= eps I

for every mode; ``F_i = Y_i W^{-1}`` gives
``(A_i + B_i F_i)^T W^{-1} (A_i + B_i F_i) <= alpha^2 W^{-1}``.

We solve the equivalent problem with ``Y_i`` eliminated (elimination lemma):
``Y_i`` exists exactly when

    N_i^T (A_i W A_i^T - alpha^2 W) N_i <= -eps I,     N_i a basis of ker B_i^T,

an LMI in ``W`` alone with one ``(n - m) x (n - m)`` block per mode instead
of ``2n x 2n`` (the interior-point cost falls by orders of magnitude).  With
``P = W^{-1}`` the gain ``F*_i = -(B_i^T P B_i)^+ B_i^T P A_i`` attains the
Loewner-smallest ``(A_i + B_i F)^T P (A_i + B_i F)``, so it satisfies the
inequality whenever any gain does.  Gain size: ``"min_gain"`` then shrinks
``F_i = (1 - t_i) F*_i`` with the largest ``t_i`` in ``[0, 1]`` that keeps the
rate ``alpha`` (closed form: cross terms vanish because
``B_i^T P (A_i + B_i F*_i) = 0``); ``"max_decay"`` keeps ``F*_i``.

Output injection (Appendix A) is the dual problem: ``A_i + G_i E_i`` is
quadratically stable with Lyapunov matrix ``S`` exactly when
``A_i^T + E_i^T G_i^T`` is with ``S^{-1}`` (same spectral norm), so the
state-feedback code on ``(A_i^T, E_i^T)`` gives ``G_i = F_i^T`` and
``S = W``; the direct form ``[[alpha^2 S, (S A_i + Z_i E_i)^T], [S A_i + Z_i
E_i, S]] >= eps I`` with ``Z_i = S G_i`` holds for the result.

The LMI is solved by :func:`regulator_fmu.sdp.solve_lmi` (CVXOPT with a
Kronecker-structured Schur complement; Clarabel through cvxpy as a second
opinion on small problems).  Every result is re-checked by
:func:`certificates.check_certificate` (the tolerance policy shared with
verification); a solver answer that does not pass the check is never
returned.  Before any solve the size of the LMI is compared with the free
memory (:func:`regulator_fmu.sdp.check_size`).
"""

import warnings
from dataclasses import dataclass

import numpy as np

from plant_fmu.errors import SolverError, SpecError

from . import sdp
from .certificates import RATE_MARGIN, check_certificate
from .numerics import balancing, bisect_rate
from .subspaces import kernel

__all__ = ["LMIOptions", "GainResult", "state_feedback_gains", "output_injection_gains", "DecayRateWarning"]


class DecayRateWarning(UserWarning):
    """The requested decay rate is not reachable; a slower one was used."""


@dataclass(frozen=True)
class LMIOptions:
    """Options of the gain LMIs.

    Attributes
    ----------
    alpha : float
        Requested decay rate per sample (``0 < alpha < 1``).
    eps : float
        Margin of the strict inequalities (``... >= eps I``), with ``W >= I``.
    gain_objective : {"min_gain", "max_decay"}
        ``"min_gain"`` shrinks each gain as far as the rate ``alpha`` allows;
        ``"max_decay"`` keeps the gain that contracts most in the Lyapunov
        metric (faster, larger gains).
    fallback : bool
        When ``alpha`` is not reachable, bisect for the best reachable rate and
        use a slightly slower one (with a :class:`DecayRateWarning`).
    force : bool
        Solve even when the LMI looks too large for the free memory (otherwise
        :class:`~plant_fmu.errors.LMISizeError`).
    balance : bool
        Solve the output-injection LMI in balanced coordinates
        ``x~ = D^-1 x`` (``D`` diagonal, powers of 2, from
        ``scipy.linalg.matrix_balance``) and map ``G`` and ``S`` back exactly;
        the exosystem states of the extended system are often on another scale.

    Raises
    ------
    SpecError
        For an option out of range.
    """

    alpha: float = 0.9
    eps: float = 1e-7
    gain_objective: str = "min_gain"
    fallback: bool = True
    force: bool = False
    balance: bool = True

    def __post_init__(self):
        if not (isinstance(self.alpha, (int, float)) and 0.0 < self.alpha < 1.0):
            raise SpecError(f"decay rate alpha must lie in (0, 1); got {self.alpha!r}")
        if self.gain_objective not in ("min_gain", "max_decay"):
            raise SpecError(f"gain_objective must be 'min_gain' or 'max_decay'; got {self.gain_objective!r}")
        if not (isinstance(self.eps, (int, float)) and self.eps > 0):
            raise SpecError(f"eps must be positive; got {self.eps!r}")


@dataclass(frozen=True, eq=False)
class GainResult:
    """Gains with their certificate.

    Attributes
    ----------
    gains : tuple of ndarray
        ``F_i`` (state feedback) or ``G_i`` (output injection), one per mode.
    lyapunov : ndarray
        ``P`` with ``M_i^T P M_i <= rate^2 P`` for the closed matrices ``M_i``.
    alpha_requested, alpha_used : float
        The requested rate and the one the LMI was solved for.
    rate : float
        The rate certified independently by eigenvalues (``<= alpha_used`` up
        to solver accuracy).
    status : str
        The solver status of the accepted solve.
    note : str
        Empty, or what fell back and why.
    best_reachable : float or None
        After a fallback: the best reachable rate found by the bisection.
    """

    gains: tuple
    lyapunov: np.ndarray
    alpha_requested: float
    alpha_used: float
    rate: float
    status: str
    note: str = ""
    best_reachable: float = None


#: largest rate the bisection asks for; certified rates must stay below 1 - RATE_MARGIN
ALPHA_MAX = 1.0 - 10 * RATE_MARGIN
#: problems up to this order get Clarabel as a second opinion when CVXOPT gives nothing certified
CLARABEL_MAX_ORDER = 30


class _FeedbackLMI:
    """The state-feedback problem for given (A_i, B_i), ``Y_i`` eliminated, alpha a parameter."""

    def __init__(self, As, Bs, options, what="state feedback"):
        self.As = [np.asarray(A, float) for A in As]
        self.Bs = [np.asarray(B, float) for B in Bs]
        n = self.As[0].shape[0]
        self.n = n
        self.opts = options
        self.what = what
        self.blocks = []
        for A, B in zip(self.As, self.Bs):
            Nb = kernel(B.T) if B.shape[1] else np.eye(n)
            if Nb.shape[1] == 0:
                continue  # B_i has full row rank: any rate is reachable in this mode
            self.blocks.append((Nb.T @ A, Nb.T))
        sdp.check_size(what, (n,), [U.shape[0] for U, _ in self.blocks], force=options.force)
        self.last_reason = ""
        self.feasible = None  # (alpha, W, status) of the smallest rate certified so far

    def _problem(self, alpha):
        cons = tuple((sdp.Term(0, 1.0, U), sdp.Term(0, -float(alpha) ** 2, V)) for U, V in self.blocks)
        return sdp.LMIProblem(dims=(self.n,), constraints=cons, eps=self.opts.eps)

    def _gains(self, W, alpha):
        W = 0.5 * (W + W.T)
        P = np.linalg.inv(W)
        P = 0.5 * (P + P.T)
        Fs = []
        for A, B in zip(self.As, self.Bs):
            if B.shape[1] == 0:
                Fs.append(np.zeros((0, self.n)))
                continue
            H = B.T @ P @ B
            F = -np.linalg.pinv(0.5 * (H + H.T)) @ (B.T @ P @ A)
            if self.opts.gain_objective == "min_gain":
                F = (1.0 - _shrink(A, B, F, P, alpha)) * F
            Fs.append(F)
        return Fs, P

    def _accept(self, W, alpha, status):
        try:
            Fs, P = self._gains(W, alpha)
        except np.linalg.LinAlgError:
            self.last_reason = "the solver's W is singular"
            return None
        closed = [A + B @ F for A, B, F in zip(self.As, self.Bs, Fs)]
        check = check_certificate(P, closed)
        # the shared tolerance policy, and the rate asked for (small slack for solver accuracy)
        if check.ok and check.rate <= alpha * (1.0 + 1e-4) + 1e-6:
            if self.feasible is None or alpha < self.feasible[0]:
                self.feasible = (alpha, W, status)
            return Fs, P, check.rate, status
        self.last_reason = check.reason or f"certified rate {check.rate:.6f} above the requested {alpha:.6f}"
        return None

    def _clarabel(self, alpha):
        import cvxpy as cp

        n = self.n
        W = cp.Variable((n, n), symmetric=True)
        cons = [W >> np.eye(n)]
        for U, V in self.blocks:
            Q = U @ W @ U.T - float(alpha) ** 2 * (V @ W @ V.T)
            cons.append(0.5 * (Q + Q.T) << -self.opts.eps * np.eye(U.shape[0]))
        prob = cp.Problem(cp.Minimize(cp.trace(W) / n), cons)
        try:
            with warnings.catch_warnings():
                # an inaccurate answer is judged by the eigenvalue check, not by its status
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=cp.CLARABEL, max_iter=500)
        except cp.error.SolverError:
            return None, "solver error"
        if prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE, cp.UNBOUNDED) or W.value is None:
            return None, prob.status
        return W.value, prob.status

    def reuse(self, alpha):
        """Gains for rate ``alpha`` from the ``W`` certified at a smaller rate (feasible for every larger one)."""
        if self.feasible is None or self.feasible[0] > alpha:
            return None
        return self._accept(self.feasible[1], alpha, self.feasible[2])

    def solve(self, alpha):
        """Return ``(gains, P, rate, status)`` or ``None`` when infeasible or uncertified."""
        # a loose solve first (enough for a strictly feasible W), a tight one if its W is not certified;
        # only the tight solve's infeasibility verdict is believed (the loose one errs on ill-conditioned problems)
        claims_infeasible = False
        for tight, (reltol, feastol, iters) in enumerate(((1e-3, 1e-4, 60), (1e-7, 1e-8, 30))):
            res = sdp.solve_lmi(self._problem(alpha), max_iter=iters, reltol=reltol, feastol=feastol)
            if res.X is None:
                self.last_reason = f"solver: {res.status}"
                claims_infeasible = claims_infeasible or res.status == "primal infeasible"
                if tight and res.status == "primal infeasible":
                    return None
                continue
            got = self._accept(res.X[0], alpha, res.status)
            if got is not None:
                return got
        # a second opinion only when CVXOPT neither certified a point nor claimed infeasibility
        if self.n <= CLARABEL_MAX_ORDER and not claims_infeasible:
            W, status = self._clarabel(alpha)
            if W is not None:
                return self._accept(W, alpha, status)
        return None


def _shrink(A, B, F, P, alpha, safety=0.98):
    """Largest ``t`` in [0, 1] with ``(A + (1-t) B F)^T P (A + (1-t) B F) <= alpha^2 P``.

    With ``A* = A + B F`` and ``B^T P A* = 0`` the left side is
    ``A*^T P A* + t^2 F^T B^T P B F``, so ``t^2`` is the smallest generalized
    eigenvalue of ``(alpha^2 P - A*^T P A*, F^T B^T P B F)``; ``safety``
    keeps a margin from the boundary.
    """
    Astar = A + B @ F
    R = alpha ** 2 * P - Astar.T @ P @ Astar
    R = 0.5 * (R + R.T)
    G = F.T @ (B.T @ P @ B) @ F
    G = 0.5 * (G + G.T)
    if np.linalg.eigvalsh(R)[0] <= 0:
        return 0.0
    if not np.any(G):
        return 0.0
    # smallest lambda with G v = lambda^-1 R v  <=>  largest mu of (G, R); t^2 <= 1 / mu
    L = np.linalg.cholesky(R)
    Li = np.linalg.inv(L)
    mu = float(np.linalg.eigvalsh(Li @ G @ Li.T)[-1])
    if mu <= 0:
        return safety
    return float(min(1.0, np.sqrt(1.0 / mu)) * safety)


def _best_alpha(lmi, lo, hi=ALPHA_MAX, tol=5e-3):
    """Smallest alpha in (lo, hi] for which the LMI is feasible (bisection); None if none."""

    def solve(alpha):
        got = lmi.solve(alpha)
        return None if got is None else (got, got[2])

    got = bisect_rate(solve, lo, hi, tol)
    return None if got is None else got[0]


def _solve_with_fallback(lmi, options, what):
    alpha = options.alpha
    res = lmi.solve(alpha)
    note = ""
    alpha_used = alpha
    best = None
    if res is None:
        if not options.fallback:
            raise SolverError(f"{what}: the LMI for decay rate {alpha:g} is infeasible or was not certified")
        best = _best_alpha(lmi, alpha)
        if best is None:
            raise SolverError(
                f"{what}: no common quadratic Lyapunov function certified for any decay rate up to {ALPHA_MAX} "
                f"(rates within {RATE_MARGIN:g} of 1 are not certified; last check: {lmi.last_reason})"
            )
        alpha_used = min(best + 0.1 * (1.0 - best), ALPHA_MAX)
        res = lmi.reuse(alpha_used) or lmi.solve(alpha_used)
        if res is None:
            alpha_used = min(best + 0.5 * (1 - best), ALPHA_MAX)
            res = lmi.solve(alpha_used)
        if res is None:
            raise SolverError(f"{what}: the LMI could not be solved to a certified result near rate {best:.4f}")
        note = (f"{what}: decay rate {alpha:g} is not reachable (the best reachable is about {best:.4f}); "
                f"the gains are computed for {alpha_used:.4f}")
        warnings.warn(note, DecayRateWarning, stacklevel=3)
    Fs, P, rate, status = res
    return GainResult(gains=tuple(Fs), lyapunov=P, alpha_requested=alpha, alpha_used=alpha_used,
                      rate=rate, status=status, note=note, best_reachable=best if note else None)


def state_feedback_gains(As, Bs, options=None, what="state feedback"):
    """Mode-dependent state feedbacks ``F_i`` with a common Lyapunov matrix.

    Parameters
    ----------
    As, Bs : sequences of ndarray
        ``A_i`` (n x n) and ``B_i`` (n x m_i) per mode.
    options : LMIOptions, optional

    Returns
    -------
    GainResult
        ``gains[i]`` is ``F_i``; ``lyapunov`` is ``P = W^{-1}`` with
        ``(A_i + B_i F_i)^T P (A_i + B_i F_i) <= rate^2 P``.

    Raises
    ------
    SolverError
        When no certified solution exists for any rate up to ``ALPHA_MAX``.
    LMISizeError
        When the LMI would not fit in memory (``options.force`` overrides).
    """
    options = LMIOptions() if options is None else options
    return _solve_with_fallback(_FeedbackLMI(As, Bs, options, what), options, what)


def output_injection_gains(As, Es, options=None, what="output injection"):
    """Mode-dependent output injections ``G_i`` with a common Lyapunov matrix.

    Solved as the dual state-feedback LMI on ``(A_i^T, E_i^T)``:
    ``G_i = F_i^T`` and ``S = W`` make
    ``(A_i + G_i E_i)^T S (A_i + G_i E_i) <= rate^2 S``; with
    ``options.balance`` in balanced coordinates, mapped back.  The returned
    ``S`` is checked in the given coordinates.

    Returns
    -------
    GainResult
        ``gains[i]`` is ``G_i``; ``lyapunov`` is ``S``.
    """
    options = LMIOptions() if options is None else options
    As = [np.asarray(A, float) for A in As]
    Es = [np.asarray(E, float) for E in Es]
    D = balancing(As) if options.balance else np.ones(As[0].shape[0])
    # in x~ = D^-1 x: A~ = D^-1 A D, E~ = E D; G = D G~, S = D^-1 S~ D^-1 (powers of 2: exact)
    At = [A / D[:, None] * D[None, :] for A in As]
    Et = [E * D[None, :] for E in Es]
    dual = _FeedbackLMI([A.T for A in At], [E.T for E in Et], options, what)
    res = _solve_with_fallback(dual, options, what)
    Gs = tuple(D[:, None] * F.T for F in res.gains)
    S = np.linalg.inv(res.lyapunov)
    S = 0.5 * (S + S.T) / D[:, None] / D[None, :]
    check = check_certificate(S, [A + G @ E for A, G, E in zip(As, Gs, Es)])
    if not check.ok:
        raise SolverError(f"{what}: the observer's Lyapunov matrix S = W^-1 is not certified: {check.reason}")
    rate = check.rate
    return GainResult(gains=Gs, lyapunov=S, alpha_requested=res.alpha_requested, alpha_used=res.alpha_used,
                      rate=rate, status=res.status, note=res.note, best_reachable=res.best_reachable)
