"""Independent verification of any switching regulator against a spec.

Checks, never trusting a solver's word:

1. quadratic stability of plant + regulator with the exosystem off: a common
   ``P > 0`` with ``Â_i^T P Â_i - P < 0`` for every mode, re-checked by
   eigenvalues in numpy (:func:`certificates.lyapunov_rate`);
2. bounds on the joint spectral radius of ``{Â_i}``: a lower bound from
   spectral radii of all products of length up to ``depth`` (with the word
   that attains it; a bound ``>= 1`` proves instability for the periodic
   switching signal repeating that word) and an upper bound from the
   certified Lyapunov norm;
3. the structural part, as residuals: the closed-loop regulator equations
   with a common ``Π_cl`` (``e -> 0`` for every exosystem signal and every
   switching signal once the loop is stable) and, for synthesized designs,
   ``(A_e,i + B_e,i F_e,i) V ⊆ V`` and ``V ⊆ ker E_e,i``.
"""

import warnings
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np

from . import subspaces as sp
from .certificates import common_lyapunov_margins, lyapunov_rate

__all__ = ["Verification", "verify", "closed_loop_matrices", "jsr_lower_bound", "find_common_lyapunov",
           "STRUCTURAL_TOL"]

STRUCTURAL_TOL = 1e-8


@dataclass(frozen=True, eq=False)
class Verification:
    """Verdict of :func:`verify`.

    Attributes
    ----------
    certified : bool
        Stability certified and structural residual at most ``STRUCTURAL_TOL``.
    stable_certified : bool
        A common quadratic Lyapunov matrix passed the eigenvalue check.
    regulates : bool
        Structural residual at most ``STRUCTURAL_TOL``.
    lyapunov : ndarray or None
        The certificate ``P``.
    certificate_source : str
        ``"structured"`` (block-triangular certificate from the design's
        synthesis data), ``"lmi"`` or ``"none"``.
    margins : tuple of float
        Largest eigenvalue of ``Â_i^T P Â_i - P`` per mode (all negative).
    jsr_lower, jsr_upper : float
        JSR bounds (``jsr_upper`` is ``None`` without a certificate).
    witness : tuple of int
        A word of modes (1-based) whose product attains ``jsr_lower``.
    depth : int
        Longest product length examined.
    structural_residual : float
        Largest of the residuals in ``residuals``.
    residuals : dict
        Name -> value.
    """

    certified: bool
    stable_certified: bool
    regulates: bool
    lyapunov: np.ndarray
    certificate_source: str
    margins: tuple
    jsr_lower: float
    jsr_upper: float
    witness: tuple
    depth: int
    structural_residual: float
    residuals: dict = field(default_factory=dict)

    def to_dict(self):
        """JSON form (without the matrix ``P``)."""
        return {
            "certified": self.certified,
            "stable_certified": self.stable_certified,
            "regulates": self.regulates,
            "certificate_source": self.certificate_source,
            "margins": list(self.margins),
            "jsr_lower": self.jsr_lower,
            "jsr_upper": self.jsr_upper,
            "witness": list(self.witness),
            "depth": self.depth,
            "structural_residual": self.structural_residual,
            "residuals": dict(self.residuals),
        }

    def text(self):
        """Human-readable verdict."""
        lines = [
            ("CERTIFIED" if self.certified else "NOT CERTIFIED")
            + f": closed loop {'quadratically stable' if self.stable_certified else 'not certified stable'}"
            + (f" (common P from the {self.certificate_source} certificate, eigenvalue-checked)"
               if self.stable_certified else ""),
            f"  JSR lower bound {self.jsr_lower:.6f} (word {' '.join(map(str, self.witness))}, products up to "
            f"length {self.depth})" + ("  -> unstable for the periodic signal repeating this word"
                                      if self.jsr_lower >= 1 else ""),
            "  JSR upper bound " + (f"{self.jsr_upper:.6f} (Lyapunov norm)" if self.jsr_upper is not None else "none"),
            f"  structural residual {self.structural_residual:.2e} "
            + ("(error -> 0 for every exosystem signal)" if self.regulates else "(the loop does NOT regulate)"),
        ]
        for k, v in self.residuals.items():
            lines.append(f"    {k}: {v:.2e}")
        return "\n".join(lines)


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


