"""The ``swreg`` command line (also ``python -m cosim``).

Errors are one line on stderr and a non-zero exit code, never a traceback
(set ``SWREG_DEBUG=1`` to see one).
"""

import argparse
import json
import os
import sys
import warnings
from pathlib import Path

from plant_fmu.exceptions import NotSolvableError, SwregError
from plant_fmu.spec import load_spec
from regulator_fmu.lmi import DecayRateWarning

__all__ = ["main"]

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 3


def _spec(path):
    return load_spec(path)


def _synthesis_options(args):
    from regulator_fmu.synthesis import SynthesisOptions

    return SynthesisOptions(feedback_alpha=args.alpha_feedback, observer_alpha=args.alpha_observer,
                            gain_objective=args.gain_objective)


def _add_synthesis_options(p):
    from regulator_fmu.synthesis import DEFAULT_ALPHA

    p.add_argument("--alpha-feedback", type=float, default=DEFAULT_ALPHA, metavar="A",
                   help=f"decay rate per sample of the state feedback (default {DEFAULT_ALPHA})")
    p.add_argument("--alpha-observer", type=float, default=DEFAULT_ALPHA, metavar="A",
                   help=f"decay rate per sample of the output injection (default {DEFAULT_ALPHA})")
    p.add_argument("--gain-objective", choices=["min_gain", "max_decay"], default="min_gain",
                   help="shrink gains as far as the decay rate allows (default) or keep the most contracting ones")


def cmd_synthesize(args, out):
    from regulator_fmu.solvability import check_solvability
    from regulator_fmu.synthesis import synthesize

    spec = _spec(args.spec)
    output = Path(args.output)
    if output.exists() and not args.force:
        raise SwregError(f"{output} exists already; not overwriting it (use --force)")
    opts = _synthesis_options(args)
    report = check_solvability(spec, opts.lmi("feedback"), opts.lmi("observer"))
    print(f"spec: {spec.name} ({spec.n_modes} modes, n={spec.n}, m={spec.m}, p={spec.p}, ng={spec.ng}, "
          f"Ts={spec.sampling_time:g} s)", file=out)
    print(report.text(), file=out)
    design = synthesize(spec, opts, report=report)
    design.save(output, overwrite=args.force)
    print(f"design written to {output} (regulator order {design.nr})", file=out)
    return EXIT_OK


def _load_verify_inputs(paths):
    from regulator_fmu.design import load_design

    if len(paths) == 1:
        design = load_design(paths[0])
        spec = design.spec if design.spec is not None else load_spec(None)
    elif len(paths) == 2:
        spec = load_spec(paths[0])
        design = load_design(paths[1])
    else:
        raise SwregError("verify takes [SPEC] DESIGN.json")
    return spec, design


def cmd_verify(args, out):
    from regulator_fmu.verify import verify

    spec, design = _load_verify_inputs(args.files)
    result = verify(spec, design, depth=args.depth)
    if args.json:
        print(json.dumps(result.to_dict()), file=out)
    else:
        print(result.text(), file=out)
    return EXIT_OK if result.certified else EXIT_FAIL


def build_parser():
    parser = argparse.ArgumentParser(prog="swreg", description="Switching regulators for linear switching systems: "
                                     "synthesis, verification, FMU export and co-simulation.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("synthesize", help="check solvability and synthesize a regulator")
    p.add_argument("spec", nargs="?", default=None, help="spec JSON file (default: the built-in example)")
    p.add_argument("-o", "--output", default="design.json", help="design file to write (default design.json)")
    p.add_argument("--force", action="store_true", help="overwrite an existing design file")
    _add_synthesis_options(p)
    p.set_defaults(func=cmd_synthesize)

    p = sub.add_parser("verify", help="verify a regulator design against a spec")
    p.add_argument("files", nargs="+", metavar="[SPEC] DESIGN",
                   help="optional spec file, then the design file (spec default: the one inside the design, "
                        "else the built-in example)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--depth", type=int, default=None, help="longest product length for the JSR lower bound")
    p.set_defaults(func=cmd_verify)

    _add_fmu_commands(sub)
    return parser


def _add_fmu_commands(sub):
    try:
        from . import commands
    except ImportError:
        return
    commands.add_commands(sub, _add_synthesis_options, _synthesis_options)


def main(argv=None, out=None):
    """Run the command line; returns the exit code."""
    out = sys.stdout if out is None else out
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = os.environ.get("SWREG_DEBUG") not in (None, "", "0")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            code = args.func(args, out)
        for w in caught:
            if issubclass(w.category, DecayRateWarning):
                print(f"swreg: warning: {w.message}", file=sys.stderr)
        return code
    except NotSolvableError as exc:
        if debug:
            raise
        print(f"swreg: {exc}", file=sys.stderr)
        return EXIT_FAIL
    except (SwregError, OSError) as exc:
        if debug:
            raise
        print(f"swreg: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("swreg: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the promise is one line, never a traceback
        if debug:
            raise
        print(f"swreg: internal error ({type(exc).__name__}): {exc}; rerun with SWREG_DEBUG=1 for details",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
