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

Condition (i) and the common-Π regulator equations are *necessary*: when one
fails, the problem is not solvable.  The two standing assumptions are
*sufficient assumptions of this construction*: when one fails, the
observer-based regulator cannot be built, which does not prove that no
regulator exists.  Before any check the exosystem is made minimal: states
that drive nothing and are seen nowhere (the unobservable subspace of
``(Ag_i, [Eg_i; D_i])``, common to every mode) are removed.
"""

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from plant_fmu.errors import SolverError, SpecError

from . import subspaces as sp
from .runtime import Progress, blas_threads
from .lmi import LMIOptions, GainResult, output_injection_gains, state_feedback_gains
from .numerics import sylvester_lstsq

__all__ = ["Condition", "RegulatorEquations", "SolvabilityReport", "solve_regulator_equations", "check_solvability",
           "minimal_exosystem"]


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
    necessary : bool
        True for a necessary condition of the problem (its failure means
        "not solvable"); False for a sufficient assumption of this construction.
    """

    key: str
    title: str
    holds: bool
    detail: str
    required: bool = True
    necessary: bool = True

    @property
    def tag(self):
        """``"ok"``, ``"FAILS"`` (required and not holding) or ``"info"`` (not required, not holding)."""
        return "ok" if self.holds else ("FAILS" if self.required else "info")

    def to_dict(self):
        return {"key": self.key, "title": self.title, "holds": self.holds, "required": self.required,
                "necessary": self.necessary, "detail": self.detail}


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
    modes = [(mo.A, mo.B, mo.Ag, -mo.D, mo.C, mo.Eg) for mo in spec.modes]
    Pi, Gammas, residual, unknowns, equations, s = sylvester_lstsq(modes, spec.n)
    smax = s[0] if s.size else 0.0
    rank = int(np.sum(s > sp.RANK_RTOL * max(1.0, smax)))
    Gammas = tuple(Gammas)
    return RegulatorEquations(Pi=Pi, Gammas=Gammas, residual=residual, unknowns=unknowns,
                              equations=equations, rank=rank, unique=rank == unknowns,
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
    spec : SwitchingSystem
        The spec the conditions were checked on: the given one, or its
        minimal-exosystem reduction (``exosystem_basis`` not ``None``).
    exosystem_basis : ndarray or None
        ``Q_o`` (ng x ng_min, orthonormal) when exosystem states were removed:
        the reduced exosystem state is ``Q_o^T xg``.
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
    spec: object = None
    exosystem_basis: np.ndarray = None

    @property
    def solvable(self):
        """True when every required condition holds."""
        return all(c.holds for c in self.conditions if c.required)

    @property
    def failed(self):
        """The required conditions that do not hold."""
        return tuple(c for c in self.conditions if c.required and not c.holds)

    @property
    def verdict(self):
        """``"solvable"``, ``"not solvable"`` (a necessary condition fails) or
        ``"construction fails"`` (only a sufficient assumption of the construction fails)."""
        if self.solvable:
            return "solvable"
        return "not solvable" if any(c.necessary for c in self.failed) else "construction fails"

    def summary(self):
        """One sentence: the verdict and the conditions behind it."""
        failed = "; ".join(f"{c.title} fails ({c.detail})" for c in self.failed)
        if self.verdict == "not solvable":
            return "the regulator problem is not solvable: " + failed
        if self.verdict == "construction fails":
            return ("this construction's sufficient assumption fails (the problem may still be solvable by another "
                    "regulator): " + failed)
        return "solvable"

    def condition(self, key):
        """The condition with the given key."""
        for c in self.conditions:
            if c.key == key:
                return c
        raise SpecError(f"no condition {key!r}; the keys are " + ", ".join(c.key for c in self.conditions))

    def text(self):
        """A human-readable report, one line per condition."""
        lines = []
        for c in self.conditions:
            lines.append(f"[{c.tag}] {c.title}: {c.detail}")
        for name, angle in self.comparisons.items():
            lines.append(f"       largest principal angle between {name}: {angle:.2e} degrees")
        if self.exosystem_basis is not None:
            lines.insert(0, f"[ok] minimal exosystem: {self.exosystem_basis.shape[0] - self.exosystem_basis.shape[1]} "
                            "exosystem state(s) that drive nothing and are seen nowhere were removed before the checks")
        lines.append({"solvable": "solvable", "not solvable": "NOT solvable: ",
                      "construction fails": "the construction's sufficient assumption fails: "}[self.verdict]
                     + "; ".join(c.title for c in self.failed))
        return "\n".join(lines)

    def to_dict(self):
        """JSON form (conditions and numbers; bases as nested lists)."""
        eqs = self.regulator_equations
        return {
            "solvable": self.solvable,
            "verdict": self.verdict,
            "exosystem_states_removed": 0 if self.exosystem_basis is None else
            int(self.exosystem_basis.shape[0] - self.exosystem_basis.shape[1]),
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
        try:
            return _check_solvability(spec, feedback_options, observer_options, internal,
                                      progress if isinstance(progress, Progress) else Progress(progress))
        except (np.linalg.LinAlgError, ArithmeticError) as exc:
            raise SolverError(f"the solvability check failed numerically: {exc}") from None


def _not_computed(key, title, why):
    return Condition(key, title, False, f"not computed: {why}", required=False)


TITLES = {
    "ii": "condition (ii) V*_R ∩ P internally quadratically stabilizable",
    "stabilizability": "plant quadratically stabilizable by mode-dependent state feedback",
    "detectability": "extended system quadratically detectable through e by mode-dependent injection",
}


def minimal_exosystem(spec):
    """Remove the exosystem states that drive nothing and are seen nowhere.

    ``U``, the largest subspace inside ``∩_i ker [Eg_i; D_i]`` invariant
    under every ``Ag_i``, is unobservable and acts on nothing: the states in
    it never reach ``e`` or the plant.  With ``Q_o`` an orthonormal basis of
    ``U^⊥`` (so ``Ag_i U ⊆ U`` gives ``Q_o^T Ag_i Q_u = 0``), ``xo = Q_o^T xg``
    evolves by itself with ``Ag_i' = Q_o^T Ag_i Q_o``, ``Eg_i' = Eg_i Q_o``,
    ``D_i' = D_i Q_o``, and a regulator for the reduced spec (it measures
    ``e`` only) regulates the given one.

    Returns
    -------
    (spec, Q_o)
        The spec unchanged and ``None`` when nothing is removed.
    """
    ng = spec.ng
    if ng == 0:
        return spec, None
    U = sp.intersection(*[sp.kernel(np.vstack([mo.Eg, mo.D])) for mo in spec.modes])
    for _ in range(ng):
        if sp.dim(U) == 0:
            break
        nxt = sp.intersection(U, *[sp.inverse_image(mo.Ag, U) for mo in spec.modes])
        if sp.dim(nxt) == sp.dim(U):
            break
        U = nxt
    if sp.dim(U) == 0:
        return spec, None
    Qo = sp.complement(U)
    modes = tuple(dataclasses.replace(mo, Ag=Qo.T @ mo.Ag @ Qo, Eg=mo.Eg @ Qo, D=mo.D @ Qo) for mo in spec.modes)
    return dataclasses.replace(spec, modes=modes, published=None), Qo


def _pbh_failures(As, Bs, dual):
    """Per-mode PBH test: eigenvalues on or outside the unit circle that ``B`` cannot reach (``dual``: ``E`` cannot see)."""
    out = []
    for i, (A, B) in enumerate(zip(As, Bs), start=1):
        for lam in np.linalg.eigvals(A):
            if abs(lam) < 1 - 1e-9:
                continue
            M = np.vstack([A - lam * np.eye(A.shape[0]), B]) if dual else np.hstack([A - lam * np.eye(A.shape[0]), B])
            if np.linalg.matrix_rank(M, 1e-8 * max(1.0, np.linalg.norm(A))) < A.shape[0]:
                out.append(f"mode {i}: eigenvalue {lam:.4g}")
    return out


def _rates(res):
    """One line per LMI rate: requested, used, certified (and why they differ)."""
    line = f"requested {res.alpha_requested:g}, used {res.alpha_used:.4f}, certified {res.rate:.4f}"
    if res.note:
        line += (f" ({res.alpha_requested:g} is not reachable: the best reachable is about "
                 f"{res.best_reachable:.4f}; the gains were computed for the used rate, and the rate certified "
                 "for them can be faster)")
    return line


def _diagnose(exc, As, Bs, dual):
    """Say what failed: a mode that is not stabilizable/detectable on its own, or no common Lyapunov function."""
    bad = _pbh_failures(As, Bs, dual)
    if bad:
        what = "not seen by e (not detectable)" if dual else "not reachable by u (not stabilizable)"
        return f"{exc}; {what} in " + ", ".join(bad)
    return (f"{exc}; every mode is {'detectable' if dual else 'stabilizable'} on its own: what fails is a common "
            "quadratic Lyapunov function for the closed modes (the LMI found none)")


def _lmi_condition(key, gains, As, Bs, options):
    """``(result or None, Condition)`` of the stabilizability (state feedback) or detectability (output
    injection, the dual) LMI: its rates when it is solved, what fails when it is not."""
    dual = key == "detectability"
    try:
        res = gains(As, Bs, options, what="output injection" if dual else "state feedback")
    except SolverError as exc:
        return None, Condition(key, TITLES[key], False, _diagnose(exc, As, Bs, dual), necessary=False)
    return res, Condition(key, TITLES[key], True, _rates(res), necessary=False)


def _check_solvability(spec, feedback_options, observer_options, internal, progress):
    spec, Qo = minimal_exosystem(spec)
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
        As, Bs = [mo.A for mo in spec.modes], [mo.B for mo in spec.modes]
        feedback, cond_s = _lmi_condition("stabilizability", state_feedback_gains, As, Bs, feedback_options)
        progress("output-injection LMI")
        observer, cond_d = _lmi_condition("detectability", output_injection_gains, Ae, Ee, observer_options)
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
                             comparisons=comparisons, spec=spec, exosystem_basis=Qo)
