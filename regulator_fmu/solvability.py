"""Solvability of the regulator problem with quadratic stability (the paper's Theorem 2).

:func:`check_solvability` computes, for a spec:

- ``V*_R``, the maximal robust controlled invariant subspace of the extended
  system contained in ``K = ∩_i ker E_e,i``;
- condition (i): ``V*_R + P = X_e``;
- condition (ii): ``V*_R ∩ P`` is internally quadratically stabilizable
  (an LMI in reduced coordinates);
- the common-Π regulator equations ``A_i Π + B_i Γ_i + D_i = Π A_g,i``,
  ``C_i Π = E_g,i`` (existence of ``V = Im [Π; I]``, ``V ⊕ P = X_e``);
- the standing assumptions: quadratic stabilizability of the plant by
  mode-dependent state feedback and quadratic detectability of the extended
  system through ``e`` by mode-dependent output injection (both LMIs, whose
  gains the synthesis then uses).
"""

from dataclasses import dataclass, field

import numpy as np

from plant_fmu.errors import SolverError, SpecError

from . import subspaces as sp
from .runtime import Progress, blas_threads
from .lmi import LMIOptions, GainResult, output_injection_gains, state_feedback_gains

__all__ = ["Condition", "RegulatorEquations", "SolvabilityReport", "solve_regulator_equations", "check_solvability"]


@dataclass(frozen=True)
class Condition:
    """One solvability condition with the numbers behind the verdict.

    Attributes
    ----------
    key : str
        Short identifier (``"i"``, ``"ii"``, ``"regulator_equations"``,
        ``"stabilizability"``, ``"detectability"``).
    title : str
        What is checked, in words.
    holds : bool
    detail : str
        The numbers, or why it failed.
    required : bool
        Whether the verdict depends on it.  Condition (ii) is reported but not
        required: the observer-based construction stabilizes the plant side
        with full state feedback, not with friends of ``V*_R`` (see
        ``docs/method.md``; the worked example fails (ii) and is solved).
    """

    key: str
    title: str
    holds: bool
    detail: str
    required: bool = True

    @property
    def tag(self):
        """``"ok"``, ``"FAILS"`` (required and not holding) or ``"info"`` (not required, not holding)."""
        return "ok" if self.holds else ("FAILS" if self.required else "info")

    def to_dict(self):
        return {"key": self.key, "title": self.title, "holds": self.holds, "required": self.required,
                "detail": self.detail}


@dataclass(frozen=True, eq=False)
class RegulatorEquations:
    """Solution of the common-Π regulator equations.

    Attributes
    ----------
    Pi : ndarray (n, ng)
    Gammas : tuple of ndarray (m, ng), one per mode
    residual : float
        ``||M θ - b|| / max(1, ||b||)`` of the stacked linear system.
    unknowns, equations, rank : int
    unique : bool
        ``rank == unknowns``.
    solvable : bool
        Residual below ``tol``.
    """

    Pi: np.ndarray
    Gammas: tuple
    residual: float
    unknowns: int
    equations: int
    rank: int
    unique: bool
    solvable: bool


def solve_regulator_equations(spec, tol=1e-9):
    """Solve ``A_i Π + B_i Γ_i + D_i = Π A_g,i`` and ``C_i Π = E_g,i`` for all modes.

    The equations are linear in ``θ = [vec Π; vec Γ_1; ...; vec Γ_N]``
    (column-major ``vec``) and are solved by least squares on their
    Kronecker form; the minimum-norm solution is returned when not unique.
    """
    n, m, p, ng, N = spec.n, spec.m, spec.p, spec.ng, spec.n_modes
    n_pi, n_g = n * ng, m * ng
    unknowns = n_pi + N * n_g
    rows_per_mode = n * ng + p * ng
    M = np.zeros((N * rows_per_mode, unknowns))
    b = np.zeros(N * rows_per_mode)
    In, Ig = np.eye(n), np.eye(ng)
    for i, mo in enumerate(spec.modes):
        r0 = i * rows_per_mode
        M[r0:r0 + n * ng, :n_pi] = np.kron(Ig, mo.A) - np.kron(mo.Ag.T, In)
        M[r0:r0 + n * ng, n_pi + i * n_g: n_pi + (i + 1) * n_g] = np.kron(Ig, mo.B)
        b[r0:r0 + n * ng] = -mo.D.reshape(-1, order="F")
        M[r0 + n * ng:r0 + rows_per_mode, :n_pi] = np.kron(Ig, mo.C)
        b[r0 + n * ng:r0 + rows_per_mode] = mo.Eg.reshape(-1, order="F")
    theta, _, rank, s = np.linalg.lstsq(M, b, rcond=None)
    smax = s[0] if s.size else 0.0
    rank = int(np.sum(s > sp.RANK_RTOL * max(1.0, smax)))
    residual = float(np.linalg.norm(M @ theta - b) / max(1.0, np.linalg.norm(b)))
    Pi = theta[:n_pi].reshape((n, ng), order="F")
    Gammas = tuple(theta[n_pi + i * n_g: n_pi + (i + 1) * n_g].reshape((m, ng), order="F") for i in range(N))
    return RegulatorEquations(Pi=Pi, Gammas=Gammas, residual=residual, unknowns=unknowns,
                              equations=M.shape[0], rank=rank, unique=rank == unknowns,
                              solvable=residual <= tol)


