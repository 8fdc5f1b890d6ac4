"""The paper's experiment end to end: synthesize, export, co-simulate, compare, plot."""

import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plant_fmu.exceptions import SwregError
from plant_fmu.fmi import DEFAULT_BACKEND, DEFAULT_FMI_VERSION, check_backend, check_fmi_version
from plant_fmu.fmi.native import find_compiler
from plant_fmu.fmu import build_plant_fmu
from plant_fmu.spec import default_spec
from plant_fmu.switching import build_switching_fmu
from regulator_fmu.fmu import build_regulator_fmu
from regulator_fmu.solvability import check_solvability
from regulator_fmu.synthesis import SynthesisOptions, synthesize
from regulator_fmu.verify import verify

from .master import cosimulate
from .numpy_sim import simulate_closed_loop
from .plots import plot_error
from .ssp import write_ssp

__all__ = ["ExperimentResult", "reproduce", "export_fmus", "OUTPUT_FILES"]

OUTPUT_FILES = ("design.json", "plant.fmu", "regulator.fmu", "switching.fmu", "system.ssp", "results.csv", "error.png",
                "summary.json")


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
            raise SwregError(f"{out_dir} exists and is not a folder")
        if any(out_dir.iterdir()) and not force:
            raise SwregError(f"output folder {out_dir} exists and is not empty; not overwriting it "
                             "(use --force to replace swreg's files in it)")
    return out_dir


def export_fmus(design, spec, out_dir, x0=None, xg0=None, xr0=None, sigma=None, overwrite=False,
                backend=DEFAULT_BACKEND, fmi_version=DEFAULT_FMI_VERSION):
    """Build ``plant.fmu``, ``regulator.fmu``, ``switching.fmu`` and ``system.ssp`` into ``out_dir``.

    ``sigma`` (per sample) defaults to the spec's experiment signal, else the
    built-in example's.  ``backend`` is ``"native"`` (generated C, the default)
    or ``"pythonfmu"``.  ``fmi_version`` is 2 (default) or 3 (FMI 3.0
    Co-Simulation with Event Mode, native backend only).  Returns a dict name -> path.
    """
    check_backend(backend)
    fmi_version = check_fmi_version(fmi_version, backend)
    if backend == "native":
        find_compiler()  # before anything is built
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    design.check_against(spec)
    if sigma is None:
        sigma = spec.experiment.sigma if spec.experiment is not None and spec.experiment.sigma is not None \
            else default_spec().experiment.sigma
    x0, xg0, xr0 = spec.initial_state(x0, xg0, xr0, nr=design.nr)
    stop = len(sigma) * spec.sampling_time
    targets = {name: out_dir / name for name in ("plant.fmu", "regulator.fmu", "switching.fmu", "system.ssp")}
    if not overwrite:
        existing = [str(p) for p in targets.values() if p.exists()]
        if existing:
            raise SwregError("; ".join(f"{p} exists already" for p in existing) + "; not overwriting (use --force)")
    plant = build_plant_fmu(spec, targets["plant.fmu"], x0=x0, xg0=xg0, overwrite=overwrite, stop_time=stop,
                            backend=backend, fmi_version=fmi_version)
    reg = build_regulator_fmu(design, targets["regulator.fmu"], xr0=xr0, overwrite=overwrite, stop_time=stop,
                              backend=backend, fmi_version=fmi_version)
    switching = build_switching_fmu(sigma, spec.sampling_time, targets["switching.fmu"], spec.n_modes,
                                    overwrite=overwrite, backend=backend, fmi_version=fmi_version)
    ssp = write_ssp(targets["system.ssp"], plant, reg, switching, x0, xg0, xr0, stop, spec.sampling_time,
                    overwrite=overwrite)
    return {"plant.fmu": plant, "regulator.fmu": reg, "switching.fmu": switching, "system.ssp": ssp}


def reproduce(out_dir="swreg-out", spec=None, options=None, x0=None, xg0=None, xr0=None, sigma=None,
              force=False, progress=True, backend=DEFAULT_BACKEND, fmi_version=DEFAULT_FMI_VERSION):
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
    sigma : sequence of int, optional
        Switching signal (the spec's experiment by default).
    backend : {"native", "pythonfmu"}
        How the FMUs are built (see :func:`plant_fmu.fmi.export_fmu`).
    fmi_version : {2, 3}
        FMI 2.0 (default) or FMI 3.0 FMUs; FMI 3.0 FMUs are co-simulated in
        Event Mode, a calling sequence the standard allows.

    Returns
    -------
    ExperimentResult
    """
    spec = default_spec() if spec is None else spec
    check_backend(backend)
    fmi_version = check_fmi_version(fmi_version, backend)
    if backend == "native":
        find_compiler()  # before any synthesis: the export would fail after it
    options = SynthesisOptions() if options is None else options
    out_dir = _prepare_out_dir(out_dir, force)
    if sigma is None:
        if spec.experiment is None or spec.experiment.sigma is None:
            raise SwregError("the spec has no experiment switching signal; give one (--sigma)")
        sigma = spec.experiment.sigma
    report = check_solvability(spec, options.lmi("feedback"), options.lmi("observer"))
    design = synthesize(spec, options, report=report)
    x0, xg0, xr0 = spec.initial_state(x0, xg0, xr0, nr=design.nr)
    verification = verify(spec, design)
    reference = simulate_closed_loop(spec, design, sigma, x0, xg0, xr0)

    # write everything into a staging folder first, then move into place: a failure leaves nothing half-written
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".swreg-", dir=out_dir) as tmp:
        tmp = Path(tmp)
        design.save(tmp / "design.json")
        built = export_fmus(design, spec, tmp, x0, xg0, xr0, sigma=sigma, backend=backend, fmi_version=fmi_version)
        results = cosimulate(built["plant.fmu"], built["regulator.fmu"], sigma, progress=progress)
        deviation = results.max_abs_difference(reference)
        results.to_csv(tmp / "results.csv")
        plot_error(results, tmp / "error.png",
                   title=f"{spec.name}: regulated error e = r − y (co-simulated FMUs)")
        summary = {
            "spec": spec.name,
            "fmu_backend": backend,
            "fmi_version": f"{fmi_version}.0",
            "solvable": report.solvable,
            "conditions": [c.to_dict() for c in report.conditions],
            "verification": verification.to_dict(),
            "samples": len(results),
            "max_abs_error_initial": float(np.abs(results.e[0]).max()),
            "max_abs_error_final": float(np.abs(results.e[-1]).max()),
            "cosim_vs_numpy_max_deviation": deviation,
            "initial_state": {"x0": x0.tolist(), "xg0": xg0.tolist(), "xr0": xr0.tolist()},
        }
        (tmp / "summary.json").write_text(json.dumps(summary, indent=1))
        files = {}
        for name in OUTPUT_FILES:
            target = out_dir / name
            shutil.move(str(tmp / name), target)
            files[name] = target
    return ExperimentResult(out_dir=out_dir, files=files, report=report, verification=verification,
                            results=results, reference=reference, deviation=deviation,
                            initial_state={"x0": x0, "xg0": xg0, "xr0": xr0})
