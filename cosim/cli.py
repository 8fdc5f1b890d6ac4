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

    spec = load_spec(args.spec)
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


def _spec_for(design, spec_path):
    """The spec file given, else the spec inside the design, else the built-in example."""
    if spec_path is not None:
        return load_spec(spec_path)
    return design.spec if design.spec is not None else load_spec(None)


def _load_verify_inputs(paths):
    from regulator_fmu.design import load_design

    if len(paths) not in (1, 2):
        raise SwregError("verify takes [SPEC] DESIGN.json")
    design = load_design(paths[-1])
    return _spec_for(design, paths[0] if len(paths) == 2 else None), design


def cmd_verify(args, out):
    from regulator_fmu.verify import verify

    spec, design = _load_verify_inputs(args.files)
    result = verify(spec, design, depth=args.depth)
    if args.json:
        print(json.dumps(result.to_dict()), file=out)
    else:
        print(result.text(), file=out)
    return EXIT_OK if result.certified else EXIT_FAIL


def _simulate_libcosim(args, sigma):
    import tempfile

    from fmpy import read_model_description

    from plant_fmu.switching import build_switching_fmu

    from .libcosim_engine import run_fmus_libcosim

    from .master import indexed_count

    md = read_model_description(str(args.plant))
    names = [v.name for v in md.modelVariables]
    p, m = indexed_count(names, "e"), indexed_count(names, "u")
    ts = float(md.defaultExperiment.stepSize)
    with tempfile.TemporaryDirectory() as tmp:
        sw = build_switching_fmu(sigma, ts, Path(tmp) / "switching.fmu")
        return run_fmus_libcosim(args.plant, args.regulator, sw, len(sigma), ts, p, m, args.x0, args.xg0, args.xr0)


# --- swreg campaign (issue 9): parser block and command, kept together -------------------------------------------
def _add_campaign_parser(sub):
    p = sub.add_parser("campaign", help="robustness campaign: many random switching scenarios, batched (Dask optional)")
    p.add_argument("files", nargs="+", metavar="[SPEC] DESIGN",
                   help="optional spec file, then the design file (spec default: the one inside the design, "
                        "else the built-in example)")
    p.add_argument("--runs", type=int, required=True, metavar="R", help="number of scenarios")
    p.add_argument("--samples", type=int, required=True, metavar="K", help="samples per scenario")
    p.add_argument("--signal", default="iid", metavar="iid|dwell:D|markov:P|witness",
                   help="switching-signal family (default iid; see the README)")
    p.add_argument("--x0-scale", type=float, default=1.0, metavar="S",
                   help="initial states uniform in nominal ± S, every component (default 1; 0: fixed)")
    _add_state_options(p, regulator=True)
    p.add_argument("--tol", type=float, default=1e-3, help="settling tolerance on max_j |e_j| (default 1e-3)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="root seed (default 0)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N", help="start a Dask LocalCluster of N workers")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS", help="use an existing Dask scheduler")
    p.add_argument("--chunk-runs", type=int, default=None, metavar="R", help="runs per task (does not change results)")
    p.add_argument("--worst", type=int, default=3, metavar="K", help="worst runs to report and replay (default 3)")
    p.add_argument("--no-replay", action="store_true", help="do not co-simulate the worst runs with the FMUs")
    p.add_argument("--search", type=int, default=20, metavar="ITER",
                   help="moves of the worst-case search (default 20; 0: no search)")
    p.add_argument("--out", default="campaign-out", metavar="DIR", help="output folder (default campaign-out)")
    p.add_argument("--force", action="store_true", help="replace the campaign files in an existing folder")
    p.set_defaults(func=cmd_campaign)


def cmd_campaign(args, out):
    from .campaign import run_campaign

    if len(args.files) not in (1, 2):
        raise SwregError("campaign takes [SPEC] DESIGN.json")
    spec, design = _load_verify_inputs(args.files)
    bar = None
    if sys.stderr.isatty():
        def bar(done, total):
            pct = int(100 * done / total)
            sys.stderr.write(f"\rcampaign [{'#' * (pct // 4):<25}] {pct:3d}% ({done}/{total} runs)"
                             + ("\n" if done == total else ""))
            sys.stderr.flush()
    result = run_campaign(spec, design, args.runs, args.samples, signal=args.signal, seed=args.seed,
                          x0_scale=args.x0_scale, x0=args.x0, xg0=args.xg0, xr0=args.xr0, tol=args.tol,
                          worst=args.worst, replay=not args.no_replay, search_iterations=args.search,
                          workers=args.workers, scheduler=args.scheduler, chunk_runs=args.chunk_runs,
                          out=args.out, force=args.force, progress=bar)
    print(result.text(), file=out)
    print(f"results in {args.out}/ (campaign.json, runs.parquet, envelope.png)", file=out)
    return EXIT_OK