def _internal_dynamics(spec, V, R):
    """Reduced matrices (Λ0_i, B_red,i) of the internal dynamics on R = V ∩ P.

    Friends ``F_i`` of ``V`` act on ``R`` as ``Λ_i = Λ0_i + B_red,i Θ_i`` with
    ``Θ_i`` free: ``A_e,i R + B_e,i U ⊆ V`` fixes ``U`` up to ``ker``-part
    ``W_i = B_e,i^{-1}(V)``.
    """
    Ae, Be, _ = spec.extended()
    Vperp = sp.complement(V)
    L0, Bred = [], []
    for A, B in zip(Ae, Be):
        target = A @ R
        if Vperp.shape[1]:
            U0 = np.linalg.lstsq(Vperp.T @ B, -Vperp.T @ target, rcond=None)[0]
            Wi = sp.kernel(Vperp.T @ B)
        else:
            U0 = np.zeros((B.shape[1], R.shape[1]))
            Wi = np.eye(B.shape[1])
        L0.append(R.T @ (target + B @ U0))
        Bred.append(R.T @ B @ Wi)
    return L0, Bred


@dataclass(frozen=True, eq=False)
class SolvabilityReport:
    """Everything :func:`check_solvability` found.

    Attributes
    ----------
    conditions : tuple of Condition
        In order: (i), (ii), regulator equations, stabilizability, detectability.
    V_R_star, P, K, V : ndarray
        Orthonormal bases (``V`` is ``[Π; I]``, not orthonormalised; ``None``
        when the regulator equations have no solution).
    V_R_star_steps : tuple of int
        ``dim V_k`` along the algorithm.
    regulator_equations : RegulatorEquations
    feedback, observer : GainResult or None
        The state feedback ``F_x,i`` and output injection ``G_e,i`` of the
        standing assumptions (``None`` when that LMI failed).
    comparisons : dict
        Largest principal angles (degrees) to the spec's published subspaces.
    """

    conditions: tuple
    V_R_star: np.ndarray
    V_R_star_steps: tuple
    P: np.ndarray
    K: np.ndarray
    V: np.ndarray
    regulator_equations: RegulatorEquations
    feedback: GainResult = None
    observer: GainResult = None
    comparisons: dict = field(default_factory=dict)

    @property
    def solvable(self):
        """True when every required condition holds."""
        return all(c.holds for c in self.conditions if c.required)

    @property
    def failed(self):
        """The required conditions that do not hold."""
        return tuple(c for c in self.conditions if c.required and not c.holds)

    def condition(self, key):
        """The condition with the given key."""
        for c in self.conditions:
            if c.key == key:
                return c
        raise KeyError(key)

    def text(self):
        """A human-readable report, one line per condition."""
        lines = []
        for c in self.conditions:
            lines.append(f"[{c.tag}] {c.title}: {c.detail}")
        for name, angle in self.comparisons.items():
            lines.append(f"       largest principal angle between {name}: {angle:.2e} degrees")
        lines.append("solvable" if self.solvable else
                     "NOT solvable: " + "; ".join(c.title for c in self.failed))
        return "\n".join(lines)

    def to_dict(self):
        """JSON form (conditions and numbers; bases as nested lists)."""
        eqs = self.regulator_equations
        return {
            "solvable": self.solvable,
            "conditions": [c.to_dict() for c in self.conditions],
            "dim_V_R_star": sp.dim(self.V_R_star),
            "V_R_star_steps": list(self.V_R_star_steps),
            "V_R_star": self.V_R_star.tolist(),
            "regulator_equations": {"unknowns": eqs.unknowns, "equations": eqs.equations, "rank": eqs.rank,
                                    "residual": eqs.residual, "unique": eqs.unique},
            "comparisons_deg": dict(self.comparisons),
        }