def jsr_lower_bound(As, depth=None, max_words=4096):
    """Lower bound on the joint spectral radius from products of length up to ``depth``.

    Returns ``(bound, word, depth)`` with ``word`` a tuple of 1-based modes;
    ``depth`` defaults to the largest length with at most ``max_words`` words.
    """
    N = len(As)
    if depth is None:
        depth = 1 if N == 1 else max(1, min(12, int(np.floor(np.log(max_words) / np.log(N)))))
    best, word = -1.0, (1,)
    level = [((), np.eye(As[0].shape[0]))]
    for k in range(1, depth + 1):
        nxt = []
        for w, Pm in level:
            for j, A in enumerate(As):
                prod = A @ Pm
                nxt.append((w + (j + 1,), prod))
        for w, prod in nxt:
            # only words that are least among their rotations: others have the same spectrum
            if k > 1 and w != min(w[s:] + w[:s] for s in range(k)):
                continue
            rho = float(np.max(np.abs(np.linalg.eigvals(prod)))) ** (1.0 / k) if prod.size else 0.0
            if rho > best + 1e-12:
                best, word = rho, w
        level = nxt
    return best, word, depth


def _structured_certificate(spec, design):
    """Common P from the block-triangular structure of a synthesized design, or None.

    In coordinates ``(z, ε) = (x, x_r - [x; 0])`` the loop is
    ``[[A_i + B_i F_x,i, B_i F_e,i], [0, A_e,i + G_e,i E_e,i]]``; with the LMI
    matrices ``P_1`` and ``S``, ``diag(P_1, k S)`` is a common Lyapunov matrix
    for ``k`` large enough.  Whatever is found is re-checked by eigenvalues.
    """
    cert = design.certificates or {}
    if "P_feedback" not in cert or "S_observer" not in cert or design.nr != spec.n_e:
        return None
    try:
        P1 = np.array(cert["P_feedback"], dtype=float)
        S = np.array(cert["S_observer"], dtype=float)
    except (TypeError, ValueError):
        return None
    n, nr = spec.n, design.nr
    if P1.shape != (n, n) or S.shape != (nr, nr):
        return None
    T = np.block([[np.eye(n), np.zeros((n, nr))], [-np.vstack([np.eye(n), np.zeros((nr - n, n))]), np.eye(nr)]])
    As = [c[0] for c in closed_loop_matrices(spec, design)]
    best = None
    for k in 10.0 ** np.arange(-2, 9):
        Pz = T.T @ np.block([[P1, np.zeros((n, nr))], [np.zeros((nr, n)), k * S]]) @ T
        rate = lyapunov_rate(Pz, As)
        if rate < 1 and (best is None or rate < best[1]):
            best = (Pz, rate)
    return best


def find_common_lyapunov(As, lower=0.0, steps=8, eps=1e-9):
    """Search a common quadratic Lyapunov matrix by LMI; return ``(P, rate)`` or ``None``.

    Solves ``alpha^2 P - Â_i^T P Â_i >= eps I``, ``P >= I`` with
    Clarabel, first at ``alpha = 1 - 1e-7`` and then bisecting ``alpha`` on
    ``[lower, rate]`` (``steps`` solves) for a tighter bound.  An answer counts
    only if :func:`lyapunov_rate` confirms a rate below one; the best
    confirmed ``(P, rate)`` is returned.
    """
    d = As[0].shape[0]
    P = cp.Variable((d, d), symmetric=True)
    alpha2 = cp.Parameter(nonneg=True)
    cons = [P >> np.eye(d)]
    for A in As:
        # linear in P for a fixed Â_i: one d x d cone per mode (the Schur form would be 2d x 2d)
        Q = alpha2 * P - A.T @ P @ A
        cons.append(0.5 * (Q + Q.T) >> eps * np.eye(d))
    prob = cp.Problem(cp.Minimize(cp.trace(P) / d), cons)

    def attempt(alpha, max_iter=200):
        alpha2.value = alpha ** 2
        try:
            with warnings.catch_warnings():
                # an inaccurate answer is judged below by the eigenvalue check, not by its status
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=cp.CLARABEL, max_iter=max_iter)
        except cp.error.SolverError:
            return None
        if P.value is None or prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE, cp.UNBOUNDED):
            return None
        Pv = 0.5 * (P.value + P.value.T)
        rate = lyapunov_rate(Pv, As)
        return (Pv, rate) if rate < 1 else None

    best = attempt(1.0 - 1e-7)
    if best is None:
        return None
    lo, hi = max(0.0, min(lower, best[1])), best[1]
    for _ in range(steps):
        if hi - lo < 1e-4:
            break
        mid = 0.5 * (lo + hi)
        got = attempt(mid, max_iter=50)
        if got is None:
            lo = mid
        else:
            hi = min(mid, got[1])
            if got[1] < best[1]:
                best = got
    return best


