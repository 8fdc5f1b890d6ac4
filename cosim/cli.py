"""The ``swreg`` command line (also ``python -m cosim``); the parser is built from one table, :data:`COMMANDS`.

Errors are one line on stderr and a non-zero exit code, never a traceback (set ``SWREG_DEBUG=1`` to see one).
Only the standard library is imported at start-up; each command imports what it needs (only ``synthesize``,
``verify`` and ``reproduce`` import cvxpy), so ``swreg --help`` is quick and a Ctrl-C from the moment the
command line runs ends with ``swreg: interrupted`` (exit 130).  SIGTERM is handled the same way (``swreg:
terminated``, exit 143): nothing half-built is left, no staging folder either.
"""

import argparse
import json
import sys
import threading
import warnings
from pathlib import Path

from cosim.progress import TerminalProgress

__all__ = ["TerminalProgress", "main", "parse_sigma_text"]

# the exit codes (1, 2, 3: plant_fmu.errors.exit_status); 130 and 143: Ctrl-C and SIGTERM
EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 3, 130, 143


def _swreg_error(message):
    import plant_fmu  # its names load on first use: start-up stays at the standard library

    return plant_fmu.SwregError(message)


def load_spec(path):
    import plant_fmu

    return plant_fmu.load_spec(path)


# the synthesis default, written out so that --help need not import cvxpy (a test compares the two)
HELP_DEFAULT_ALPHA = 0.9


