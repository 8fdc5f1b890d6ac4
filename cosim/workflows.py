"""The paper's experiment end to end: synthesize, export, co-simulate, compare, plot."""

import json
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plant_fmu import __version__
from plant_fmu.errors import ParameterTypeError, SwregError
from plant_fmu.fmi import DEFAULT_BACKEND, DEFAULT_FMI_VERSION, check_backend, check_fmi_version
from plant_fmu.files import OutputFolder, atomic_write, check_out_dir
from plant_fmu.signals import as_sigma, check_samples, result_bytes
from plant_fmu.spec import default_spec
from plant_fmu.validate import expect_type

from cosim.progress import phase_reporter

__all__ = ["EXPORT_FILES", "OUTPUT_FILES", "PHASES", "ExperimentResult", "FMUOptions", "export_fmus", "reproduce",
           "simulate_fmus", "simulate_libcosim"]

OUTPUT_FILES = ("design.json", "plant.fmu", "regulator.fmu", "switching.fmu", "system.ssp", "results.csv", "error.png",
                "summary.json")
EXPORT_FILES = ("plant.fmu", "regulator.fmu", "switching.fmu", "system.ssp")
#: the phases :func:`reproduce` reports to a ``progress`` callback, in order
PHASES = ("checking solvability", "synthesizing", "verifying", "simulating in numpy", "building FMUs",
          "co-simulating", "writing results", "done")


@dataclass(frozen=True)
class FMUOptions:
    """How :func:`reproduce` and :func:`export_fmus` build FMUs: ``backend`` (``"native"`` or ``"pythonfmu"``),
    ``fmi_version`` (2 or 3) and ``platforms`` of the native binaries (``None`` or ``"all"``: every platform,
    ``"host"``, or FMI 3.0 platform tuples; see :func:`plant_fmu.fmi.export_fmu`)."""

    backend: str = DEFAULT_BACKEND
    fmi_version: int = DEFAULT_FMI_VERSION
    platforms: object = None


def _fmu_options(fmu, overrides):
    """``fmu`` (an :class:`FMUOptions`, or None for the defaults) with ``overrides`` applied, every field checked
    and the platforms resolved against the toolchains found."""
    if fmu is None:
        fmu = FMUOptions()
    expect_type(fmu, FMUOptions, "fmu", "an FMUOptions (backend, fmi_version, platforms)")
    unknown = sorted(set(overrides) - {"backend", "fmi_version", "platforms"})
    if unknown:
        raise ParameterTypeError(f"unknown FMU option {unknown[0]!r}; expected backend, fmi_version or platforms")
    fmu = dataclasses.replace(fmu, **overrides)
    fmi_version, platforms = _check_backend_tools(fmu.backend, fmu.fmi_version, fmu.platforms)
    return FMUOptions(fmu.backend, fmi_version, platforms)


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


def export_fmus(design, spec, out_dir, x0=None, xg0=None, xr0=None, sigma=None, overwrite=False, fmu=None,
                **fmu_options):
    """Build ``plant.fmu``, ``regulator.fmu``, ``switching.fmu`` and ``system.ssp`` into ``out_dir``.

    ``sigma`` (any form :func:`plant_fmu.signals.as_sigma` accepts) defaults
    to the spec's experiment signal, else the built-in example's.  ``fmu``
    (an :class:`FMUOptions`) or the keywords ``backend`` (``"native"``, the
    default: generated C, needs a C compiler now and nothing at run time, or
    ``"pythonfmu"``), ``fmi_version`` (2, the default, or 3: FMI 3.0
    Co-Simulation with Event Mode, native backend only) and ``platforms``
    (the native binaries' platforms: ``"all"``, the default, ``"host"`` or FMI
    3.0 platform tuples; see :func:`plant_fmu.fmi.export_fmu`) say how.  Everything
    is checked first (design against spec, σ against the modes, initial
    states, the output folder: a non-empty one is refused unless
    ``overwrite``, and then only the four files are replaced).  The folder is
    claimed for this run (a second run on it fails at once), the files are
    built in a staging folder and swapped in only when all four are built
    (:class:`plant_fmu.files.OutputFolder`), so a failure leaves nothing
    behind.  Returns a dict name -> path.
    """
    fmu = _fmu_options(fmu, fmu_options)
    check_out_dir(out_dir, overwrite, EXPORT_FILES, empty=False)
    design.check_against(spec)
    sigma = _experiment_sigma(spec, sigma, fallback_to_example=True)
    x0, xg0, xr0 = spec.initial_state(x0, xg0, xr0, nr=design.nr)
    with OutputFolder(out_dir, EXPORT_FILES, overwrite, empty=False) as folder:
        _build_fmus(design, spec, folder, (x0, xg0, xr0), sigma, fmu)
    return {name: folder.path / name for name in EXPORT_FILES}


def _build_fmus(design, spec, folder, state, sigma, fmu):
    """Build the four files of :data:`EXPORT_FILES` at ``folder[name]`` (everything checked already)."""
    from plant_fmu.models.plant import build_plant_fmu
    from plant_fmu.models.switching import build_switching_fmu
    from regulator_fmu.models.regulator import build_regulator_fmu

    from cosim.interop.ssp import write_ssp

    x0, xg0, xr0 = state
    stop = spec.stop_time(len(sigma))
    versions = {"backend": fmu.backend, "fmi_version": fmu.fmi_version, "platforms": fmu.platforms}
    build_plant_fmu(spec, folder["plant.fmu"], x0=x0, xg0=xg0, stop_time=stop, **versions)
    build_regulator_fmu(design, folder["regulator.fmu"], xr0=xr0, stop_time=stop, **versions)
    build_switching_fmu(sigma.tolist(), spec.sampling_time, folder["switching.fmu"], spec.n_modes, **versions)
    write_ssp(folder["system.ssp"], folder["plant.fmu"], folder["regulator.fmu"], folder["switching.fmu"], x0, xg0,
              xr0, stop, spec.sampling_time)


