"""Independent verification of any switching regulator against a spec.

Checks, never trusting a solver's word:

1. stability of plant + regulator with the exosystem off under arbitrary
   switching, by one of two certificate kinds, each re-checked by
   eigenvalues in numpy under the tolerance policy of
   :mod:`regulator_fmu.certificates` (the one synthesis uses):

   - ``"common quadratic"``: one ``P > 0`` with ``Â_i^T P Â_i < rate^2 P``
     for every mode (the block-triangular ``"structured"`` certificate of a
     synthesized design, else an LMI, solved in the given coordinates and,
     if that fails, in balanced ones);
   - ``"switched quadratic"``: ``P_1, ..., P_N > 0`` with
     ``Â_i^T P_j Â_i < rate^2 P_i`` for all ``i, j`` (Daafouz, Riedinger and
     Iung 2002), less conservative than one common ``P``;

2. bounds on the joint spectral radius of ``{Â_i}``: a lower bound from
   spectral radii of all primitive products (Lyndon words) of length up to
   ``depth``, within a time budget, with the word that attains it (a bound
   ``>= 1`` proves instability for the periodic switching signal repeating
   that word), and an upper bound, the certified rate;
3. the structural part, as residuals: the closed-loop regulator equations
   with a common ``Π_cl`` (``e -> 0`` for every exosystem signal and every
   switching signal once the loop is stable) and, for synthesized designs,
   ``(A_e,i + B_e,i F_e,i) V ⊆ V`` and ``V ⊆ ker E_e,i``.
"""

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import matrix_balance

from plant_fmu.errors import SpecError

from . import sdp
from . import subspaces as sp
from .runtime import Progress, blas_threads
from .certificates import (check_certificate, check_switched_certificate,
                           common_lyapunov_margins)

__all__ = ["Verification", "verify", "closed_loop_matrices", "jsr_lower_bound", "find_common_lyapunov",
           "find_switched_lyapunov", "structured_certificate", "STRUCTURAL_TOL", "JSR_MAX_SECONDS"]

STRUCTURAL_TOL = 1e-8
JSR_MAX_SECONDS = 30.0

COMMON, SWITCHED, NONE = "common quadratic", "switched quadratic", "none"


