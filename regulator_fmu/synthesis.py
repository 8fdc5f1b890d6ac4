"""Synthesis of the observer-based switching regulator (the paper's (21)-(22)).

``N_i = A_e,i + B_e,i F_e,i + G_e,i E_e,i``, ``M_i = -G_e,i``,
``L_i = F_e,i``, ``K_i = 0``, with ``F_e,i = [F_x,i, Γ_i - F_x,i Π]``
(Lemma 1: friends of ``V = Im [Π; I]``), ``F_x,i`` from the state-feedback
LMI and ``G_e,i`` from the output-injection LMI.
"""

from dataclasses import dataclass

import numpy as np

from plant_fmu.errors import NotSolvableError, SolverError, SpecError

from .runtime import Progress, blas_threads
from .design import Design
from .lmi import LMIOptions
from .solvability import check_solvability

__all__ = ["SynthesisOptions", "synthesize", "DEFAULT_ALPHA"]

DEFAULT_ALPHA = 0.9


@dataclass(frozen=True)
class SynthesisOptions:
    """Options of :func:`synthesize`.

    Attributes
    ----------
    feedback_alpha, observer_alpha : float
        Decay rates per sample requested from the state feedback and the
        output injection (default 0.9 each: errors visible through the first
        switch of the example at 3 s, small by 7 s).
    gain_objective : {"min_gain", "max_decay"}
        ``"min_gain"`` keeps the gains small (see :class:`LMIOptions`).
    eps : float
        LMI margin.
    fallback : bool
        Fall back to the best reachable rate when the requested one cannot be
        reached (reported in ``Design.notes``).
    force : bool
        Solve LMIs even when they look too large for the free memory.
    """

    feedback_alpha: float = DEFAULT_ALPHA
    observer_alpha: float = DEFAULT_ALPHA
    gain_objective: str = "min_gain"
    eps: float = 1e-7
    fallback: bool = True
    force: bool = False

    def lmi(self, which):
        """The :class:`LMIOptions` of the ``"feedback"`` or ``"observer"`` LMI."""
        alpha = self.feedback_alpha if which == "feedback" else self.observer_alpha
        try:
            return LMIOptions(alpha=alpha, eps=self.eps, gain_objective=self.gain_objective, fallback=self.fallback,
                              force=self.force)
        except SpecError as exc:
            raise SpecError(f"{which} option: {exc}") from None


def synthesize(spec, options=None, report=None, progress=None):
    """Synthesize a switching regulator for ``spec``.

    Parameters
    ----------
    spec : SwitchingSystem
    options : SynthesisOptions, optional
    report : SolvabilityReport, optional
        A report already computed with the same options (saves the LMIs).
    progress : callable, optional
        Called as ``progress(phase, elapsed_seconds)`` when a phase starts
        (nothing is printed by the engine).

    Returns
    -------
    Design
        With ``F_e``, ``G_e``, ``F_x``, ``Gamma``, ``Pi``, certificates, the
        spec and the report attached.

    Raises
    ------
    NotSolvableError
        When a required condition fails; ``exc.report`` has the details.
    NotSolvableError
        Also when only a sufficient assumption of the construction fails
        (the message says so: the problem may be solvable by another regulator).
    SolverError
        When the assembled loop fails the block-triangular proof that
        :func:`~regulator_fmu.verification.verify` applies, or a numerical step fails.
    LMISizeError
        When an LMI would not fit in memory (``options.force`` overrides).
    """
    from plant_fmu.spec import SwitchingSystem
    from plant_fmu.validate import expect_type

    expect_type(spec, SwitchingSystem, "spec", "a SwitchingSystem (load_spec(path) reads a spec file)")
    expect_type(options, SynthesisOptions, "options", "a SynthesisOptions (e.g. SynthesisOptions(feedback_alpha=0.8))",
                optional=True)
    options = SynthesisOptions() if options is None else options
    with blas_threads():
        try:
            return _synthesize(spec, options, report, Progress(progress))
        except (np.linalg.LinAlgError, ArithmeticError) as exc:
            raise SolverError(f"synthesis failed numerically: {exc}") from None


def _synthesize(spec, options, report, progress):
    from .lyapunov import structured_certificate

    if report is None:
        report = check_solvability(spec, options.lmi("feedback"), options.lmi("observer"), progress=progress)
    if not report.solvable:
        raise NotSolvableError(report.summary(), report)
    # the conditions were checked on the minimal exosystem; the regulator is built for it
    work = report.spec if report.spec is not None else spec
    Qo = report.exosystem_basis
    eqs = report.regulator_equations
    Pi = eqs.Pi
    Ae, Be, Ee = work.extended()
    F_x = report.feedback.gains
    G_e = report.observer.gains
    F_e, N, M, L, K = [], [], [], [], []
    for i in range(spec.n_modes):
        Fe = np.hstack([F_x[i], eqs.Gammas[i] - F_x[i] @ Pi])
        F_e.append(Fe)
        N.append(Ae[i] + Be[i] @ Fe + G_e[i] @ Ee[i])
        M.append(-G_e[i])
        L.append(Fe.copy())
        K.append(np.zeros((spec.m, spec.p)))
    certificates = {
        "P_feedback": report.feedback.lyapunov.tolist(),
        "rate_feedback": report.feedback.rate,
        "alpha_feedback": report.feedback.alpha_used,
        "S_observer": report.observer.lyapunov.tolist(),
        "rate_observer": report.observer.rate,
        "alpha_observer": report.observer.alpha_used,
    }
    notes = tuple(x for x in (report.feedback.note, report.observer.note) if x)
    notes += tuple(f"{c.title}: {c.detail}" for c in report.conditions if not c.required and not c.holds)
    Gammas = tuple(eqs.Gammas)
    if Qo is not None:
        # Π and Γ_i act on the given exosystem state through xo = Q_o^T xg
        notes += (f"minimal exosystem: {spec.ng - work.ng} exosystem state(s) that drive nothing and are seen "
                  f"nowhere were removed; the regulator has order {work.n_e}",)
        Pi, Gammas = Pi @ Qo.T, tuple(G @ Qo.T for G in Gammas)
    design = Design(N=tuple(N), M=tuple(M), L=tuple(L), K=tuple(K), sampling_time=spec.sampling_time,
                    F_e=tuple(F_e), G_e=tuple(G_e), F_x=tuple(F_x), Gamma=Gammas, Pi=Pi,
                    certificates=certificates, spec=spec, report=report.to_dict(), notes=notes)
    # the loop is proved with verify's own block-triangular proof: synthesis never claims what verify rejects
    progress("loop certificate")
    loop = structured_certificate(spec, design)
    if loop is None or not loop.ok:
        reason = loop.reason if loop is not None else "the design carries no block certificates"
        raise SolverError(f"the synthesized loop is not certified: {reason}")
    certificates["rate_loop"] = loop.rate
    certificates["proof_loop"] = loop.method
    return design