def reproduce(out_dir="swreg-out", spec=None, options=None, x0=None, xg0=None, xr0=None, sigma=None,
              overwrite=False, progress=True, fmu=None):
    """Run the paper's experiment end to end.

    Synthesize a regulator for ``spec`` (the built-in example by default),
    write ``design.json``, build ``plant.fmu`` and ``regulator.fmu``,
    co-simulate them under the experiment's switching signal, compare with the
    numpy simulation, write ``results.csv``, ``error.png`` and
    ``summary.json``.

    Parameters
    ----------
    out_dir : path
        Output folder; an existing non-empty folder is refused unless
        ``overwrite`` (then only swreg's own files in it are replaced).
    spec : SwitchingSystem, optional
    options : SynthesisOptions, optional
    x0, xg0, xr0 : array_like, optional
        Initial states (the spec's experiment, else documented defaults).
    sigma : sequence of int, dict or str, optional
        Switching signal in any form :func:`plant_fmu.signals.as_sigma`
        accepts (the spec's experiment by default).
    overwrite : bool
        Replace swreg's files in a non-empty ``out_dir``.
    progress : bool or callable
        ``True``: the co-simulation's own progress bar on a terminal for long
        runs; ``False``: nothing; a callable: called as ``progress(phase,
        elapsed_seconds)`` at the start of each phase of :data:`PHASES`.
    fmu : FMUOptions, optional
        How the FMUs are built: ``backend`` ``"native"`` (default) or
        ``"pythonfmu"`` (see :func:`plant_fmu.fmi.export_fmu`), and
        ``fmi_version`` 2 (default) or 3; FMI 3.0 FMUs are co-simulated in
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

    report_phase = phase_reporter(progress)
    fmu = _fmu_options(fmu, {})  # checked before any synthesis: the export would fail after it
    spec = default_spec() if spec is None else spec
    options = SynthesisOptions() if options is None else options
    out_dir = check_out_dir(out_dir, overwrite, OUTPUT_FILES)
    sigma = _experiment_sigma(spec, sigma, fallback_to_example=False)
    spec.stop_time(len(sigma))
    check_samples(len(sigma), result_bytes(1, spec.p, spec.m, copies=4), what="the results")
    spec.initial_state(x0, xg0)  # plant and exosystem states are checked before the synthesis
    # the folder is claimed before any work (a second run on it fails at once); everything is built in a staging
    # folder, then swapped in: a failure leaves nothing half-written
    with OutputFolder(out_dir, OUTPUT_FILES, overwrite) as tmp:
        report_phase("checking solvability")
        report = check_solvability(spec, options.lmi("feedback"), options.lmi("observer"))
        report_phase("synthesizing")
        design = synthesize(spec, options, report=report)
        x0, xg0, xr0 = spec.initial_state(x0, xg0, xr0, nr=design.nr)
        report_phase("verifying")
        verification = verify(spec, design)
        report_phase("simulating in numpy")
        reference = simulate_closed_loop(spec, design, sigma, x0, xg0, xr0)
        design.save(tmp["design.json"])
        report_phase("building FMUs")
        _build_fmus(design, spec, tmp, (x0, xg0, xr0), sigma, fmu)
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
            "fmu_backend": fmu.backend,
            "fmi_version": f"{fmu.fmi_version}.0",
            "fmu_platforms": list(fmu.platforms) if fmu.backend == "native" else None,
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
    return ExperimentResult(out_dir=out_dir, files={name: out_dir / name for name in OUTPUT_FILES}, report=report,
                            verification=verification, results=results, reference=reference, deviation=deviation,
                            initial_state={"x0": x0, "xg0": xg0, "xr0": xr0})


def simulate_fmus(plant, regulator, sigma, state=(None, None, None), engine="fmpy", coupling="exact"):
    """Co-simulate two FMUs under ``sigma`` (an array) with swreg's fmpy master or OSP libcosim; a Results.

    ``state`` is ``(x0, xg0, xr0)`` (``None``: the FMUs' start values); ``coupling`` applies to the fmpy engine.
    """
    x0, xg0, xr0 = state
    if engine == "libcosim":
        return simulate_libcosim(plant, regulator, sigma.tolist(), x0, xg0, xr0)
    from cosim.master import cosimulate

    return cosimulate(plant, regulator, sigma, x0=x0, xg0=xg0, xr0=xr0, coupling=coupling)


def simulate_libcosim(plant, regulator, sigma, x0=None, xg0=None, xr0=None):
    """Co-simulate ``plant`` and ``regulator`` with OSP libcosim under ``sigma`` (a list of modes); a Results."""
    import tempfile

    from plant_fmu.fmi.describe import describe_fmu
    from plant_fmu.models.switching import build_switching_fmu

    from cosim.interop.libcosim import run_fmus_libcosim

    md = describe_fmu(plant)
    p, m = md.count("e"), md.count("u")
    ts = float(md.step_size)
    with tempfile.TemporaryDirectory() as tmp:
        sw = build_switching_fmu(sigma, ts, Path(tmp) / "switching.fmu")
        return run_fmus_libcosim(plant, regulator, sw, len(sigma), ts, p, m, x0, xg0, xr0)
