"""The ``swreg`` command line (also ``python -m cosim``).

Errors are one line on stderr and a non-zero exit code, never a traceback
(set ``SWREG_DEBUG=1`` to see one).  Only the standard library is imported at
start-up; each command imports what it needs (only ``synthesize``,
``verify`` and ``reproduce`` import cvxpy), so ``swreg --help`` is quick and a
Ctrl-C from the moment the command line runs ends with ``swreg: interrupted``
(exit 130).
"""

import argparse
import json
import sys
import threading
import time
import warnings
from pathlib import Path

__all__ = ["TerminalProgress", "main", "parse_sigma_text"]

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
_SWREG_MODULES = ("plant_fmu", "regulator_fmu", "cosim")


def _swreg_error(message):
    from plant_fmu.errors import SwregError

    return SwregError(message)


def load_spec(path):
    """:func:`plant_fmu.spec.load_spec`, imported when first needed."""
    from plant_fmu.spec import load_spec as load

    return load(path)


def _version():
    """swreg's version (:data:`plant_fmu.__version__`, read without importing numpy)."""
    from plant_fmu import __version__

    return __version__


class _VersionAction(argparse.Action):
    """``--version``, looked up only when asked for (start-up stays at the standard library)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"swreg {_version()}")
        parser.exit()


# the synthesis default, written out so that --help need not import the synthesis (and cvxpy);
# tests/test_hardening.py checks it against regulator_fmu.synthesis.DEFAULT_ALPHA
HELP_DEFAULT_ALPHA = 0.9


def _synthesis_options(args):
    from regulator_fmu.synthesis import SynthesisOptions

    kwargs = {k: v for k, v in (("feedback_alpha", args.alpha_feedback), ("observer_alpha", args.alpha_observer))
              if v is not None}
    return SynthesisOptions(gain_objective=args.gain_objective, **kwargs)


def _add_synthesis_options(p):
    p.add_argument("--alpha-feedback", type=float, default=None, metavar="A",
                   help=f"decay rate per sample of the state feedback (default {HELP_DEFAULT_ALPHA})")
    p.add_argument("--alpha-observer", type=float, default=None, metavar="A",
                   help=f"decay rate per sample of the output injection (default {HELP_DEFAULT_ALPHA})")
    p.add_argument("--gain-objective", choices=["min_gain", "max_decay"], default="min_gain",
                   help="shrink gains as far as the decay rate allows (default) or keep the most contracting ones")


def cmd_synthesize(args, out):
    import dataclasses

    from plant_fmu.files import check_target
    from regulator_fmu.solvability import check_solvability
    from regulator_fmu.synthesis import synthesize

    spec = load_spec(args.spec)
    output = check_target(args.output, args.force)
    opts = dataclasses.replace(_synthesis_options(args), force=args.force_size)
    with TerminalProgress() as progress:
        report = check_solvability(spec, opts.lmi("feedback"), opts.lmi("observer"), progress=progress)
    print(f"spec: {spec.name} ({spec.n_modes} modes, n={spec.n}, m={spec.m}, p={spec.p}, ng={spec.ng}, "
          f"Ts={spec.sampling_time:g} s)", file=out)
    print(report.text(), file=out)
    with TerminalProgress() as progress:
        design = synthesize(spec, opts, report=report, progress=progress)
    design.save(output, overwrite=args.force)
    print(f"loop certified by the structured common Lyapunov certificate, rate "
          f"{design.certificates['rate_loop']:.6f}", file=out)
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
        raise _swreg_error("verify takes [SPEC] DESIGN.json")
    design = load_design(paths[-1])
    return _spec_for(design, paths[0] if len(paths) == 2 else None), design


def cmd_verify(args, out):
    from regulator_fmu.verification import verify

    spec, design = _load_verify_inputs(args.files)
    with TerminalProgress() as progress:
        result = verify(spec, design, depth=args.depth, max_seconds=args.jsr_seconds, force=args.force_size,
                        progress=progress)
    if args.json:
        print(json.dumps(result.to_dict()), file=out)
    else:
        print(result.text(), file=out)
    return EXIT_OK if result.certified else EXIT_FAIL


def _simulate_libcosim(args, sigma):
    import tempfile

    from fmpy import read_model_description

    from plant_fmu.models.switching import build_switching_fmu

    from cosim.interop.libcosim import run_fmus_libcosim
    from plant_fmu.fmi.interface import groups_of

    md = read_model_description(str(args.plant))
    groups = groups_of(v.name for v in md.modelVariables)
    p, m = len(groups.get("e", [])), len(groups.get("u", []))
    ts = float(md.defaultExperiment.stepSize)
    with tempfile.TemporaryDirectory() as tmp:
        sw = build_switching_fmu(sigma, ts, Path(tmp) / "switching.fmu")
        return run_fmus_libcosim(args.plant, args.regulator, sw, len(sigma), ts, p, m, args.x0, args.xg0, args.xr0)


def _add_backend_option(p):
    p.add_argument("--backend", choices=("native", "pythonfmu"), default="native",
                   help="how the FMUs are built: 'native' (generated C compiled with the system C compiler; the FMUs "
                        "need nothing from the host; default) or 'pythonfmu' (Python slaves; no compiler needed, "
                        "but the host must provide Python and numpy)")


def _add_fmi_version_option(p):
    p.add_argument("--fmi-version", type=int, choices=[2, 3], default=2,
                   help="FMI 2.0 Co-Simulation (default) or FMI 3.0 Co-Simulation with Event Mode (native backend "
                        "only); the master runs FMI 3.0 FMUs in Event Mode, the paper's loop as the standard allows")


def _add_platforms_option(p):
    p.add_argument("--platforms", default=None, metavar="LIST",
                   help="the native FMUs' binary platforms: 'all' (default, or $SWREG_PLATFORMS: x86_64-linux, "
                        "x86_64-windows, x86_64-darwin, aarch64-darwin, aarch64-linux), 'host', or a comma list "
                        "of those FMI 3.0 platform tuples; all but the host's need the cross C toolchain "
                        "(pip install ziglang)")


class _Formatter(argparse.RawDescriptionHelpFormatter):
    pass


def _command(sub, name, help, examples):
    return sub.add_parser(name, help=help, description=help[0].upper() + help[1:] + ".",
                          epilog="examples:\n" + "\n".join(f"  {e}" for e in examples), formatter_class=_Formatter)


# --- swreg campaign (issue 9): parser block and command, kept together -------------------------------------------
def _add_campaign_parser(sub):
    p = _command(sub, "campaign", "robustness campaign: many random switching scenarios, batched (Dask optional)",
                 ["swreg campaign design.json --runs 100000 --samples 100 -o campaign-out",
                  "swreg campaign design.json --runs 1000000 --samples 100 --signal dwell:5 --workers 2 -o c2",
                  "swreg campaign my_system.json design.json --runs 1000 --samples 400 --signal markov:0.1 "
                  "--x0-scale 0.5 -o c3"])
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
    p.add_argument("-o", "--out", default="campaign-out", metavar="DIR", help="output folder (default campaign-out)")
    p.add_argument("--force", action="store_true", help="replace the campaign files in an existing folder")
    p.set_defaults(func=cmd_campaign)


def cmd_campaign(args, out):
    from cosim.campaign import run_campaign

    if len(args.files) not in (1, 2):
        raise _swreg_error("campaign takes [SPEC] DESIGN.json")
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
                                     "synthesis, verification, FMU export and co-simulation.",
                                     epilog="examples:\n  swreg reproduce -o swreg-out\n"
                                            "  swreg synthesize my_system.json -o design.json\n"
                                            "  swreg simulate out/plant.fmu out/regulator.fmu -o results.csv\n"
                                            "Set SWREG_DEBUG=1 to see a traceback on errors.",
                                     formatter_class=_Formatter)
    parser.add_argument("--version", action=_VersionAction, help="print swreg's version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = _command(sub, "synthesize", "check solvability and synthesize a regulator",
                 ["swreg synthesize -o design.json              # the built-in example",
                  "swreg synthesize my_system.json -o design.json --alpha-feedback 0.8",
                  "swreg synthesize my_system.json -o design.json --force   # replace design.json"])
    p.add_argument("spec", nargs="?", default=None, help="spec JSON file (default: the built-in example)")
    p.add_argument("-o", "--out", dest="output", default="design.json", metavar="DESIGN.json",
                   help="design file to write (default design.json)")
    p.add_argument("--force", action="store_true", help="overwrite an existing design file")
    p.add_argument("--force-size", action="store_true",
                   help="solve LMIs even when they look too large for the free memory")
    _add_synthesis_options(p)
    p.set_defaults(func=cmd_synthesize)

    p = _command(sub, "verify", "verify a regulator design against a spec",
                 ["swreg verify design.json", "swreg verify my_system.json design.json --json"])
    p.add_argument("files", nargs="+", metavar="[SPEC] DESIGN",
                   help="optional spec file, then the design file (spec default: the one inside the design, "
                        "else the built-in example)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--depth", type=int, default=None,
                   help="longest product length for the JSR lower bound (a positive integer)")
    p.add_argument("--jsr-seconds", type=float, default=30.0, metavar="S",
                   help="time budget of the JSR lower-bound search (default 30; the output says how far it got)")
    p.add_argument("--force-size", action="store_true",
                   help="solve LMIs even when they look too large for the free memory")
    p.set_defaults(func=cmd_verify)

    p = _command(sub, "reproduce", "the paper's experiment end to end on the built-in example (or a spec)",
                 ["swreg reproduce -o swreg-out",
                  "swreg reproduce my_system.json -o out --sigma 1x50,2x50",
                  "swreg reproduce -o out --force --xg0 2,0,1,0   # replace swreg's files in out/",
                  "swreg reproduce -o out3 --fmi-version 3   # FMI 3.0 FMUs, co-simulated in Event Mode"])
    p.add_argument("spec", nargs="?", default=None, help="spec JSON file (default: the built-in example)")
    p.add_argument("-o", "--out", default="swreg-out", metavar="DIR", help="output folder (default swreg-out)")
    p.add_argument("--force", action="store_true", help="replace swreg's files in an existing output folder")
    _add_state_options(p, regulator=True)
    _add_sigma_options(p, "the spec's experiment")
    _add_synthesis_options(p)
    _add_backend_option(p)
    _add_fmi_version_option(p)
    _add_platforms_option(p)
    p.set_defaults(func=cmd_reproduce)

    p = _command(sub, "export", "build plant.fmu, regulator.fmu, switching.fmu and system.ssp from a design",
                 ["swreg export design.json -o fmus", "swreg export design.json -o fmus --sigma 1x30,2x40,1x30",
                  "swreg export design.json -o fmus --spec my_system.json --force"])
    p.add_argument("design", help="design JSON file")
    p.add_argument("--spec", default=None, help="spec JSON file (default: the one inside the design, else the "
                                                "built-in example)")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite existing FMUs in the folder")
    _add_state_options(p, regulator=True)
    _add_sigma_options(p, "the spec's experiment, else the built-in example's")
    _add_backend_option(p)
    _add_fmi_version_option(p)
    _add_platforms_option(p)
    p.set_defaults(func=cmd_export)

    p = _command(sub, "simulate", "co-simulate a plant FMU and a regulator FMU",
                 ["swreg simulate fmus/plant.fmu fmus/regulator.fmu -o results.csv --plot error.png",
                  "swreg simulate plant.fmu regulator.fmu --sigma schedule:0=1,50=2 --samples 100",
                  "swreg simulate plant.fmu regulator.fmu --engine libcosim"])
    p.add_argument("plant", help="plant FMU")
    p.add_argument("regulator", help="regulator FMU")
    p.add_argument("-o", "--out", dest="output", default=None, metavar="CSV",
                   help="write the results as CSV to this file")
    p.add_argument("--force", action="store_true", help="overwrite an existing CSV or PNG file")
    p.add_argument("--plot", default=None, metavar="PNG", help="also plot the error to this PNG file")
    p.add_argument("--engine", choices=["fmpy", "libcosim"], default="fmpy",
                   help="co-simulation engine: swreg's fmpy master (default) or OSP libcosim (needs the 'interop' "
                        "extra; at a switching instant its u(k) uses the previous mode, see the README)")
    p.add_argument("--coupling", choices=["exact", "jacobi"], default="exact",
                   help="fmpy engine: 'exact' (default), the paper's loop (FMI 3.0: in Event Mode; FMI 2.0: relies on "
                        "the FMUs answering reads after writes, which FMI 2.0 does not promise) or 'jacobi', the "
                        "conforming order of libcosim (a feedthrough arrives one sample late)")
    _add_state_options(p, regulator=True)
    _add_sigma_options(p, "the table of switching.fmu beside the plant FMU, as the export wrote it")
    p.set_defaults(func=cmd_simulate)
    p = _command(sub, "doctor", "print the environment a non-Python FMI host needs for swreg's FMUs",
                 ["swreg doctor", "eval \"$(swreg doctor)\"   # then start the FMI host from this shell"])
    p.set_defaults(func=cmd_doctor)
    _add_campaign_parser(sub)
    return parser


def cmd_doctor(args, out):
    from cosim.doctor import doctor_report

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


def _add_sigma_options(p, default):
    p.add_argument("--sigma", default=None,
                   help="switching signal: modes per sample '1,1,2,...', run lengths '1x30,2x40,1x30', or a "
                        f"schedule of first samples 'schedule:0=1,30=2,70=1' with --samples (default: {default})")
    p.add_argument("--samples", type=int, default=None, help="number of samples of a schedule (or the length "
                                                              "a per-sample --sigma must have)")


def parse_sigma_text(text, samples=None, n_modes=None):
    """Parse the --sigma forms into a per-sample list of modes (see :func:`plant_fmu.signals.parse_sigma_text`)."""
    from plant_fmu.signals import parse_sigma_text as parse

    return parse(text, samples, n_modes).tolist()


def _sigma_option(args, n_modes=None):
    """The --sigma/--samples pair as an array, ``None`` when --sigma is not given (--samples alone is refused)."""
    from plant_fmu.signals import parse_sigma_text as parse

    if args.sigma is None:
        if args.samples is not None:
            raise _swreg_error("--samples needs --sigma (a schedule, or a per-sample signal to check)")
        return None
    if not args.sigma.strip():
        raise _swreg_error("--sigma is empty; give modes such as 1,1,2, 1x30,2x70 or schedule:0=1,30=2")
    return parse(args.sigma, args.samples, n_modes)


class TerminalProgress:
    """Draws ``swreg: <phase> (12.3 s)`` on a terminal for long runs; the ``progress`` callback of reproduce.

    Nothing is drawn unless ``stream`` is a terminal, nor before ``delay``
    seconds have passed since the start; while drawing, a background thread
    refreshes the elapsed time every ``interval`` seconds.  The line is
    cleared at the end.

    Parameters
    ----------
    stream : file, optional
        Where to draw (``sys.stderr``).
    delay, interval : float
        Seconds before the first line, and between refreshes.
    clock : callable
        Returns seconds (``time.monotonic``); replaceable for tests.
    """

    def __init__(self, stream=None, delay=2.0, interval=0.5, clock=time.monotonic):
        self.stream = sys.stderr if stream is None else stream
        self.delay, self.interval, self.clock = delay, interval, clock
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = clock()
        self.phase = "starting"
        self.drawn = False
        self._stop = threading.Event()
        self._thread = None
        self._lock = threading.Lock()

    def __call__(self, phase, elapsed=None):
        self.phase = phase
        self.draw()

    def draw(self):
        """Redraw the line (only on a terminal, after ``delay``)."""
        if not self.enabled:
            return
        elapsed = self.clock() - self.start
        if elapsed < self.delay:
            return
        with self._lock:
            self.stream.write(f"\r\x1b[Kswreg: {self.phase} ({elapsed:.1f} s)")
            self.stream.flush()
            self.drawn = True

    def _run(self):
        while not self._stop.wait(self.interval):
            self.draw()

    def __enter__(self):
        if self.enabled:
            self._thread = threading.Thread(target=self._run, name="swreg-progress", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self.drawn:
            with self._lock:
                self.stream.write("\r\x1b[K")
                self.stream.flush()
        return False


def cmd_reproduce(args, out):
    from cosim.workflows import reproduce

    spec = load_spec(args.spec)
    sigma = _sigma_option(args, spec.n_modes)
    with TerminalProgress() as progress:
        result = reproduce(args.out, spec=spec, options=_synthesis_options(args), x0=args.x0, xg0=args.xg0,
                           xr0=args.xr0, sigma=sigma, force=args.force, progress=progress, backend=args.backend,
                           fmi_version=args.fmi_version, platforms=args.platforms)
    print(result.summary(), file=out)
    return EXIT_OK if result.verification.certified else EXIT_FAIL


def cmd_export(args, out):
    from regulator_fmu.design import load_design

    from cosim.workflows import export_fmus

    design = load_design(args.design)
    spec = _spec_for(design, args.spec)
    sigma = _sigma_option(args, spec.n_modes)
    built = export_fmus(design, spec, Path(args.out), args.x0, args.xg0, args.xr0, sigma=sigma,
                        overwrite=args.force, backend=args.backend, fmi_version=args.fmi_version,
                        platforms=args.platforms)
    print("wrote " + ", ".join(str(p) for p in built.values()), file=out)
    return EXIT_OK


def _interface_counts(path):
    """``(p, m)``: the numbers of ``e[..]`` outputs and ``u[..]`` inputs of a plant FMU (0, 0 if unreadable)."""
    import zipfile
    from xml.etree import ElementTree as ET

    from cosim.master import indexed_count

    try:
        with zipfile.ZipFile(path) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return 0, 0
    variables = root.find("ModelVariables")
    names = [v.get("name") for v in (variables if variables is not None else [])]  # FMI 2.0 and 3.0 alike
    return indexed_count(names, "e"), indexed_count(names, "u")


def _simulation_sigma(args, out):
    """σ for ``simulate``: --sigma, else the table of switching.fmu beside the plant FMU; checked against the modes."""
    from plant_fmu.signals import check_sigma_modes, fmu_mode_count

    from cosim.master import switching_table

    counts = {name: fmu_mode_count(path) for name, path in (("plant", args.plant), ("regulator", args.regulator))}
    known = {k: v for k, v in counts.items() if v is not None}
    if len(set(known.values())) > 1:
        raise _swreg_error(f"the plant FMU has {counts['plant']} modes and the regulator FMU {counts['regulator']}")
    n_modes = next(iter(known.values()), None)
    sigma = _sigma_option(args, None)
    if sigma is None:
        switching = Path(args.plant).parent / "switching.fmu"
        if not switching.is_file():
            raise _swreg_error(f"no switching signal: give --sigma (there is no switching.fmu beside {args.plant})")
        sigma = switching_table(switching)
        print(f"sigma: the table of {switching} ({len(sigma)} samples)", file=out)
    where = f" of {Path(args.plant).name}" if n_modes is not None else ""
    return check_sigma_modes(sigma, n_modes, where)


def cmd_simulate(args, out):
    from plant_fmu.files import check_targets, staged
    from plant_fmu.signals import check_samples, result_bytes

    targets = [(args.output, None)] if args.output else []
    targets += [(args.plot, ".png")] if args.plot else []
    check_targets(targets, args.force)  # every output is checked before the co-simulation
    for path in (args.plant, args.regulator):
        if not Path(path).is_file():
            raise _swreg_error(f"FMU file {path} does not exist")
    sigma = _simulation_sigma(args, out)
    p, m = _interface_counts(args.plant)
    check_samples(len(sigma), result_bytes(1, max(p, 1), max(m, 1)), what="the results")
    if args.engine == "libcosim":
        results = _simulate_libcosim(args, sigma.tolist())
    else:
        from cosim.master import cosimulate

        results = cosimulate(args.plant, args.regulator, sigma, x0=args.x0, xg0=args.xg0, xr0=args.xr0,
                             coupling=args.coupling)
    with staged(targets, force=args.force) as stage:
        if args.output:
            results.to_csv(stage[args.output])
        if args.plot:
            from cosim.plots import plot_error

            plot_error(results, stage[args.plot])
    e = results.e
    print(f"{len(results)} samples, t = {results.time[0]:g} .. {results.time[-1]:g} s; max |e| first "
          f"{abs(e[0]).max():.4g}, last {abs(e[-1]).max():.3e}" + (f"; results in {args.output}" if args.output
                                                                    else ""), file=out)
    return EXIT_OK


def _print_warnings(caught):
    """Print swreg's own warnings (one line each) on stderr."""
    for w in caught:
        module = getattr(w.category, "__module__", "") or ""
        if module.split(".")[0] in _SWREG_MODULES:
            print(f"swreg: warning: {w.message}", file=sys.stderr)