INTERNAL_AUTO_MAX_DIM = 30


def check_solvability(spec, feedback_options=None, observer_options=None, internal="auto", progress=None):
    """Check every condition of the regulator problem with quadratic stability.

    The cheap conditions come first: when condition (i) or the regulator
    equations fail, no LMI is solved (the LMI conditions are then reported as
    not computed).

    Parameters
    ----------
    spec : SwitchingSystem
    feedback_options, observer_options : LMIOptions, optional
        Options of the state-feedback and output-injection LMIs.
    internal : {"auto", True, False}
        Whether to solve the LMI of condition (ii), which is reported but not
        required: ``"auto"`` solves it when ``dim V*_R ∩ P <= 30`` (it costs as
        much as the gain LMIs on large systems).
    progress : callable, optional
        Called as ``progress(phase, elapsed_seconds)`` when a phase starts.

    Returns
    -------
    SolvabilityReport
        Never raises for an unsolvable problem: the report says what failed.

    Raises
    ------
    LMISizeError
        When an LMI would not fit in memory (``LMIOptions.force`` overrides).
    """
    if internal not in ("auto", True, False):
        raise SpecError(f"internal must be 'auto', True or False; got {internal!r}")
    with blas_threads():
        return _check_solvability(spec, feedback_options, observer_options, internal,
                                  progress if isinstance(progress, Progress) else Progress(progress))


def _not_computed(key, title, why):
    return Condition(key, title, False, f"not computed: {why}", required=False)


TITLES = {
    "ii": "condition (ii) V*_R ∩ P internally quadratically stabilizable",
    "stabilizability": "plant quadratically stabilizable by mode-dependent state feedback",
    "detectability": "extended system quadratically detectable through e by mode-dependent injection",
}