def _closed_loop_regulator_residual(spec, loops):
    """Relative residual of ``A_cl,i Π + B_cl,i = Π A_g,i``, ``C_cl,i Π + D_cl,i = 0`` (common Π)."""
    d, ng = loops[0][0].shape[0], spec.ng
    rows = []
    rhs = []
    Ig, Id = np.eye(ng), np.eye(d)
    for (A_cl, B_cl, C_cl, D_cl), mo in zip(loops, spec.modes):
        rows.append(np.kron(Ig, A_cl) - np.kron(mo.Ag.T, Id))
        rhs.append(-B_cl.reshape(-1, order="F"))
        rows.append(np.kron(Ig, C_cl))
        rhs.append(-D_cl.reshape(-1, order="F"))
    Mx, b = np.vstack(rows), np.concatenate(rhs)
    theta = np.linalg.lstsq(Mx, b, rcond=None)[0]
    return float(np.linalg.norm(Mx @ theta - b) / max(1.0, np.linalg.norm(b)))


def verify(spec, design, depth=None, use_lmi=True):
    """Verify ``design`` on ``spec`` (any regulator, synthesized here or not).

    Parameters
    ----------
    spec : SwitchingSystem
    design : Design
    depth : int, optional
        Longest product length for the JSR lower bound.
    use_lmi : bool
        Search a common Lyapunov matrix by LMI when the structured
        certificate is not available or fails.

    Returns
    -------
    Verification
    """
    design.check_against(spec)
    loops = closed_loop_matrices(spec, design)
    As = [c[0] for c in loops]
    lower, word, depth = jsr_lower_bound(As, depth)
    found = _structured_certificate(spec, design)
    source = "structured" if found is not None else "none"
    if found is None and use_lmi and lower < 1:
        found = find_common_lyapunov(As, lower=lower)
        source = "lmi" if found is not None else "none"
    P, rate = found if found is not None else (None, None)
    margins = tuple(common_lyapunov_margins(P, As)) if P is not None else ()
    stable = P is not None and rate < 1 and all(mg < 0 for mg in margins)

    residuals = {"closed-loop regulator equations (common Π_cl)": _closed_loop_regulator_residual(spec, loops)}
    if design.Pi is not None and design.F_e is not None and design.nr == spec.n_e:
        Ae, Be, Ee = spec.extended()
        V = np.vstack([design.Pi, np.eye(spec.ng)])
        Vo = sp.orth(V)
        inv, ker = 0.0, 0.0
        for i in range(spec.n_modes):
            W = (Ae[i] + Be[i] @ design.F_e[i]) @ Vo
            inv = max(inv, float(np.linalg.norm(W - Vo @ (Vo.T @ W), 2)))
            ker = max(ker, float(np.linalg.norm(Ee[i] @ Vo, 2)))
        residuals["(A_e + B_e F_e) V ⊆ V"] = inv
        residuals["V ⊆ ker E_e"] = ker
    structural = max(residuals.values())
    regulates = structural <= STRUCTURAL_TOL
    return Verification(certified=bool(stable and regulates), stable_certified=bool(stable), regulates=regulates,
                        lyapunov=P, certificate_source=source, margins=margins, jsr_lower=lower,
                        jsr_upper=rate if stable else None, witness=tuple(word), depth=depth,
                        structural_residual=structural, residuals=residuals)
