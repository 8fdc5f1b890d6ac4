"""The paper's experiment end to end: synthesize, export, co-simulate, compare, plot."""

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plant_fmu import __version__
from plant_fmu.errors import OutputError, SwregError
from plant_fmu.fmi import DEFAULT_BACKEND, DEFAULT_FMI_VERSION, check_backend, check_fmi_version
from plant_fmu.files import atomic_write, check_targets, staged
from plant_fmu.signals import as_sigma, check_samples, result_bytes
from plant_fmu.spec import default_spec

__all__ = ["EXPORT_FILES", "OUTPUT_FILES", "PHASES", "ExperimentResult", "export_fmus", "reproduce"]

OUTPUT_FILES = ("design.json", "plant.fmu", "regulator.fmu", "switching.fmu", "system.ssp", "results.csv", "error.png",
                "summary.json")
EXPORT_FILES = ("plant.fmu", "regulator.fmu", "switching.fmu", "system.ssp")
#: the phases :func:`reproduce` reports to a ``progress`` callback, in order
PHASES = ("checking solvability", "synthesizing", "verifying", "simulating in numpy", "building FMUs",
          "co-simulating", "writing results", "done")


@dataclass(frozen=True, eq=False)
class ExperimentResult:
    """What :func:`reproduce` produced and measured.

    Attributes
    ----------
    out_dir : Path
    files : dict
        Name -> path of every file written.
    report : SolvabilityReport
    verification : Verification
    results : Results
        The co-simulation.
    reference : Results
        The numpy simulation of the same loop.
    deviation : float
        Largest absolute difference between the two.
    initial_state : dict
        ``x0``, ``xg0``, ``xr0`` used.
    """

    out_dir: Path
    files: dict
    report: object
    verification: object
    results: object
    reference: object
    deviation: float
    initial_state: dict

    def summary(self):
        """A short human-readable summary."""
        e0 = np.abs(self.results.e[0]).max()
        eK = np.abs(self.results.e[-1]).max()
        lines = [
            "solvability: " + ("solvable" if self.report.solvable else "NOT solvable"),
        ]
        for c in self.report.conditions:
            lines.append(f"  [{c.tag}] {c.title}")
        v = self.verification
        lines += [
            f"certificate: {'certified' if v.certified else 'NOT certified'} (JSR in [{v.jsr_lower:.4f}, "
            f"{v.jsr_upper:.4f}], structural residual {v.structural_residual:.1e})" if v.jsr_upper is not None
            else f"certificate: NOT certified (JSR lower bound {v.jsr_lower:.4f})",
            f"co-simulation: {len(self.results)} samples, t = {self.results.time[0]:g} .. {self.results.time[-1]:g} s",
            f"max |e| at t = 0: {e0:.4g}; at t = {self.results.time[-1]:g} s: {eK:.3e}",
            f"co-simulation vs numpy simulation: max deviation {self.deviation:.2e}",
            "files: " + ", ".join(str(p) for p in self.files.values()),
        ]
        return "\n".join(lines)


def _prepare_out_dir(out_dir, force):
    out_dir = Path(out_dir)
    if out_dir.exists():
        if not out_dir.is_dir():
            raise OutputError(f"{out_dir} exists and is not a folder")
        if any(out_dir.iterdir()) and not force:
            raise OutputError(f"output folder {out_dir} exists and is not empty; not overwriting it "
                             "(use --force to replace swreg's files in it)")
    return out_dir


def _experiment_sigma(spec, sigma, fallback_to_example):
    """``sigma`` in any accepted form, checked against the spec's modes; else the spec's (or the example's)."""
    if sigma is not None:
        return as_sigma(sigma, spec.n_modes)
    if spec.experiment is not None and spec.experiment.sigma is not None:
        return spec.experiment.sigma
    example = default_spec().experiment.sigma
    if fallback_to_example and int(example.max()) <= spec.n_modes:
        return example
    raise SwregError("the spec has no experiment switching signal; give one (--sigma)")


def _check_backend_tools(backend, fmi_version, platforms=None):
    """The backend, FMI version and platforms checked, and for the native backend the compilers found, before
    any work (without the cross toolchain: one warning that only the host platform is built).

    Returns the FMI version as an int and the platforms as a tuple of FMI 3.0 platform tuples."""
    from plant_fmu.fmi.platforms import parse_platforms

    check_backend(backend)
    fmi_version = check_fmi_version(fmi_version, backend)
    chosen = tuple(p.tuple for p in parse_platforms(platforms))
    if backend == "native":
        from plant_fmu.fmi.native import find_toolchain

        chosen = tuple(p.tuple for p, _ in find_toolchain(chosen))
    return fmi_version, chosen


