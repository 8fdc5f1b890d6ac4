"""Independent verification of any switching regulator against a spec.

Checks, never trusting a solver's word:

1. stability of plant + regulator with the exosystem off under arbitrary
   switching, by a certificate **proved** in exact or verified arithmetic
   (:mod:`regulator_fmu.proof`; "certified" means that proof passed):

   - ``"block-triangular"``: for a synthesized design, the loop in error
     coordinates is proved block by block from the design's feedback and
     observer Lyapunov matrices (:func:`~regulator_fmu.lyapunov.structured_certificate`);
   - ``"common quadratic"``: one ``P > 0`` with ``Â_i^T P Â_i < rate^2 P``
     for every mode (LMI, given coordinates, then balanced ones);
   - ``"switched quadratic"``: ``P_1, ..., P_N > 0`` with
     ``Â_i^T P_j Â_i < rate^2 P_i`` for all ``i, j`` (Daafouz, Riedinger and
     Iung 2002), less conservative than one common ``P``;

2. bounds on the joint spectral radius of ``{Â_i}`` (:mod:`regulator_fmu.jsr`):
   a rigorous lower bound from the best primitive products re-evaluated in
   interval arithmetic (``>= 1`` proves instability for the periodic signal
   repeating the witness word, and then nothing is certified), and the
   proven rate as upper bound, refined by products in the certified norm;
3. the structural part, as residuals: the closed-loop regulator equations
   with a common ``Π_cl`` (``e -> 0`` for every exosystem signal and every
   switching signal once the loop is stable) and, for synthesized designs,
   ``(A_e,i + B_e,i F_e,i) V ⊆ V`` and ``V ⊆ ker E_e,i``.
"""

from dataclasses import dataclass, field

import numpy as np

from plant_fmu.errors import SolverError

from . import subspaces as sp
from .runtime import Progress, blas_threads
from .certificates import RATE_MARGIN
from .closed_loop import closed_loop_matrices, exact_loop_matrices
from .jsr import jsr_lower, jsr_lower_bound, product_upper_bound, validate_depth
from .lyapunov import find_common_lyapunov, find_switched_lyapunov, lmi_search, structured_certificate
from .numerics import sylvester_lstsq
from .proof import prove_common, prove_switched

__all__ = ["Verification", "verify", "closed_loop_matrices", "jsr_lower_bound", "find_common_lyapunov",
           "find_switched_lyapunov", "structured_certificate", "STRUCTURAL_TOL", "JSR_MAX_SECONDS"]

STRUCTURAL_TOL = 1e-8
JSR_MAX_SECONDS = 30.0
#: largest loop order for which the upper bound is refined by products of length 2 in the certified norm
PRODUCT_BOUND_MAX_ORDER = 40

COMMON, SWITCHED, BLOCK, NONE = "common quadratic", "switched quadratic", "block-triangular", "none"