def _synthesis_options(args):
    from regulator_fmu.synthesis import SynthesisOptions

    kwargs = {k: v for k, v in (("feedback_alpha", args.alpha_feedback), ("observer_alpha", args.alpha_observer))
              if v is not None}
    return SynthesisOptions(gain_objective=args.gain_objective, **kwargs)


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
    print(f"loop certified by the block-triangular proof (exact arithmetic), rate "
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
    from plant_fmu.validate import positive_number
    from regulator_fmu.verification import verify

    positive_number(args.jsr_seconds, "--jsr-seconds", unit="seconds")
    spec, design = _load_verify_inputs(args.files)
    with TerminalProgress() as progress:
        result = verify(spec, design, depth=args.depth, max_seconds=args.jsr_seconds, force=args.force_size,
                        progress=progress)
    print(json.dumps(result.to_dict()) if args.json else result.text(), file=out)
    return EXIT_OK if result.certified else EXIT_FAIL


def _arg(*flags, **options):
    return flags, options  # one add_argument call as data


def _add(p, arguments):
    for flags, options in arguments:
        p.add_argument(*flags, **options)


_SPEC = _arg("spec", nargs="?", default=None, help="spec JSON file (default: the built-in example)")
_SPEC_AND_DESIGN = _arg("files", nargs="+", metavar="[SPEC] DESIGN", help="optional spec file, then the design file "
                        "(spec default: the one inside the design, else the built-in example)")
_FORCE_SIZE = _arg("--force-size", action="store_true",
                   help="solve LMIs even when they look too large for the free memory")
_SYNTHESIS = (
    _arg("--alpha-feedback", type=float, default=None, metavar="A",
         help=f"decay rate per sample of the state feedback (default {HELP_DEFAULT_ALPHA})"),
    _arg("--alpha-observer", type=float, default=None, metavar="A",
         help=f"decay rate per sample of the output injection (default {HELP_DEFAULT_ALPHA})"),
    _arg("--gain-objective", choices=["min_gain", "max_decay"], default="min_gain",
         help="shrink gains as far as the decay rate allows (default) or keep the most contracting ones"))
_FMUS = (
    _arg("--backend", choices=("native", "pythonfmu"), default="native",
         help="how the FMUs are built: 'native' (generated C compiled with the system C compiler; the FMUs need "
              "nothing from the host; default) or 'pythonfmu' (Python slaves; no compiler needed, but the host must "
              "provide Python and numpy)"),
    _arg("--fmi-version", type=int, choices=[2, 3], default=2,
         help="FMI 2.0 Co-Simulation (default) or FMI 3.0 Co-Simulation with Event Mode (native backend only); the "
              "master runs FMI 3.0 FMUs in Event Mode, the paper's loop as the standard allows"),
    _arg("--platforms", default=None, metavar="LIST",
         help="the native FMUs' binary platforms: 'all' (default, or $SWREG_PLATFORMS: x86_64-linux, x86_64-windows, "
              "x86_64-darwin, aarch64-darwin, aarch64-linux), 'host', or a comma list of those FMI 3.0 platform "
              "tuples; all but the host's need the cross C toolchain (pip install ziglang)"))


def _vector(text):
    try:
        return [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers; got {text!r}") from None


_STATES = tuple(_arg(f"--{name}", type=_vector, default=None, metavar="V1,V2,..", help=f"initial {what} state")
                for name, what in (("x0", "plant"), ("xg0", "exosystem"), ("xr0", "regulator")))


def _sigma(default):
    return (_arg("--sigma", default=None, help="switching signal: modes per sample '1,1,2,...', run lengths "
                 "'1x30,2x40,1x30', or a schedule of first samples 'schedule:0=1,30=2,70=1' with --samples "
                 f"(default: {default})"),
            _arg("--samples", type=int, default=None,
                 help="number of samples of a schedule (or the length a per-sample --sigma must have)"))


def _add_state_options(p, regulator):
    _add(p, _STATES if regulator else _STATES[:2])


def _command(sub, name, help, examples):
    return sub.add_parser(name, help=help, description=help[0].upper() + help[1:] + ".",
                          epilog="examples:\n" + "\n".join(f"  {e}" for e in examples),
                          formatter_class=argparse.RawDescriptionHelpFormatter)


# --- swreg campaign: its options and command live in cosim/campaign/command.py ---------------------------------
def _add_campaign_parser(sub):
    from cosim.campaign import command

    p = _command(sub, "campaign", command.HELP, command.EXAMPLES)
    command.add_arguments(p, lambda q: _add_state_options(q, regulator=True))
    p.set_defaults(func=lambda args, out: command.run(args, out, _load_verify_inputs))


def build_parser():
    """The ``swreg`` parser, built from :data:`COMMANDS` (and the campaign's own block)."""
    parser = argparse.ArgumentParser(prog="swreg", description="Switching regulators for linear switching systems: "
                                     "synthesis, verification, FMU export and co-simulation.",
                                     epilog="examples:\n  swreg reproduce -o swreg-out\n"
                                            "  swreg synthesize my_system.json -o design.json\n"
                                            "  swreg simulate out/plant.fmu out/regulator.fmu -o results.csv\n"
                                            "Set SWREG_DEBUG=1 to see a traceback on errors.",
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    from plant_fmu import __version__  # the package's __init__ only: no numpy

    parser.add_argument("--version", action="version", version=f"swreg {__version__}",
                        help="print swreg's version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, help, examples, arguments, command in COMMANDS:
        p = _command(sub, name, help, examples)
        _add(p, arguments)
        p.set_defaults(func=command)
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


def parse_sigma_text(text, samples=None, n_modes=None):
    """Parse the --sigma forms into a per-sample list of modes (see :func:`plant_fmu.signals.parse_sigma_text`)."""
    from plant_fmu.signals import parse_sigma_text as parse

    return parse(text, samples, n_modes).tolist()


def _sigma_option(args, n_modes=None):
    """The --sigma/--samples pair as an array, ``None`` when --sigma is not given (--samples alone is refused)."""
    from plant_fmu.signals import sigma_option

    return sigma_option(args.sigma, args.samples, n_modes)


def cmd_reproduce(args, out):
    from cosim.workflows import FMUOptions, reproduce

    spec = load_spec(args.spec)
    sigma = _sigma_option(args, spec.n_modes)
    with TerminalProgress() as progress:
        result = reproduce(args.out, spec=spec, options=_synthesis_options(args), x0=args.x0, xg0=args.xg0,
                           xr0=args.xr0, sigma=sigma, overwrite=args.force, progress=progress,
                           fmu=FMUOptions(args.backend, args.fmi_version, args.platforms))
    print(result.summary(), file=out)
    return EXIT_OK if result.verification.certified else EXIT_FAIL


def cmd_export(args, out):
    from regulator_fmu.design import load_design

    from cosim.workflows import export_fmus

    design = load_design(args.design)
    spec = _spec_for(design, args.spec)
    sigma = _sigma_option(args, spec.n_modes)
    if args.cross_check is not None:
        from cosim.interop.cross_check import check_destination

        check_destination(args.cross_check, spec, (args.fmi_version,), args.force)  # before the export writes
    built = export_fmus(design, spec, args.out, args.x0, args.xg0, args.xr0, sigma=sigma,
                        overwrite=args.force, backend=args.backend, fmi_version=args.fmi_version,
                        platforms=args.platforms)
    print("wrote " + ", ".join(str(p) for p in built.values()), file=out)
    if args.cross_check is not None:
        from cosim.interop.cross_check import write_cross_check

        folders = write_cross_check(design, spec, Path(args.cross_check), (args.x0, args.xg0, args.xr0), sigma=sigma,
                                    fmi_versions=(args.fmi_version,), backend=args.backend, overwrite=args.force,
                                    exported={args.fmi_version: built})
        print("wrote the FMI Cross-Check layout: " + ", ".join(str(f) for f in folders), file=out)
    return EXIT_OK


def _interface_counts(path):
    """``(p, m)``: the numbers of ``e[..]`` outputs and ``u[..]`` inputs of a plant FMU (0, 0 if unreadable)."""
    from plant_fmu.errors import FMUError
    from plant_fmu.fmi.describe import describe_fmu

    try:
        md = describe_fmu(path)
    except FMUError:
        return 0, 0
    return md.count("e"), md.count("u")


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
    from plant_fmu.inputs import check_input
    from plant_fmu.signals import check_samples, result_bytes

    from cosim.workflows import simulate_fmus

    targets = [(args.output, None)] if args.output is not None else []
    targets += [(args.plot, ".png")] if args.plot is not None else []
    check_targets(targets, args.force)  # every output is checked before the co-simulation
    for path in (args.plant, args.regulator):
        check_input(path, "FMU file")
    sigma = _simulation_sigma(args, out)
    p, m = _interface_counts(args.plant)
    check_samples(len(sigma), result_bytes(1, max(p, 1), max(m, 1)), what="the results")
    results = simulate_fmus(args.plant, args.regulator, sigma, (args.x0, args.xg0, args.xr0), args.engine,
                            args.coupling)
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


# name, help, examples, arguments, command: the table the parser is built from (the campaign has its own block)
COMMANDS = (
    ("synthesize", "check solvability and synthesize a regulator",
     ["swreg synthesize -o design.json              # the built-in example",
      "swreg synthesize my_system.json -o design.json --alpha-feedback 0.8",
      "swreg synthesize my_system.json -o design.json --force   # replace design.json"],
     (_SPEC, _arg("-o", "--out", dest="output", default="design.json", metavar="DESIGN.json",
                  help="design file to write (default design.json)"),
      _arg("--force", action="store_true", help="overwrite an existing design file"), _FORCE_SIZE, *_SYNTHESIS),
     cmd_synthesize),
    ("verify", "verify a regulator design against a spec",
     ["swreg verify design.json", "swreg verify my_system.json design.json --json"],
     (_SPEC_AND_DESIGN, _arg("--json", action="store_true", help="print one JSON object"),
      _arg("--depth", type=int, default=None,
           help="longest product length for the JSR lower bound (a positive integer)"),
      _arg("--jsr-seconds", type=float, default=30.0, metavar="S",
           help="time budget of the JSR lower-bound search (default 30; the output says how far it got)"),
      _FORCE_SIZE), cmd_verify),
    ("reproduce", "the paper's experiment end to end on the built-in example (or a spec)",
     ["swreg reproduce -o swreg-out",
      "swreg reproduce my_system.json -o out --sigma 1x50,2x50",
      "swreg reproduce -o out --force --xg0 2,0,1,0   # replace swreg's files in out/",
      "swreg reproduce -o out3 --fmi-version 3   # FMI 3.0 FMUs, co-simulated in Event Mode"],
     (_SPEC, _arg("-o", "--out", default="swreg-out", metavar="DIR", help="output folder (default swreg-out)"),
      _arg("--force", action="store_true", help="replace swreg's files in an existing output folder"),
      *_STATES, *_sigma("the spec's experiment"), *_SYNTHESIS, *_FMUS), cmd_reproduce),
    ("export", "build plant.fmu, regulator.fmu, switching.fmu and system.ssp from a design",
     ["swreg export design.json -o fmus", "swreg export design.json -o fmus --sigma 1x30,2x40,1x30",
      "swreg export design.json -o fmus --spec my_system.json --force",
      "swreg export design.json -o fmus --cross-check xc   # also the FMI Cross-Check layout in xc/"],
     (_arg("design", help="design JSON file"),
      _arg("--spec", default=None, help="spec JSON file (default: the one inside the design, else the built-in "
                                         "example)"),
      _arg("-o", "--out", required=True, metavar="DIR", help="output folder"),
      _arg("--force", action="store_true", help="overwrite existing FMUs in the folder"),
      _arg("--cross-check", default=None, metavar="DIR",
           help="also write the FMI Cross-Check layout of the plant and regulator FMUs (this FMI version, every "
                "platform they carry) into DIR: FMU, _in.csv, _ref.csv, _ref.opt, ReadMe.md"),
      *_STATES, *_sigma("the spec's experiment, else the built-in example's"), *_FMUS), cmd_export),
    ("simulate", "co-simulate a plant FMU and a regulator FMU",
     ["swreg simulate fmus/plant.fmu fmus/regulator.fmu -o results.csv --plot error.png",
      "swreg simulate plant.fmu regulator.fmu --sigma schedule:0=1,50=2 --samples 100",
      "swreg simulate plant.fmu regulator.fmu --engine libcosim"],
     (_arg("plant", help="plant FMU"), _arg("regulator", help="regulator FMU"),
      _arg("-o", "--out", dest="output", default=None, metavar="CSV", help="write the results as CSV to this file"),
      _arg("--force", action="store_true", help="overwrite an existing CSV or PNG file"),
      _arg("--plot", default=None, metavar="PNG", help="also plot the error to this PNG file"),
      _arg("--engine", choices=["fmpy", "libcosim"], default="fmpy",
           help="co-simulation engine: swreg's fmpy master (default) or OSP libcosim (needs the 'interop' extra; at "
                "a switching instant its u(k) uses the previous mode, see the README)"),
      _arg("--coupling", choices=["exact", "jacobi"], default="exact",
           help="fmpy engine: 'exact' (default), the paper's loop (FMI 3.0: in Event Mode; FMI 2.0: relies on the "
                "FMUs answering reads after writes, which FMI 2.0 does not promise) or 'jacobi', the conforming "
                "order of libcosim (a feedthrough arrives one sample late)"),
      *_STATES, *_sigma("the table of switching.fmu beside the plant FMU, as the export wrote it")), cmd_simulate),
    ("doctor", "print the environment a non-Python FMI host needs for swreg's FMUs",
     ["swreg doctor", "eval \"$(swreg doctor)\"   # then start the FMI host from this shell"], (), cmd_doctor),
)


def _print_warnings(caught):
    """Print swreg's own warnings (one line each) on stderr."""
    for w in caught:
        if (getattr(w.category, "__module__", "") or "").split(".")[0] in ("plant_fmu", "regulator_fmu", "cosim"):
            print(f"swreg: warning: {w.message}", file=sys.stderr)


class _Interrupt:
    """Counts Ctrl-C presses: an FMU running Python in this process (pythonfmu) turns the
    KeyboardInterrupt raised inside it into fmi2Fatal, and the error that follows is reported
    as the interruption it is."""

    count = 0
    terminated = False

    @classmethod
    def handler(cls, signum, frame):
        import signal

        cls.count += 1
        cls.terminated = cls.terminated or signum == signal.SIGTERM
        raise _Terminated if signum == signal.SIGTERM else KeyboardInterrupt


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every clean-up runs.  A subclass: CPython marks a plain
    KeyboardInterrupt seen by nested C-level code as unhandled and then exits by SIGINT (130)."""


def main(argv=None, out=None):
    """Run the command line; returns the exit code."""
    import signal

    from plant_fmu.files import force_hint

    previous = {}
    if threading.current_thread() is threading.main_thread():
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, _Interrupt.handler)
        if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:  # SIGTERM cleans up like Ctrl-C
            previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, _Interrupt.handler)
    _Interrupt.count, _Interrupt.terminated = 0, False
    hint = force_hint()
    force_hint("--force")  # refusals name the command line's option
    try:
        return _run(build_parser().parse_args(argv), sys.stdout if out is None else out)
    except KeyboardInterrupt:
        print("swreg: terminated" if _Interrupt.terminated else "swreg: interrupted", file=sys.stderr)
        return EXIT_TERMINATED if _Interrupt.terminated else EXIT_INTERRUPTED
    finally:
        force_hint(hint)
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _run(args, out):
    """The command, with swreg's warnings on stderr and an error as one line (the traceback with SWREG_DEBUG)."""
    from plant_fmu.errors import debug_enabled, exit_status

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                return args.func(args, out)
            finally:
                _print_warnings(caught)
    except Exception as exc:
        if debug_enabled():
            raise
        if _Interrupt.count:  # Ctrl-C inside an FMU surfaces as an FMU failure
            raise KeyboardInterrupt from None
        code, line = exit_status(exc)
        print(line, file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
