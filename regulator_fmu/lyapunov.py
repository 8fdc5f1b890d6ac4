"""Lyapunov certificates of a switching loop: LMI searches and the block-triangular proof.

- :func:`find_common_lyapunov`, :func:`find_switched_lyapunov`: LMI searches
  (given coordinates, then balanced ones), each answer screened by the float
  policy of :mod:`regulator_fmu.certificates`; the caller proves it
  (:mod:`regulator_fmu.proof`).
- :func:`structured_certificate`: for a synthesized design, the loop in the
  coordinates ``(z, ε) = (x, x_r - [x; 0])`` is
  ``[[F_i, G_i], [Δ_i, H_i]]`` with ``F_i = A_i + B_i F_x,i`` and
  ``H_i = A_e,i + G_e,i E_e,i`` (``Δ_i`` is zero up to the rounding of the
  design's doubles).  With the design's ``P_1`` (feedback) and ``S``
  (observer), the norms ``a = max ||F_i||_P1``, ``b = max ||H_i||_S``,
  ``g = max ||G_i||_{S->P1}`` and ``δ = max ||Δ_i||_{P1->S}`` are each proved
  in exact arithmetic.  Then ``(||z+||, ||ε+||) <= C (||z||, ||ε||)``
  entrywise with ``C = [[a, g], [δ, b]]``, so the JSR is at most
  ``ρ(C) = (a+b)/2 + sqrt(((a-b)/2)^2 + g δ)``, and a weighted
  ``w_1 ||z||²_P1 + w_2 ||ε||²_S`` (a common quadratic Lyapunov function) decays
  at that rate.  The loop is proved block by block: the weighting never has
  to be formed, so its condition number does not matter.
"""

import math
from dataclasses import dataclass

import numpy as np

from . import sdp
from .certificates import RATE_MARGIN, check_certificate, check_switched_certificate
from .numerics import balancing, bisect_rate

__all__ = ["BlockProof", "structured_certificate", "find_common_lyapunov", "find_switched_lyapunov",
           "lmi_search"]


def _common_lmi(As, lower, steps, eps, force):
    d = As[0].shape[0]
    sdp.check_size("common Lyapunov LMI", (d,), [d] * len(As), force=force)

    def solve(alpha):
        cons = tuple((sdp.Term(0, 1.0, A.T), sdp.Term(0, -alpha ** 2, np.eye(d))) for A in As)
        res = sdp.solve_lmi(sdp.LMIProblem(dims=(d,), constraints=cons, eps=eps), reltol=1e-5, feastol=1e-7)
        if res.X is None:
            return None
        chk = check_certificate(res.X[0], As)
        return ((res.X[0], chk), chk.rate) if chk.ok else None

    got = bisect_rate(solve, lower, 1.0 - 1e-5, 1e-4, max_steps=steps)
    return None if got is None else got[1]


def _switched_lmi(As, lower, steps, eps, force):
    d, N = As[0].shape[0], len(As)
    sdp.check_size("switched Lyapunov LMI", (d,) * N, [d] * (N * N), force=force)

    def solve(alpha):
        cons = tuple((sdp.Term(j, 1.0, A.T), sdp.Term(i, -alpha ** 2, np.eye(d)))
                     for i, A in enumerate(As) for j in range(N))
        res = sdp.solve_lmi(sdp.LMIProblem(dims=(d,) * N, constraints=cons, eps=eps), reltol=1e-5, feastol=1e-7)
        if res.X is None:
            return None
        chk = check_switched_certificate(res.X, As)
        return ((res.X, chk), chk.rate) if chk.ok else None

    got = bisect_rate(solve, lower, 1.0 - 1e-5, 1e-4, max_steps=steps)
    return None if got is None else got[1]


def lmi_search(As, lower, steps, force, switched, eps=1e-9):
    """Try the common (or switched) LMI in the given coordinates, then balanced; ``(mats, check, coords)`` or None."""
    lmi = _switched_lmi if switched else _common_lmi
    got = lmi(As, lower, steps, eps, force)
    if got is not None:
        return got[0], got[1], "original"
    D = balancing(As)
    if np.allclose(D, 1.0):
        return None
    Ab = [A / D[:, None] * D[None, :] for A in As]
    got = lmi(Ab, lower, steps, eps, force)
    if got is None:
        return None
    # x~ = D^-1 x: P = D^-1 P~ D^-1 (the check was made on (P~, D^-1 A D), an exact similarity)
    mats = got[0] if isinstance(got[0], tuple) else (got[0],)
    back = tuple(P / D[:, None] / D[None, :] for P in mats)
    return (back if isinstance(got[0], tuple) else back[0]), got[1], "balanced"