@dataclass(frozen=True, eq=False)
class Verification:
    """Verdict of :func:`verify`.

    Attributes
    ----------
    certified : bool
        Stability certified and structural residual at most ``STRUCTURAL_TOL``.
    stable_certified : bool
        A certificate passed the eigenvalue check and the tolerance policy.
    regulates : bool
        Structural residual at most ``STRUCTURAL_TOL``.
    certificate_kind : str
        ``"common quadratic"``, ``"switched quadratic"`` or ``"none"``.
    certificate_source : str
        ``"structured"`` (block-triangular certificate from the design's
        synthesis data), ``"lmi"``, ``"lmi, balanced coordinates"`` or ``"none"``.
    lyapunov_matrices : tuple of ndarray
        The certificate: ``(P,)`` for a common one, ``(P_1, ..., P_N)`` for a
        switched one (in the loop's coordinates), empty without one.
    lyapunov : ndarray or None
        ``P`` of a common certificate (``None`` otherwise).
    condition_number : float or None
        Largest condition number of the checked matrices.
    margins : tuple of float
        Largest eigenvalue of ``Â_i^T P_j Â_i - P_i`` per checked pair (all negative).
    jsr_lower, jsr_upper : float
        JSR bounds (``jsr_upper`` is ``None`` without a certificate).
    witness : tuple of int
        A primitive word of modes (1-based) whose product attains ``jsr_lower``.
    depth : int
        Longest product length examined completely.
    depth_requested : int
    jsr_complete : bool
        False when the time budget stopped the search before ``depth_requested``.
    structural_residual : float
        Largest of the residuals in ``residuals``.
    residuals : dict
        Name -> value.
    reason : str
        Empty when certified; otherwise why not.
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
    certificate_kind: str = NONE
    lyapunov_matrices: tuple = ()
    condition_number: float = None
    depth_requested: int = None
    jsr_complete: bool = True
    reason: str = ""

    def to_dict(self):
        """JSON form (without the matrices)."""
        return {
            "certified": self.certified,
            "stable_certified": self.stable_certified,
            "regulates": self.regulates,
            "certificate_kind": self.certificate_kind,
            "certificate_source": self.certificate_source,
            "condition_number": self.condition_number,
            "margins": list(self.margins),
            "jsr_lower": self.jsr_lower,
            "jsr_upper": self.jsr_upper,
            "witness": list(self.witness),
            "depth": self.depth,
            "depth_requested": self.depth_requested,
            "jsr_complete": self.jsr_complete,
            "structural_residual": self.structural_residual,
            "residuals": dict(self.residuals),
            "reason": self.reason,
        }

    def text(self):
        """Human-readable verdict."""
        if self.stable_certified:
            how = (f" ({self.certificate_kind} Lyapunov function from the {self.certificate_source} certificate, "
                   f"eigenvalue-checked, condition number {self.condition_number:.1e})")
        else:
            how = ""
        searched = f"products up to length {self.depth}"
        if not self.jsr_complete:
            searched += f" of the requested {self.depth_requested}: the time budget ran out"
        lines = [
            ("CERTIFIED" if self.certified else "NOT CERTIFIED")
            + f": closed loop {'stable under arbitrary switching' if self.stable_certified else 'not certified stable'}"
            + how,
            f"  JSR lower bound {self.jsr_lower:.6f} (word {' '.join(map(str, self.witness))}, {searched})"
            + ("  -> unstable for the periodic signal repeating this word" if self.jsr_lower >= 1 else ""),
            "  JSR upper bound " + (f"{self.jsr_upper:.6f} (certified rate)" if self.jsr_upper is not None else "none"),
            f"  structural residual {self.structural_residual:.2e} "
            + ("(error -> 0 for every exosystem signal)" if self.regulates else "(the loop does NOT regulate)"),
        ]
        for k, v in self.residuals.items():
            lines.append(f"    {k}: {v:.2e}")
        if self.reason:
            lines.append(f"  why not certified: {self.reason}")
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


@dataclass(frozen=True)
class _JSRSearch:
    bound: float
    word: tuple
    depth: int
    depth_requested: int
    complete: bool


def _is_lyndon(w):
    """True when ``w`` is strictly smaller than each of its proper rotations (so primitive)."""
    return all(w < w[s:] + w[:s] for s in range(1, len(w)))


def _validate_depth(depth):
    if depth is None:
        return None
    if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)) or depth < 1:
        raise SpecError(f"the JSR depth must be a positive integer; got {depth!r}")
    return int(depth)


def _jsr_search(As, depth=None, max_words=4096, max_seconds=None):
    N = len(As)
    depth = _validate_depth(depth)
    if depth is None:
        depth = 1 if N == 1 else max(1, min(12, int(np.floor(np.log(max_words) / np.log(N)))))
    t0 = time.perf_counter()
    d = As[0].shape[0]
    best, word = -1.0, (1,)
    done = 0
    # depth-first over words: memory O(depth d^2); lengths are completed one by one
    for k in range(1, depth + 1):
        stopped = False
        stack = [((j,), As[j]) for j in reversed(range(N))]
        while stack:
            w, prod = stack.pop()
            if len(w) == k:
                if _is_lyndon(w):
                    rho = float(np.max(np.abs(np.linalg.eigvals(prod)))) ** (1.0 / k) if d else 0.0
                    if rho > best + 1e-12:
                        best, word = rho, w
                if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
                    stopped = True
                    break
                continue
            for j in reversed(range(N)):
                stack.append((w + (j,), As[j] @ prod))
        if stopped:
            break
        done = k
    return _JSRSearch(bound=best, word=tuple(j + 1 for j in word), depth=max(done, 1) if done else 0,
                      depth_requested=depth, complete=done == depth)


def jsr_lower_bound(As, depth=None, max_words=4096, max_seconds=None):
    """Lower bound on the joint spectral radius from products of length up to ``depth``.

    Only primitive words are examined, one per rotation class (Lyndon
    words): a power of a shorter word has the same ``ρ^(1/k)``, and rotations
    have the same spectrum.  The witness word is therefore primitive.

    Parameters
    ----------
    As : sequence of ndarray
    depth : int, optional
        Longest word length (a positive integer); default the largest length
        with at most ``max_words`` words (at most 12).
    max_words : int
    max_seconds : float, optional
        Time budget; the search stops within the length it is on, and the
        returned depth is the last length examined completely.

    Returns
    -------
    (bound, word, depth)
        ``word`` a tuple of 1-based modes.

    Raises
    ------
    SpecError
        When ``depth`` is not a positive integer.
    """
    res = _jsr_search(As, depth, max_words, max_seconds)
    return res.bound, res.word, res.depth


def structured_certificate(spec, design):
    """Common P from the block-triangular structure of a synthesized design: ``(P, CertificateCheck)`` or None.

    In coordinates ``(z, ε) = (x, x_r - [x; 0])`` the loop is
    ``[[A_i + B_i F_x,i, B_i F_e,i], [0, A_e,i + G_e,i E_e,i]]``; with the LMI
    matrices ``P_1`` and ``S``, ``diag(P_1, k S)`` is a common Lyapunov matrix
    for ``k`` large enough.  The ``k`` with the smallest rate that passes the
    tolerance policy is taken (else the best failing one, for its reason).
    Returns ``None`` when the design carries no synthesis data.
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
    # normalise both blocks to unit smallest eigenvalue so that k weighs them fairly
    P1 = P1 / np.linalg.eigvalsh(0.5 * (P1 + P1.T))[0]
    S = S / np.linalg.eigvalsh(0.5 * (S + S.T))[0]
    best = None
    for k in 10.0 ** np.arange(-2, 9):
        Pz = T.T @ np.block([[P1, np.zeros((n, nr))], [np.zeros((nr, n)), k * S]]) @ T
        chk = check_certificate(Pz, As)
        key = (not chk.ok, chk.rate)
        if best is None or key < best[0]:
            best = (key, Pz, chk)
    return best[1], best[2]