@dataclass(frozen=True, eq=False)
class Verification:
    """Verdict of :func:`verify`.

    Attributes
    ----------
    certified : bool
        Stability proved, no proof of instability, and structural residual at most ``STRUCTURAL_TOL``.
    stable_certified : bool
        A certificate passed its exact proof with a rate ``<= 1 - RATE_MARGIN``.
    regulates : bool
        Structural residual at most ``STRUCTURAL_TOL``.
    certificate_kind : str
        ``"block-triangular"``, ``"common quadratic"``, ``"switched quadratic"`` or ``"none"``.
    certificate_source : str
        ``"structured"`` (the design's synthesis data), ``"lmi"``,
        ``"lmi, balanced coordinates"`` or ``"none"``.
    lyapunov_matrices : tuple of ndarray
        ``(P,)`` for a common certificate, ``(P_1, ..., P_N)`` for a switched
        one, ``(P_feedback, S_observer)`` for a block-triangular one; empty without one.
    lyapunov : ndarray or None
        ``P`` of a common certificate (``None`` otherwise).
    condition_number : float or None
        Largest condition number of the certificate's matrices.
    proof : str
        Which proof ran (empty without a certificate).
    margins : tuple of float
        Largest eigenvalue of ``Â_i^T P_j Â_i - P_i`` per checked pair (common and switched kinds).
    jsr_lower, jsr_upper : float
        Proven JSR bounds (``jsr_upper`` is the proven rate, possibly refined; ``None`` without a certificate).
    jsr_upper_source : str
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
    proof: str = ""
    jsr_upper_source: str = ""

    @property
    def jsr_gap(self):
        """``jsr_upper - jsr_lower`` (``None`` without an upper bound)."""
        return None if self.jsr_upper is None else self.jsr_upper - self.jsr_lower

    def to_dict(self):
        """JSON form (without the matrices)."""
        return {
            "certified": self.certified,
            "stable_certified": self.stable_certified,
            "regulates": self.regulates,
            "certificate_kind": self.certificate_kind,
            "certificate_source": self.certificate_source,
            "proof": self.proof,
            "condition_number": self.condition_number,
            "margins": list(self.margins),
            "jsr_lower": self.jsr_lower,
            "jsr_upper": self.jsr_upper,
            "jsr_upper_source": self.jsr_upper_source,
            "jsr_gap": self.jsr_gap,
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
                   f"proved: {self.proof}; condition number {self.condition_number:.1e})")
        else:
            how = ""
        searched = f"products up to length {self.depth}"
        if self.depth_requested is None:
            searched += " (as far as the search's time budget allowed)"
        elif not self.jsr_complete:
            searched += f" of the requested {self.depth_requested}: the time budget ran out"
        upper = "none"
        if self.jsr_upper is not None:
            upper = f"{self.jsr_upper:.6f} ({self.jsr_upper_source}); gap {self.jsr_gap:.2e}"
        lines = [
            ("CERTIFIED" if self.certified else "NOT CERTIFIED")
            + f": closed loop {'stable under arbitrary switching' if self.stable_certified else 'not certified stable'}"
            + how,
            f"  JSR lower bound {self.jsr_lower:.6f} (proved; word {' '.join(map(str, self.witness))}, {searched})"
            + ("  -> unstable for the periodic signal repeating this word" if self.jsr_lower >= 1 else ""),
            "  JSR upper bound " + upper,
            f"  structural residual {self.structural_residual:.2e} "
            + ("(error -> 0 for every exosystem signal)" if self.regulates else "(the loop does NOT regulate)"),
        ]
        for k, v in self.residuals.items():
            lines.append(f"    {k}: {v:.2e}")
        if self.reason:
            lines.append(f"  why not certified: {self.reason}")
        return "\n".join(lines)


def _closed_loop_regulator_residual(spec, loops):
    """Relative residual of ``A_cl,i Π + B_cl,i = Π A_g,i``, ``C_cl,i Π + D_cl,i = 0`` (common Π)."""
    modes = [(A_cl, None, mo.Ag, -B_cl, C_cl, -D_cl) for (A_cl, B_cl, C_cl, D_cl), mo in zip(loops, spec.modes)]
    return sylvester_lstsq(modes, loops[0][0].shape[0])[2]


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
    SolverError
        When a numerical step fails (non-finite loop matrices, a failed factorisation), with the reason.
    """
    from plant_fmu.spec import SwitchingSystem
    from plant_fmu.validate import expect_type, positive_number

    from .design import Design

    expect_type(spec, SwitchingSystem, "spec", "a SwitchingSystem (load_spec(path) reads a spec file)")
    expect_type(design, Design, "design", "a Design (load_design(path) reads a design file)")
    positive_number(max_seconds, "max_seconds", unit="seconds")
    depth = validate_depth(depth)
    design.check_against(spec)
    with blas_threads():
        try:
            return _verify(spec, design, (depth, max_seconds), (use_lmi, switched, force), Progress(progress))
        except (np.linalg.LinAlgError, ArithmeticError) as exc:
            raise SolverError(f"verification failed numerically: {exc}") from None


def _lmi_certificate(As, exact_loops, lower, force, switched):
    """LMI search (float screen) and exact proof: ``(kind, source, mats, proof, condition) or (None, reason)``."""
    found = lmi_search(As, lower, 6 if switched else 8, force, switched=switched)
    what = "switched" if switched else "common"
    if found is None:
        return None, f"no {what} quadratic Lyapunov function found (also in balanced coordinates)"
    mats = tuple(found[0]) if switched else (found[0],)
    prove = prove_switched if switched else prove_common
    proof = prove(mats if switched else mats[0], exact_loops, found[1].rate, ceiling=1.0 - RATE_MARGIN)
    if not proof.ok:
        return None, f"the LMI's {what} certificate (float rate {found[1].rate:.7f}) failed its exact proof: " \
                     f"{proof.reason}"
    source = "lmi" if found[2] == "original" else "lmi, balanced coordinates"
    return (SWITCHED if switched else COMMON, source, mats, proof, found[1].condition), ""