def find_common_lyapunov(As, lower=0.0, steps=8, eps=1e-9, force=False):
    """Search a common quadratic Lyapunov matrix by LMI; return ``(P, rate)`` or ``None``.

    Solves ``Â_i^T P Â_i - alpha^2 P <= -eps I``, ``P >= I`` (one ``d x d``
    block per mode), first at ``alpha = 1 - 1e-5`` and then bisecting
    ``alpha`` on ``[lower, rate]`` (``steps`` solves).  When nothing is found
    in the given coordinates, the search is repeated on the balanced
    matrices ``D^-1 Â_i D`` (``D`` diagonal, powers of 2) and ``P`` mapped
    back.  An answer counts only if it passes :func:`check_certificate`
    (the float screen; :func:`regulator_fmu.verification.verify` then proves it exactly).

    Raises
    ------
    LMISizeError
        When the LMI would not fit in memory and ``force`` is false.
    """
    got = lmi_search(As, lower, steps, force, switched=False, eps=eps)
    return None if got is None else (got[0], got[1].rate)


def find_switched_lyapunov(As, lower=0.0, steps=6, eps=1e-9, force=False):
    """Search switched quadratic Lyapunov matrices ``P_i``; return ``(Ps, rate)`` or ``None``.

    Solves ``Â_i^T P_j Â_i - alpha^2 P_i <= -eps I`` for all ``i, j`` and
    ``P_i >= I`` (Daafouz, Riedinger and Iung 2002), with the same bisection
    and balancing as :func:`find_common_lyapunov`; screened by
    :func:`check_switched_certificate`.
    """
    got = lmi_search(As, lower, steps, force, switched=True, eps=eps)
    return None if got is None else (got[0], got[1].rate)


@dataclass(frozen=True, eq=False)
class BlockProof:
    """The block-triangular proof of a synthesized loop (see the module docstring).

    Attributes
    ----------
    ok : bool
        Every norm was proved and ``rate <= 1 - RATE_MARGIN``.
    rate : float
        Proven upper bound ``ρ(C)`` of the loop's decay rate (``inf`` if a norm was not proved).
    a, b, g, delta : float
        The proven block norms (feedback, observer, coupling, rounding residue).
    blocks : tuple of ndarray
        ``(P_1, S)``.
    condition : float
        Largest condition number of ``P_1`` and ``S``.
    method : str
    reason : str
    seconds : float
    """

    ok: bool
    rate: float
    a: float
    b: float
    g: float
    delta: float
    blocks: tuple
    condition: float
    method: str
    reason: str = ""
    seconds: float = 0.0


def _cond(P):
    try:
        w = np.linalg.eigvalsh(0.5 * (P + P.T))
    except np.linalg.LinAlgError:
        return float("inf")
    return float(w[-1] / w[0]) if w.size and w[0] > 0 else float("inf")


def _rho_upper(a, b, g, delta):
    """Rigorous upper bound of ``ρ([[a, g], [delta, b]])``."""
    import flint

    a, b, g, delta = (flint.arb(x) for x in (a, b, g, delta))
    r = (a + b) / 2 + (((a - b) / 2) ** 2 + g * delta).sqrt()
    return math.nextafter(float(r.upper()), math.inf)


def _blocks(mo, N, M, L, K, n, exact):
    """``(F, G, Δ, H)`` of one mode in error coordinates, as floats or (``exact``) as fmpq_mat.

    ``F = A' + (BL) J``, ``G = BL``, ``Δ = N J - M C - J F``, ``H = N - J G`` with
    ``A' = A - B K C`` and ``J = [I_n; 0]``: the blocks of ``T Â T^-1``.
    """
    nr = N.shape[0]
    J = np.vstack([np.eye(n), np.zeros((nr - n, n))])
    if exact:
        from .proof import exact as q

        A, B, C, Nq, Mq, Lq, Kq, Jq = (q(X) for X in (mo.A, mo.B, mo.C, N, M, L, K, J))
        G = B * Lq
        F = A - B * Kq * C + G * Jq
        return F, G, Nq * Jq - Mq * C - Jq * F, Nq - Jq * G
    G = mo.B @ L
    F = mo.A - mo.B @ K @ mo.C + G @ J
    return F, G, N @ J - M @ mo.C - J @ F, N - J @ G


def _loose_norm(X, Pfrom_min, Pto):
    """Proven ``||X||_{Pfrom->Pto} <= ||X||_F sqrt(||Pto||_F / λ_min(Pfrom))`` (cheap; for the rounding residue)."""
    from fractions import Fraction

    from .proof import frobenius_squared

    if Pfrom_min <= 0:
        return float("inf")
    val = frobenius_squared(X) * Fraction(math.sqrt(float(frobenius_squared(Pto))) * (1 + 1e-15)) \
        / Fraction(Pfrom_min)
    return math.nextafter(math.sqrt(float(val)) * (1 + 1e-15), math.inf)