def export_fmus(design, spec, out_dir, x0=None, xg0=None, xr0=None, sigma=None, overwrite=False,
                backend=DEFAULT_BACKEND, fmi_version=DEFAULT_FMI_VERSION, *, platforms=None):
    """Build ``plant.fmu``, ``regulator.fmu``, ``switching.fmu`` and ``system.ssp`` into ``out_dir``.

    ``sigma`` (any form :func:`plant_fmu.signals.as_sigma` accepts) defaults
    to the spec's experiment signal, else the built-in example's.  ``backend``
    is ``"native"`` (generated C, the default: needs a C compiler now, nothing
    at run time) or ``"pythonfmu"``; ``fmi_version`` is 2 (default) or 3 (FMI
    3.0 Co-Simulation with Event Mode, native backend only); ``platforms``
    the native binaries' platforms (``"all"``, the default, ``"host"`` or FMI 3.0
    platform tuples; see :func:`plant_fmu.fmi.export_fmu`).  Everything
    is checked first (design against spec, σ against the modes, initial
    states, the four targets: existing ones are refused unless ``overwrite``);
    the files are built in a staging folder and moved into place only when all
    four are built, so a failure leaves nothing behind.  Returns a dict
    name -> path.
    """
    from plant_fmu.models.plant import build_plant_fmu
    from plant_fmu.models.switching import build_switching_fmu
    from regulator_fmu.models.regulator import build_regulator_fmu

    from cosim.interop.ssp import write_ssp

    fmi_version, platforms = _check_backend_tools(backend, fmi_version, platforms)
    out_dir = Path(out_dir)
    design.check_against(spec)
    sigma = _experiment_sigma(spec, sigma, fallback_to_example=True)
    x0, xg0, xr0 = spec.initial_state(x0, xg0, xr0, nr=design.nr)
    stop = len(sigma) * spec.sampling_time
    targets = {name: out_dir / name for name in EXPORT_FILES}
    with staged(targets.values(), force=overwrite) as stage:
        tmp = {name: stage[path] for name, path in targets.items()}
        versions = {"backend": backend, "fmi_version": fmi_version, "platforms": platforms}
        build_plant_fmu(spec, tmp["plant.fmu"], x0=x0, xg0=xg0, stop_time=stop, **versions)
        build_regulator_fmu(design, tmp["regulator.fmu"], xr0=xr0, stop_time=stop, **versions)
        build_switching_fmu(sigma.tolist(), spec.sampling_time, tmp["switching.fmu"], spec.n_modes, **versions)
        write_ssp(tmp["system.ssp"], tmp["plant.fmu"], tmp["regulator.fmu"], tmp["switching.fmu"], x0, xg0, xr0,
                  stop, spec.sampling_time)
    return dict(targets)


def _reporter(progress):
    """A function ``report(phase)`` that calls ``progress(phase, elapsed_seconds)`` when it is callable."""
    start = time.monotonic()

    def report(phase):
        if callable(progress):
            progress(phase, time.monotonic() - start)

    return report