def _check_solvability(spec, feedback_options, observer_options, internal, progress):
    n, ng, n_e = spec.n, spec.ng, spec.n_e
    progress("subspaces")
    Ae, Be, Ee = spec.extended()
    K = sp.intersection(*[sp.kernel(E) for E in Ee])
    V_R, steps = sp.max_robust_controlled_invariant(Ae, Be, K, return_steps=True)
    P = sp.plant_subspace(n, ng)

    total = sp.dim(sp.subspace_sum(V_R, P))
    c1 = total == n_e
    cond_i = Condition(
        "i", "condition (i) V*_R + P = X_e", c1,
        f"dim V*_R = {sp.dim(V_R)} (dim ker E_e = {sp.dim(K)}), dim(V*_R + P) = {total} of {n_e}"
        + ("" if c1 else f"; {n_e - total} exosystem direction(s) cannot be followed with e = 0 in every mode "
                         "(too few inputs, or a reference the plant cannot reproduce)"),
    )

    progress("regulator equations")
    eqs = solve_regulator_equations(spec)
    V = np.vstack([eqs.Pi, np.eye(ng)]) if eqs.solvable else None
    if eqs.solvable:
        detail = (f"{eqs.unknowns} unknowns, {eqs.equations} equations, rank {eqs.rank}, residual {eqs.residual:.1e}, "
                  + ("unique solution" if eqs.unique else "solution not unique (minimum-norm one used)"))
    else:
        detail = (f"no common Π: least-squares residual {eqs.residual:.2e} with {eqs.unknowns} unknowns, rank "
                  f"{eqs.rank}; no steady state x = Π xg keeps e = 0 in every mode, so no robust controlled "
                  "invariant complement V of P exists inside V*_R")
    cond_eq = Condition("regulator_equations",
                        "regulator equations with a common Π (V = Im[Π; I] robust controlled invariant)",
                        eqs.solvable, detail)

    # the LMIs only when the cheap conditions hold
    cheap_fail = [c.key for c in (cond_i, cond_eq) if not c.holds]
    why = ("condition " + " and ".join("(i)" if k == "i" else "the regulator equations" for k in cheap_fail)
           + " fail" + ("s" if len(cheap_fail) == 1 else "") + ", so no LMI was solved")

    R = sp.intersection(V_R, P)
    if cheap_fail:
        cond_ii = _not_computed("ii", TITLES["ii"], why)
    elif internal is False or (internal == "auto" and sp.dim(R) > INTERNAL_AUTO_MAX_DIM):
        cond_ii = Condition("ii", TITLES["ii"], True,
                            f"not computed: dim V*_R ∩ P = {sp.dim(R)}"
                            + (f" > {INTERNAL_AUTO_MAX_DIM}" if internal == "auto" else "")
                            + " (informative only; check_solvability(..., internal=True) computes it)",
                            required=False)
    elif sp.dim(R) == 0:
        cond_ii = Condition("ii", TITLES["ii"], True, "V*_R ∩ P = {0}: no internal dynamics")
    else:
        progress("condition (ii) LMI")
        L0, Bred = _internal_dynamics(spec, V_R, R)
        force = bool(feedback_options is not None and feedback_options.force)
        try:
            res = state_feedback_gains(L0, Bred, LMIOptions(alpha=1.0 - 1e-5, gain_objective="max_decay",
                                                            fallback=False, force=force), what="internal dynamics")
            cond_ii = Condition("ii", TITLES["ii"], True,
                                f"dim V*_R ∩ P = {sp.dim(R)}; common Lyapunov function found, "
                                f"certified rate {res.rate:.4f}")
        except SolverError:
            unstab = []
            for i, (L, B) in enumerate(zip(L0, Bred), start=1):
                for lam in np.linalg.eigvals(L):
                    if abs(lam) >= 1 - 1e-9 and np.linalg.matrix_rank(
                            np.hstack([L - lam * np.eye(L.shape[0]), B]), 1e-8) < L.shape[0]:
                        unstab.append(f"mode {i}: {lam:.4f}")
            per_mode = ("uncontrollable unstable internal eigenvalues " + ", ".join(unstab) if unstab else
                        "each mode's internal dynamics is stabilizable on its own, but no common quadratic "
                        "Lyapunov function exists for them")
            cond_ii = Condition(
                "ii", TITLES["ii"], False,
                f"dim V*_R ∩ P = {sp.dim(R)}; the LMI is infeasible at rate 0.99999: {per_mode}. Not required by "
                "the observer-based construction, which stabilizes the plant side by full state feedback",
                required=False)

    feedback = observer = None
    if cheap_fail:
        cond_s = _not_computed("stabilizability", TITLES["stabilizability"], why)
        cond_d = _not_computed("detectability", TITLES["detectability"], why)
    else:
        progress("state-feedback LMI")
        try:
            feedback = state_feedback_gains([mo.A for mo in spec.modes], [mo.B for mo in spec.modes],
                                            feedback_options, what="state feedback")
            cond_s = Condition("stabilizability", TITLES["stabilizability"], True,
                               f"rate {feedback.rate:.4f} certified (requested {feedback.alpha_requested:g})"
                               + (f"; {feedback.note}" if feedback.note else ""))
        except SolverError as exc:
            cond_s = Condition("stabilizability", TITLES["stabilizability"], False, str(exc))
        progress("output-injection LMI")
        try:
            observer = output_injection_gains(Ae, Ee, observer_options, what="output injection")
            cond_d = Condition("detectability", TITLES["detectability"], True,
                               f"rate {observer.rate:.4f} certified (requested {observer.alpha_requested:g})"
                               + (f"; {observer.note}" if observer.note else ""))
        except SolverError as exc:
            cond_d = Condition("detectability", TITLES["detectability"], False,
                               str(exc) + "; the error does not reveal every exosystem and plant mode")
    conds = [cond_i, cond_ii, cond_eq, cond_s, cond_d]

    comparisons = {}
    pub = spec.published or {}
    for key, label, mine in (("V_R_star", "V*_R and the published V*_R", V_R), ("V", "V and the published V", V)):
        val = pub.get(key)
        if mine is None or not isinstance(val, dict) or "value" not in val:
            continue
        try:
            ref = np.array(val["value"], dtype=float)
        except (TypeError, ValueError):
            continue
        if ref.ndim == 2 and ref.shape[0] == mine.shape[0] and ref.shape[1] == mine.shape[1]:
            comparisons[label] = float(np.max(sp.principal_angles(mine, ref)))
    return SolvabilityReport(conditions=tuple(conds), V_R_star=V_R, V_R_star_steps=tuple(steps), P=P, K=K, V=V,
                             regulator_equations=eqs, feedback=feedback, observer=observer,
                             comparisons=comparisons)