def structured_certificate(spec, design):
    """The block-triangular proof of a synthesized design's loop: a :class:`BlockProof`, or ``None``.

    ``None`` when the design carries no synthesis data (``P_feedback``,
    ``S_observer``) or the regulator is smaller than the plant.  The
    rounding residue ``δ`` is first bounded cheaply (Frobenius norms and a
    proven smallest eigenvalue); only if that bound costs the rate is it proved tightly.
    """
    import time

    from .proof import (METHOD, _sym_exact, _to_float, is_positive_definite_exact, lambda_min_lower,
                        norm_estimate, prove_norm_bound)

    cert = design.certificates or {}
    if "P_feedback" not in cert or "S_observer" not in cert:
        return None
    n, nr = spec.n, design.nr
    try:
        P1 = np.array(cert["P_feedback"], dtype=float)
        S = np.array(cert["S_observer"], dtype=float)
    except (TypeError, ValueError):
        return None
    if nr < n or P1.shape != (n, n) or S.shape != (nr, nr):
        return None
    t0 = time.perf_counter()
    method = "block-triangular proof, every block norm by " + METHOD
    blocks, cond = (P1, S), max(_cond(P1), _cond(S))

    def fail(reason):
        return BlockProof(False, float("inf"), *(float("inf"),) * 4, blocks, cond, method, reason,
                          time.perf_counter() - t0)

    if not (np.all(np.isfinite(P1)) and np.all(np.isfinite(S))):
        return fail("the design's P_feedback or S_observer has a non-finite entry")
    P1q, Sq = _sym_exact(P1), _sym_exact(S)
    for name, Pq in (("P_feedback", P1q), ("S_observer", Sq)):
        if not is_positive_definite_exact(Pq):
            return fail(f"the design's {name} is not proved positive definite")
    p1_min, s_min = lambda_min_lower(P1q), lambda_min_lower(Sq)
    worst = {"a": 0.0, "b": 0.0, "g": 0.0, "delta": 0.0}
    couplings = []
    for i, mo in enumerate(spec.modes):
        args = (mo, design.N[i], design.M[i], design.L[i], design.K[i], n)
        flt, ex = _blocks(*args, exact=False), _blocks(*args, exact=True)
        # the diagonal blocks: F in the P1 norm, H in the S norm, each proved tightly
        for key, k, (Pf, Pfq) in (("a", 0, (P1, P1q)), ("b", 3, (S, Sq))):
            est = norm_estimate(flt[k], Pf, Pf)
            c = prove_norm_bound(ex[k], Pfq, Pfq, est)
            if not math.isfinite(c):
                return fail(f"block norm {key} of mode {i + 1} (estimate {est:.6g}) not proved")
            worst[key] = max(worst[key], c)
        couplings.append((flt[1], ex[1], ex[2]))
        # the coupling and the rounding residue enter only through g * delta: cheap bounds first
        worst["g"] = max(worst["g"], _loose_norm(ex[1], s_min, P1q))
        worst["delta"] = max(worst["delta"], _loose_norm(ex[2], p1_min, Sq))
    rate = _rho_upper(worst["a"], worst["b"], worst["g"], worst["delta"])
    top = max(worst["a"], worst["b"])
    if rate > top + 1e-5 * (1 - top):  # the cheap bounds cost more than 1e-5 of the margin: prove them tightly
        loose = (worst["g"], worst["delta"])
        worst["g"] = worst["delta"] = 0.0
        for i, (Gf, Gq, Dq) in enumerate(couplings):
            # (key, float block, exact block, P_from, P_to); the residue is estimated from its exact value
            for key, Xf, Xq, (Pf, Pfq), (Pt, Ptq) in (("g", Gf, Gq, (S, Sq), (P1, P1q)),
                                                      ("delta", _to_float(Dq), Dq, (P1, P1q), (S, Sq))):
                est = norm_estimate(Xf, Pf, Pt)
                c = prove_norm_bound(Xq, Pfq, Ptq, est)
                if not math.isfinite(c):
                    return fail(f"block norm {key} of mode {i + 1} (estimate {est:.6g}) not proved")
                worst[key] = max(worst[key], c)
        worst["g"], worst["delta"] = min(worst["g"], loose[0]), min(worst["delta"], loose[1])
        rate = _rho_upper(worst["a"], worst["b"], worst["g"], worst["delta"])
    ok = rate <= 1.0 - RATE_MARGIN
    reason = "" if ok else (f"proven block rate {rate:.7f} is not below 1 - {RATE_MARGIN:g} (feedback "
                            f"{worst['a']:.6f}, observer {worst['b']:.6f}, coupling {worst['g']:.3g}, "
                            f"residue {worst['delta']:.3g})")
    return BlockProof(ok, rate, worst["a"], worst["b"], worst["g"], worst["delta"], blocks, cond, method, reason,
                      time.perf_counter() - t0)