class _Interrupt:
    """Counts Ctrl-C presses: an FMU running Python in this process (pythonfmu) turns the
    KeyboardInterrupt raised inside it into fmi2Fatal, and the error that follows is reported
    as the interruption it is."""

    count = 0

    @classmethod
    def handler(cls, signum, frame):
        cls.count += 1
        raise KeyboardInterrupt


def main(argv=None, out=None):
    """Run the command line; returns the exit code."""
    import signal

    previous = None
    if threading.current_thread() is threading.main_thread() and \
            signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        previous = signal.signal(signal.SIGINT, _Interrupt.handler)
    _Interrupt.count = 0
    try:
        return _main(argv, out)
    except KeyboardInterrupt:
        print("swreg: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def _main(argv, out):
    out = sys.stdout if out is None else out
    parser = build_parser()
    args = parser.parse_args(argv)
    from plant_fmu.errors import debug_enabled

    debug = debug_enabled()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                code = args.func(args, out)
            finally:
                _print_warnings(caught)
        return code
    except Exception as exc:
        if debug:
            raise
        if _Interrupt.count:  # Ctrl-C inside an FMU surfaces as an FMU failure
            raise KeyboardInterrupt from None
        code, line = _one_line(exc)
        print(line, file=sys.stderr)
        return code


def _one_line(exc):
    """The exit code and the one line that report ``exc``."""
    from plant_fmu.errors import NotSolvableError, SwregError

    if isinstance(exc, NotSolvableError):
        return EXIT_FAIL, f"swreg: {exc}"
    if isinstance(exc, (SwregError, OSError)):
        return EXIT_USAGE, f"swreg: error: {exc}"
    if isinstance(exc, MemoryError):
        return EXIT_USAGE, "swreg: error: out of memory; use fewer samples or a smaller system"
    return EXIT_INTERNAL, (f"swreg: internal error ({type(exc).__name__}): {exc}; rerun with SWREG_DEBUG=1 "
                           "for details")


if __name__ == "__main__":
    sys.exit(main())
