"""swreg's DESIGN LAYER (over the base layer :mod:`plant_fmu`): geometric subspaces,
solvability, LMIs, synthesis, verification and the regulator FMU (:mod:`regulator_fmu.models.regulator`).

The public API is re-exported here by name; :mod:`regulator_fmu.subspaces`
holds the subspace toolkit.  The names are loaded on first use, so importing
the package (or :mod:`regulator_fmu.design`) does not import cvxpy: only the
commands that solve an LMI pay for it.
"""

from plant_fmu.lazy import lazy_exports

_EXPORTS = {
    "subspaces": None,
    "sdp": None,
    "lyapunov_rate": "certificates",
    "common_lyapunov_margins": "certificates",
    "Design": "design",
    "design_from_dict": "design",
    "load_design": "design",
    "DecayRateWarning": "lmi",
    "GainResult": "lmi",
    "LMIOptions": "lmi",
    "output_injection_gains": "lmi",
    "state_feedback_gains": "lmi",
    "Condition": "solvability",
    "RegulatorEquations": "solvability",
    "SolvabilityReport": "solvability",
    "check_solvability": "solvability",
    "solve_regulator_equations": "solvability",
    "SynthesisOptions": "synthesis",
    "synthesize": "synthesis",
    "Verification": "verification",
    "closed_loop_matrices": "closed_loop",
    "exact_loop_matrices": "closed_loop",
    "find_common_lyapunov": "lyapunov",
    "find_switched_lyapunov": "lyapunov",
    "structured_certificate": "lyapunov",
    "BlockProof": "lyapunov",
    "jsr_lower_bound": "jsr",
    "jsr_lower": "jsr",
    "jsr_bounds": "jsr",
    "ranked_words": "jsr",
    "JSRBracket": "jsr",
    "JSRLower": "jsr",
    "ProofResult": "proof",
    "prove_common": "proof",
    "prove_switched": "proof",
    "verify": "verification",
    "build_regulator_fmu": "models.regulator",
    # the errors the design layer raises, from the one error tree in the base layer
    "DesignError": "plant_fmu.errors",
    "NotSolvableError": "plant_fmu.errors",
    "SolverError": "plant_fmu.errors",
    "LMISizeError": "plant_fmu.errors",
    "ConfigError": "plant_fmu.errors",
    "ParameterTypeError": "plant_fmu.errors",
    "regulator_model": "models.regulator",
}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