def reproduce(out_dir="swreg-out", spec=None, options=None, x0=None, xg0=None, xr0=None, sigma=None,
              force=False, progress=True, backend=DEFAULT_BACKEND, fmi_version=DEFAULT_FMI_VERSION, *, platforms=None):
    """Run the paper's experiment end to end.

    Synthesize a regulator for ``spec`` (the built-in example by default),
    write ``design.json``, build ``plant.fmu`` and ``regulator.fmu``,
    co-simulate them under the experiment's switching signal, compare with the
    numpy simulation, write ``results.csv``, ``error.png`` and
    ``summary.json``.

    Parameters
    ----------
    out_dir : path
        Output folder; an existing non-empty folder is refused unless ``force``
        (then only swreg's own files in it are replaced).
    spec : SwitchingSystem, optional
    options : SynthesisOptions, optional
    x0, xg0, xr0 : array_like, optional
        Initial states (the spec's experiment, else documented defaults).
    sigma : sequence of int, dict or str, optional
        Switching signal in any form :func:`plant_fmu.signals.as_sigma`
        accepts (the spec's experiment by default).
    force : bool
        Replace swreg's files in a non-empty ``out_dir``.
    progress : bool or callable
        ``True``: the co-simulation's own progress bar on a terminal for long
        runs; ``False``: nothing; a callable: called as ``progress(phase,
        elapsed_seconds)`` at the start of each phase of :data:`PHASES`.
    backend : {"native", "pythonfmu"}
        How the FMUs are built (see :func:`plant_fmu.fmi.export_fmu`).
    fmi_version : {2, 3}
        FMI 2.0 (default) or FMI 3.0 FMUs; FMI 3.0 FMUs are co-simulated in
        Event Mode, a calling sequence the standard allows.
    platforms : None, str or sequence of str
        The native FMUs' binary platforms: ``"all"`` (default, or ``$SWREG_PLATFORMS``),
        ``"host"`` or FMI 3.0 platform tuples (see :func:`plant_fmu.fmi.export_fmu`).

    Returns
    -------
    ExperimentResult

    Notes
    -----
    Everything that can be checked before the work is checked first: the
    output folder and every target in it, the switching signal against the
    spec's modes, the initial states of plant and exosystem, and the memory
    the results need.  All files are written into a staging folder and moved
    into place at the end, so a failure (or Ctrl-C) leaves nothing half-written.
    """
    from regulator_fmu.solvability import check_solvability
    from regulator_fmu.synthesis import SynthesisOptions, synthesize
    from regulator_fmu.verification import verify

    from cosim.master import cosimulate
    from cosim.reference.loop import simulate_closed_loop
    from cosim.plots import plot_error

    report_phase = _reporter(progress)
    # before any synthesis: the export would fail after it
    fmi_version, platforms = _check_backend_tools(backend, fmi_version, platforms)
    spec = default_spec() if spec is None else spec
    options = SynthesisOptions() if options is None else options
    out_dir = _prepare_out_dir(out_dir, force)
    targets = {name: out_dir / name for name in OUTPUT_FILES}
    check_targets(targets.values(), force, create_parents=True)
    sigma = _experiment_sigma(spec, sigma, fallback_to_example=False)
    check_samples(len(sigma), result_bytes(1, spec.p, spec.m, copies=4), what="the results")
    spec.initial_state(x0, xg0)  # plant and exosystem states are checked before the synthesis
    report_phase("checking solvability")
    report = check_solvability(spec, options.lmi("feedback"), options.lmi("observer"))
    report_phase("synthesizing")
    design = synthesize(spec, options, report=report)
    x0, xg0, xr0 = spec.initial_state(x0, xg0, xr0, nr=design.nr)
    report_phase("verifying")
    verification = verify(spec, design)
    report_phase("simulating in numpy")
    reference = simulate_closed_loop(spec, design, sigma, x0, xg0, xr0)

    # everything is built in a staging folder, then moved into place: a failure leaves nothing half-written
    with staged(targets.values(), force=force) as stage:
        tmp = {name: stage[path] for name, path in targets.items()}
        design.save(tmp["design.json"])
        report_phase("building FMUs")
        export_fmus(design, spec, tmp["plant.fmu"].parent, x0, xg0, xr0, sigma=sigma, backend=backend,
                    fmi_version=fmi_version, platforms=platforms)
        report_phase("co-simulating")
        results = cosimulate(tmp["plant.fmu"], tmp["regulator.fmu"], sigma,
                             progress=bool(progress) and not callable(progress))
        deviation = results.max_abs_difference(reference)
        report_phase("writing results")
        results.to_csv(tmp["results.csv"])
        plot_error(results, tmp["error.png"], title=f"{spec.name}: regulated error e = r − y (co-simulated FMUs)")
        summary = {
            "swreg_version": __version__,
            "spec": spec.name,
            "fmu_backend": backend,
            "fmi_version": f"{fmi_version}.0",
            "fmu_platforms": list(platforms) if backend == "native" else None,
            "sampling_time_s": spec.sampling_time,
            "samples": len(results),
            "sigma": {"per_sample": [int(s) for s in sigma]},
            "solvable": report.solvable,
            "conditions": [c.to_dict() for c in report.conditions],
            "verification": verification.to_dict(),
            "max_abs_error_initial": float(np.abs(results.e[0]).max()),
            "max_abs_error_final": float(np.abs(results.e[-1]).max()),
            "cosim_vs_numpy_max_deviation": deviation,
            "initial_state": {"x0": x0.tolist(), "xg0": xg0.tolist(), "xr0": xr0.tolist()},
        }
        atomic_write(tmp["summary.json"], json.dumps(summary, indent=1))
    report_phase("done")
    return ExperimentResult(out_dir=out_dir, files=dict(targets), report=report, verification=verification,
                            results=results, reference=reference, deviation=deviation,
                            initial_state={"x0": x0, "xg0": xg0, "xr0": xr0})