def _margins(kind, mats, As):
    if kind == COMMON:
        return tuple(float(np.linalg.eigvalsh(A.T @ mats[0] @ A - mats[0])[-1]) for A in As)
    if kind == SWITCHED:
        return tuple(float(np.linalg.eigvalsh(A.T @ Pj @ A - mats[i])[-1]) for i, A in enumerate(As) for Pj in mats)
    return ()


def _structural(spec, design, loops):
    residuals = {"closed-loop regulator equations (common Π_cl)": _closed_loop_regulator_residual(spec, loops)}
    if design.Pi is not None and design.F_e is not None and design.nr == spec.n_e:
        Ae, Be, Ee = spec.extended()
        Vo = sp.orth(np.vstack([design.Pi, np.eye(spec.ng)]))
        inv, ker = 0.0, 0.0
        for i in range(spec.n_modes):
            W = (Ae[i] + Be[i] @ design.F_e[i]) @ Vo
            inv = max(inv, float(np.linalg.norm(W - Vo @ (Vo.T @ W), 2)))
            ker = max(ker, float(np.linalg.norm(Ee[i] @ Vo, 2)))
        residuals["(A_e + B_e F_e) V ⊆ V"] = inv
        residuals["V ⊆ ker E_e"] = ker
    return residuals


def _verify(spec, design, search, options, progress):
    (depth, max_seconds), (use_lmi, switched, force) = search, options
    loops = closed_loop_matrices(spec, design)
    As = [c[0] for c in loops]
    if not all(np.all(np.isfinite(A)) for A in As):
        raise SolverError("the closed-loop matrices have non-finite entries (overflowing or NaN gains)")
    exact_loops = exact_loop_matrices(spec, design)
    progress("JSR lower bound")
    low = jsr_lower(As, depth, max_seconds=max_seconds)
    unstable = low.bound >= 1
    progress("structured certificate")
    cert, reasons = None, []  # cert: (kind, source, mats, proof-like, condition)
    block = structured_certificate(spec, design)
    if block is not None and block.ok and not unstable:
        cert = (BLOCK, "structured", block.blocks, block, block.condition)
    elif block is not None and not block.ok:
        reasons.append(f"structured certificate: {block.reason}")
    if unstable:
        why = (f"JSR lower bound {low.bound:.10f} >= 1, proved in interval arithmetic: unstable for the periodic "
               "signal repeating the word " + " ".join(map(str, low.word)))
        if design.certificates:
            why += ("; the design carries a certificate, which cannot be valid: a proof of stability and a "
                    "proof of instability exclude each other")
        reasons.append(why)
    elif cert is None and use_lmi:
        progress("common Lyapunov LMI")
        cert, why = _lmi_certificate(As, exact_loops, low.bound, force, switched=False)
        if cert is None:
            reasons.append(why)
            if switched and len(As) > 1:
                progress("switched Lyapunov LMI")
                cert, why = _lmi_certificate(As, exact_loops, low.bound, force, switched=True)
                if cert is None:
                    reasons.append(why)
    elif cert is None:
        reasons.append("no certificate available (LMI search disabled)")
    stable = cert is not None and not unstable
    kind, source, mats, proof, cond = cert if stable else (NONE, "none", (), None, None)
    upper, upper_source = (proof.rate, f"proven rate of the {kind} certificate") if stable else (None, "")
    if kind == COMMON and As[0].shape[0] <= PRODUCT_BOUND_MAX_ORDER:
        progress("JSR upper bound")
        u2 = product_upper_bound(As, mats[0], 2, max_seconds=min(5.0, max_seconds or 5.0), exact_As=exact_loops)
        if u2 < upper:
            upper, upper_source = u2, "products of length 2 in the certified norm, proved"

    progress("structural residuals")
    residuals = _structural(spec, design, loops)
    structural = max(residuals.values())
    regulates = structural <= STRUCTURAL_TOL
    if not regulates:
        reasons.append(f"structural residual {structural:.1e} > {STRUCTURAL_TOL:g}")
    certified = bool(stable and regulates)
    return Verification(certified=certified, stable_certified=stable, regulates=regulates,
                        lyapunov=mats[0] if kind == COMMON else None, certificate_source=source,
                        margins=_margins(kind, mats, As), jsr_lower=low.bound, jsr_upper=upper, witness=low.word,
                        depth=low.depth, structural_residual=structural, residuals=residuals, certificate_kind=kind,
                        lyapunov_matrices=tuple(mats), condition_number=cond, depth_requested=low.depth_requested,
                        jsr_complete=low.complete, reason="" if certified else "; ".join(reasons),
                        proof=proof.method if stable else "", jsr_upper_source=upper_source)