def _balance(As):
    """Diagonal ``D`` (powers of 2) with ``D^-1 A_i D`` balanced; the scaling is exact in floating point."""
    S = sum(np.abs(A) for A in As)
    _, (scale, _) = matrix_balance(S, permute=False, separate=True)
    return scale


def _bisect(solve, lower, first, steps):
    """``solve(alpha) -> (X, check) or None``; first at ``first``, then ``steps`` bisection steps downwards."""
    best = solve(first)
    if best is None:
        return None
    lo, hi = max(0.0, min(lower, best[1].rate)), best[1].rate
    for _ in range(steps):
        if hi - lo < 1e-4:
            break
        mid = 0.5 * (lo + hi)
        got = solve(mid)
        if got is None:
            lo = mid
        else:
            hi = min(mid, got[1].rate)
            if got[1].rate < best[1].rate:
                best = got
    return best


def _common_lmi(As, lower, steps, eps, force):
    d = As[0].shape[0]
    sdp.check_size("common Lyapunov LMI", (d,), [d] * len(As), force=force)

    def solve(alpha):
        cons = tuple((sdp.Term(0, 1.0, A.T), sdp.Term(0, -alpha ** 2, np.eye(d))) for A in As)
        res = sdp.solve_lmi(sdp.LMIProblem(dims=(d,), constraints=cons, eps=eps), reltol=1e-5, feastol=1e-7)
        if res.X is None:
            return None
        chk = check_certificate(res.X[0], As)
        return (res.X[0], chk) if chk.ok else None

    return _bisect(solve, lower, 1.0 - 1e-5, steps)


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
        return (res.X, chk) if chk.ok else None

    return _bisect(solve, lower, 1.0 - 1e-5, steps)