# --- end of swreg campaign ------------------------------------------------------------------------------------------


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

    p = sub.add_parser("reproduce", help="the paper's experiment end to end on the built-in example (or a spec)")
    p.add_argument("spec", nargs="?", default=None, help="spec JSON file (default: the built-in example)")
    p.add_argument("--out", default="swreg-out", help="output folder (default swreg-out)")
    p.add_argument("--force", action="store_true", help="replace swreg's files in an existing output folder")
    _add_state_options(p, regulator=True)
    _add_sigma_options(p)
    _add_synthesis_options(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("export", help="build plant.fmu, regulator.fmu, switching.fmu and system.ssp from a design")
    p.add_argument("design", help="design JSON file")
    p.add_argument("--spec", default=None, help="spec JSON file (default: the one inside the design, else the "
                                                "built-in example)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite existing FMUs in the folder")
    _add_state_options(p, regulator=True)
    _add_sigma_options(p)
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("simulate", help="co-simulate a plant FMU and a regulator FMU with fmpy")
    p.add_argument("plant", help="plant FMU")
    p.add_argument("regulator", help="regulator FMU")
    p.add_argument("-o", "--output", default=None, help="write the results as CSV to this file")
    p.add_argument("--force", action="store_true", help="overwrite an existing CSV file")
    p.add_argument("--plot", default=None, metavar="PNG", help="also plot the error to this PNG file")
    p.add_argument("--engine", choices=["fmpy", "libcosim"], default="fmpy",
                   help="co-simulation engine: swreg's fmpy master (default) or OSP libcosim (needs the 'interop' "
                        "extra; at a switching instant its u(k) uses the previous mode, see the README)")
    _add_state_options(p, regulator=True)
    _add_sigma_options(p)
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser("doctor", help="print the environment a non-Python FMI host needs for swreg's FMUs")
    p.set_defaults(func=cmd_doctor)
    _add_campaign_parser(sub)
    return parser


def cmd_doctor(args, out):
    from .doctor import doctor_report

    text, ok = doctor_report()
    print(text, file=out)
    return EXIT_OK if ok else EXIT_FAIL


def _vector(text):
    try:
        return [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers; got {text!r}") from None


def _add_state_options(p, regulator):
    p.add_argument("--x0", type=_vector, default=None, metavar="V1,V2,..", help="initial plant state")
    p.add_argument("--xg0", type=_vector, default=None, metavar="V1,V2,..", help="initial exosystem state")
    if regulator:
        p.add_argument("--xr0", type=_vector, default=None, metavar="V1,V2,..", help="initial regulator state")


def _add_sigma_options(p):
    p.add_argument("--sigma", default=None,
                   help="switching signal: modes per sample '1,1,2,...', run lengths '1x30,2x40,1x30', or a "
                        "schedule of first samples 'schedule:0=1,30=2,70=1' with --samples "
                        "(default: the spec's experiment; for simulate, the built-in example's)")
    p.add_argument("--samples", type=int, default=None, help="number of samples for a schedule")


def parse_sigma_text(text, samples=None):
    """Parse the --sigma forms into a per-sample list of modes."""
    from plant_fmu.spec import schedule_to_sigma

    text = text.strip()
    try:
        if text.startswith("schedule:"):
            if samples is None:
                raise SwregError("a sigma schedule needs --samples")
            pairs = []
            for item in text[len("schedule:"):].split(","):
                k, mode = item.split("=")
                pairs.append([int(k), int(mode)])
            return schedule_to_sigma(pairs, samples).tolist()
        out = []
        for item in text.split(","):
            item = item.strip()
            if "x" in item:
                mode, count = item.split("x")
                out += [int(mode)] * int(count)
            elif item:
                out.append(int(item))
    except ValueError:
        raise SwregError(f"cannot read the switching signal {text!r}; see swreg simulate --help") from None
    if samples is not None and len(out) != samples:
        raise SwregError(f"the switching signal has {len(out)} samples; --samples is {samples}")
    return out


def cmd_reproduce(args, out):
    from .experiment import reproduce

    spec = load_spec(args.spec)
    sigma = parse_sigma_text(args.sigma, args.samples) if args.sigma else None
    result = reproduce(args.out, spec=spec, options=_synthesis_options(args), x0=args.x0, xg0=args.xg0,
                       xr0=args.xr0, sigma=sigma, force=args.force)
    print(result.summary(), file=out)
    return EXIT_OK if result.verification.certified else EXIT_FAIL


def cmd_export(args, out):
    from regulator_fmu.design import load_design

    from .experiment import export_fmus

    design = load_design(args.design)
    spec = _spec_for(design, args.spec)
    sigma = parse_sigma_text(args.sigma, args.samples) if args.sigma else None
    built = export_fmus(design, spec, Path(args.out), args.x0, args.xg0, args.xr0, sigma=sigma,
                        overwrite=args.force)
    print("wrote " + ", ".join(str(p) for p in built.values()), file=out)
    return EXIT_OK


def cmd_simulate(args, out):
    from .master import cosimulate
    from .plots import plot_error

    if args.output and Path(args.output).exists() and not args.force:
        raise SwregError(f"{args.output} exists already; not overwriting it (use --force)")
    if args.sigma:
        sigma = parse_sigma_text(args.sigma, args.samples)
    else:
        sigma = load_spec(None).experiment.sigma
    if args.engine == "libcosim":
        results = _simulate_libcosim(args, sigma)
    else:
        results = cosimulate(args.plant, args.regulator, sigma, x0=args.x0, xg0=args.xg0, xr0=args.xr0)
    if args.output:
        results.to_csv(args.output)
    if args.plot:
        plot_error(results, args.plot)
    e = results.e
    print(f"{len(results)} samples, t = {results.time[0]:g} .. {results.time[-1]:g} s; max |e| first "
          f"{abs(e[0]).max():.4g}, last {abs(e[-1]).max():.3e}" + (f"; results in {args.output}" if args.output
                                                                    else ""), file=out)
    return EXIT_OK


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
