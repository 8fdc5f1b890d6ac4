"""swreg, regulator side: geometric subspaces, solvability, LMIs, synthesis,
verification and the regulator FMU.

The public API is re-exported here by name; :mod:`regulator_fmu.subspaces`
holds the subspace toolkit.
"""

from . import subspaces
from .certificates import common_lyapunov_margins, lyapunov_rate
from .design import Design, design_from_dict, load_design
from .lmi import DecayRateWarning, GainResult, LMIOptions, output_injection_gains, state_feedback_gains
from .solvability import (
    Condition,
    RegulatorEquations,
    SolvabilityReport,
    check_solvability,
    solve_regulator_equations,
)
from .synthesis import SynthesisOptions, synthesize
from . import sdp
from .verify import (Verification, closed_loop_matrices, find_common_lyapunov, find_switched_lyapunov,
                     jsr_lower_bound, structured_certificate, verify)

__all__ = [
    "subspaces",
    "sdp",
    "lyapunov_rate",
    "common_lyapunov_margins",
    "Design",
    "design_from_dict",
    "load_design",
    "DecayRateWarning",
    "GainResult",
    "LMIOptions",
    "output_injection_gains",
    "state_feedback_gains",
    "Condition",
    "RegulatorEquations",
    "SolvabilityReport",
    "check_solvability",
    "solve_regulator_equations",
    "SynthesisOptions",
    "synthesize",
    "Verification",
    "closed_loop_matrices",
    "find_common_lyapunov",
    "find_switched_lyapunov",
    "structured_certificate",
    "jsr_lower_bound",
    "verify",
]