def _search(As, lower, steps, eps, force, lmi):
    """Try ``lmi`` in the given coordinates, then in balanced ones; ``(mats, check, coordinates)`` or None."""
    got = lmi(As, lower, steps, eps, force)
    if got is not None:
        return got[0], got[1], "original"
    D = _balance(As)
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
    back.  An answer counts only if it passes :func:`check_certificate`.

    Raises
    ------
    LMISizeError
        When the LMI would not fit in memory and ``force`` is false.
    """
    got = _search(As, lower, steps, eps, force, _common_lmi)
    return None if got is None else (got[0], got[1].rate)


def find_switched_lyapunov(As, lower=0.0, steps=6, eps=1e-9, force=False):
    """Search switched quadratic Lyapunov matrices ``P_i``; return ``(Ps, rate)`` or ``None``.

    Solves ``Â_i^T P_j Â_i - alpha^2 P_i <= -eps I`` for all ``i, j`` and
    ``P_i >= I`` (Daafouz, Riedinger and Iung 2002), with the same bisection
    and balancing as :func:`find_common_lyapunov`; checked by
    :func:`check_switched_certificate`.
    """
    got = _search(As, lower, steps, eps, force, _switched_lmi)
    return None if got is None else (got[0], got[1].rate)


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


def verify(spec, design, depth=None, use_lmi=True, switched=True, max_seconds=JSR_MAX_SECONDS, force=False,
           progress=None):
    """Verify ``design`` on ``spec`` (any regulator, synthesized here or not).

    Parameters
    ----------
    spec : SwitchingSystem
    design : Design
    depth : int, optional
        Longest product length for the JSR lower bound (a positive integer).
    use_lmi : bool
        Search a common Lyapunov matrix by LMI when the structured
        certificate is not available or fails.
    switched : bool
        When no common quadratic Lyapunov function is found, search a switched
        one (``P_i`` per mode).
    max_seconds : float or None
        Time budget of the JSR search (the result says how far it got).
    force : bool
        Solve LMIs even when they look too large for the free memory.
    progress : callable, optional
        Called as ``progress(phase, elapsed_seconds)`` when a phase starts.

    Returns
    -------
    Verification

    Raises
    ------
    SpecError
        When ``depth`` is not a positive integer.
    LMISizeError
        When a needed LMI would not fit in memory and ``force`` is false.
    """
    from plant_fmu.spec import SwitchingSystem
    from plant_fmu.validate import expect_type, positive_number

    from .design import Design

    expect_type(spec, SwitchingSystem, "spec", "a SwitchingSystem (load_spec(path) reads a spec file)")
    expect_type(design, Design, "design", "a Design (load_design(path) reads a design file)")
    positive_number(max_seconds, "max_seconds", unit="seconds")
    depth = _validate_depth(depth)
    design.check_against(spec)
    with blas_threads():
        return _verify(spec, design, depth, use_lmi, switched, max_seconds, force, Progress(progress))


def _verify(spec, design, depth, use_lmi, switched, max_seconds, force, progress):
    loops = closed_loop_matrices(spec, design)
    As = [c[0] for c in loops]
    progress("JSR lower bound")
    jsr = _jsr_search(As, depth, max_seconds=max_seconds)
    lower = jsr.bound
    progress("structured certificate")
    kind, source, mats, check = NONE, "none", (), None
    reasons = []
    got = structured_certificate(spec, design)
    if got is not None:
        if got[1].ok:
            kind, source, mats, check = COMMON, "structured", (got[0],), got[1]
        else:
            reasons.append(f"structured certificate: {got[1].reason}")
    if check is None and lower >= 1:
        reasons.append(f"JSR lower bound {lower:.6f} >= 1: unstable for the periodic signal repeating the word "
                       + " ".join(map(str, jsr.word)))
    elif check is None and use_lmi:
        progress("common Lyapunov LMI")
        found = _search(As, lower, 8, 1e-9, force, _common_lmi)
        if found is not None:
            kind, mats, check = COMMON, (found[0],), found[1]
            source = "lmi" if found[2] == "original" else "lmi, balanced coordinates"
        else:
            reasons.append("no common quadratic Lyapunov function found (also in balanced coordinates)")
            if switched and len(As) > 1:
                progress("switched Lyapunov LMI")
                found = _search(As, lower, 6, 1e-9, force, _switched_lmi)
                if found is not None:
                    kind, mats, check = SWITCHED, tuple(found[0]), found[1]
                    source = "lmi" if found[2] == "original" else "lmi, balanced coordinates"
                else:
                    reasons.append("no switched quadratic Lyapunov function found")
    elif check is None:
        reasons.append("no certificate available (LMI search disabled)")
    stable = check is not None and check.ok
    if kind == COMMON:
        margins = tuple(common_lyapunov_margins(mats[0], As))
    elif kind == SWITCHED:
        margins = tuple(float(np.linalg.eigvalsh(A.T @ Pj @ A - mats[i])[-1])
                        for i, A in enumerate(As) for Pj in mats)
    else:
        margins = ()

    progress("structural residuals")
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
    if not regulates:
        reasons.append(f"structural residual {structural:.1e} > {STRUCTURAL_TOL:g}")
    certified = bool(stable and regulates)
    return Verification(certified=certified, stable_certified=bool(stable), regulates=regulates,
                        lyapunov=mats[0] if kind == COMMON else None, certificate_source=source, margins=margins,
                        jsr_lower=lower, jsr_upper=check.rate if stable else None, witness=jsr.word,
                        depth=jsr.depth, structural_residual=structural, residuals=residuals,
                        certificate_kind=kind if stable else NONE, lyapunov_matrices=tuple(mats) if stable else (),
                        condition_number=check.condition if stable else None, depth_requested=jsr.depth_requested,
                        jsr_complete=jsr.complete, reason="" if certified else "; ".join(reasons))
