"""The FMI Cross-Check layout of swreg's plant and regulator FMUs (modelica/fmi-cross-check, rules 4.1).

For every FMI version and every platform whose binaries the FMU carries::

    fmus/<FMI version>/cs/<platform>/swreg/<swreg version>/<model>/
        <model>.fmu       the FMU (every platform's binaries, as exported)
        <model>_in.csv    the inputs, one row per sample t_k = k Ts
        <model>_ref.csv   the outputs an importer records, from the numpy oracle (no FMU involved)
        <model>_ref.opt   StartTime, StopTime, StepSize (= Ts), RelTol, OutputIntervalLength
        ReadMe.md         what the FMU is, how the reference was computed, how to reproduce it

``<platform>`` is the name of the FMU's ``binaries/`` folder (FMI 2.0: ``linux64``, ``win64``, ...; FMI 3.0:
``x86_64-linux``, ...). The cross-check rules and fmpy's ``validate_vendor_repo`` know FMI 1.0/2.0 and the
platforms ``c-code``, ``darwin64``, ``linux32``, ``linux64``, ``win32``, ``win64``; the other folders follow the
same layout.

The inputs are those of the closed loop (:func:`cosim.reference.loop.simulate_closed_loop`): the plant gets
``u(k)`` and ``sigma(k)``, the regulator ``e(k)`` and ``sigma(k)``. Each FMU is then driven alone by its table,
as a table-driven importer does in FMI 2.0 and in FMI 3.0 Step Mode (fmpy's ``simulate_fmu``): the inputs of
``t_k`` are set before the step from ``t_k``, and the row at ``t_k`` (``k >= 1``) is read after that step, with
the inputs of ``t_{k-1}`` still held (:func:`cosim.reference.couplings.step_mode_open_loop`). At a switching
instant this row uses the previous mode; everywhere else it equals the closed loop.
"""

import re
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from plant_fmu import __version__
from plant_fmu.errors import OutputError
from plant_fmu.fmi import DEFAULT_BACKEND, check_backend, check_fmi_version
from plant_fmu.files import staged

__all__ = ["CSV_LIMIT", "REPRODUCIBLE", "TOOL", "check_destination", "cross_check_tables", "fmu_platforms",
           "write_cross_check"]

#: the tool ID of the layout's ``<Tool_Name>`` folder
TOOL = "swreg"
#: the rules' size limit of a CSV file (bytes)
CSV_LIMIT = 1_000_000


def fmu_platforms(fmu):
    """The names of the ``binaries/<platform>/`` folders an FMU carries, sorted."""
    with zipfile.ZipFile(fmu) as z:
        parts = (name.split("/") for name in z.namelist())
        return sorted({p[1] for p in parts if len(p) > 2 and p[0] == "binaries" and p[1] and p[2]})


def _model_names(spec):
    base = re.sub(r"[^A-Za-z0-9_]", "_", spec.name).strip("_") or "swreg"
    return {"plant": f"{base}_plant", "regulator": f"{base}_regulator"}


#: the deviation (relative to the largest output) up to which a reference counts as reproducible
REPRODUCIBLE = 1e-6


def _reproducible_samples(sigma, inputs, states, F, G, H, scale, seed=0, runs=8):
    """How many leading samples of an open-loop run any IEEE-754 double importer reproduces to ``REPRODUCIBLE``.

    Driven alone by a table, an FMU has no feedback: rounding errors grow with the products of its state
    matrices (swreg's regulators have spectral radii above 1 on their own).  Rounding is modelled as a
    random error of one unit roundoff per term (``eps * (|F| |s| + |G| |u|)``) injected at every step and
    propagated through the same matrices; the run counts as reproducible while the output error of every
    realization stays below ``REPRODUCIBLE * scale``.
    """
    rng = np.random.default_rng(seed)
    eps = np.finfo(float).eps
    delta = np.zeros((runs, states.shape[1]))
    for k, i in enumerate(sigma):
        if k and np.abs(delta @ H(int(sigma[k - 1])).T).max() > REPRODUCIBLE * scale:
            return k
        bound = eps * (np.abs(F(i)) @ np.abs(states[k]) + np.abs(G(i)) @ np.abs(inputs[k]))
        delta = delta @ F(i).T + rng.uniform(-1, 1, size=delta.shape) * bound
    return len(sigma)


def _open_loop(sigma, inputs, state0, F, G, H, J):
    """Rows of one table-driven FMU (:func:`step_mode_open_loop` of ``s' = F s + G v``, ``out = H s + J v``)
    and the number of leading rows an importer reproduces."""
    from cosim.reference.couplings import step_mode_open_loop

    rows = step_mode_open_loop(sigma, inputs, state0, lambda i, s, v: H(i) @ s + J(i) @ v,
                               lambda i, s, v: F(i) @ s + G(i) @ v)
    states = [np.asarray(state0, dtype=float)]
    for i, v in zip(sigma[:-1], inputs[:-1]):
        states.append(F(i) @ states[-1] + G(i) @ v)
    scale = max(float(np.abs(rows).max()), np.finfo(float).tiny)
    return rows, max(2, _reproducible_samples(sigma, inputs, np.array(states), F, G, H, scale))


def cross_check_tables(spec, design, sigma, x0=None, xg0=None, xr0=None):
    """The input and reference tables of the plant and the regulator, from the numpy oracle.

    Each table stops where a table-driven importer could still reproduce it (see
    :func:`_reproducible_samples`): for an open-loop unstable FMU that is before the end of ``sigma``.

    Returns
    -------
    dict
        ``{"plant": (inputs, reference), "regulator": (inputs, reference)}``; each table is
        ``(names, rows)`` with ``names[0] == "time"`` and ``rows`` an array of shape ``(K, len(names))``.
    """
    from cosim.reference.loop import simulate_closed_loop

    loop = simulate_closed_loop(spec, design, sigma, x0, xg0, xr0)
    x, xg, xr = spec.initial_state(x0, xg0, xr0, nr=design.nr)
    n, ng, p, m = spec.n, spec.ng, spec.p, spec.m
    sig = [int(s) for s in loop.sigma]

    def plant_F(i):
        mo = spec.mode(i)
        return np.block([[mo.A, mo.D], [np.zeros((ng, n)), mo.Ag]])

    def plant_H(i):
        mo = spec.mode(i)
        return np.block([[-mo.C, mo.Eg], [mo.C, np.zeros((p, ng))], [np.zeros((p, n)), mo.Eg]])

    plant_rows, Kp = _open_loop(sig, loop.u, np.concatenate([x, xg]), plant_F,
                                lambda i: np.vstack([spec.mode(i).B, np.zeros((ng, m))]), plant_H,
                                lambda i: np.zeros((3 * p, m)))
    reg_rows, Kr = _open_loop(sig, loop.e, xr, lambda i: design.N[i - 1], lambda i: design.M[i - 1],
                              lambda i: design.L[i - 1], lambda i: design.K[i - 1])
    t = loop.time[:, None]
    s = np.asarray(sig, dtype=float)[:, None]
    names = {g: [f"{g}[{j}]" for j in range(1, k + 1)] for g, k in (("e", p), ("y", p), ("r", p), ("u", m))}
    return {
        "plant": ((["time", *names["u"], "sigma"], np.hstack([t, loop.u, s])[:Kp]),
                  (["time", *names["e"], *names["y"], *names["r"]], np.hstack([t, plant_rows])[:Kp])),
        "regulator": ((["time", *names["e"], "sigma"], np.hstack([t, loop.e, s])[:Kr]),
                      (["time", *names["u"]], np.hstack([t, reg_rows])[:Kr])),
    }


def _csv_text(names, rows):
    """The rules' CSV: quoted names, unquoted C float literals (``sigma`` as an integer, times on the grid as
    ``results.csv`` writes them), no trailing comma."""
    from cosim.results import grid_time_text

    integer = [name == "sigma" for name in names[1:]]
    lines = [",".join(f'"{n}"' for n in names)]
    for t, *row in rows.tolist():
        lines.append(",".join([grid_time_text(t), *(str(int(v)) if whole else repr(float(v))
                                                    for v, whole in zip(row, integer))]))
    text = "\n".join(lines) + "\n"
    if len(text.encode()) > CSV_LIMIT:
        raise OutputError(f"a cross-check CSV of {len(rows)} samples would exceed the rules' limit of 1 MB; "
                          "use a shorter switching signal (--sigma)")
    return text


def _opt_text(Ts, K):
    from cosim.results import grid_time_text

    return (f"StartTime, 0.0\nStopTime, {grid_time_text((K - 1) * Ts)}\nStepSize, {Ts!r}\nRelTol, 1e-06\n"
            f"OutputIntervalLength, {Ts!r}\n")


def _readme(component, model, fmi_version, platform, spec, K, total, backend):
    from cosim.results import grid_time_text

    Ts = spec.sampling_time
    what = {"plant": "the discrete-time switching plant with its exosystem (outputs e = r - y, y, r)",
            "regulator": "the switching regulator synthesized by swreg (output u)"}[component]
    inputs = {"plant": "u and sigma", "regulator": "e and sigma"}[component]
    extra = ("\nThe FMU was built with the pythonfmu backend: the importing host must provide Python with "
             "numpy (see `swreg doctor`).\n" if backend == "pythonfmu" else "")
    cut = "" if K == total else (
        f"\n  The closed-loop experiment has {total} samples; the table stops at {K}: driven alone, without its "
        "feedback, the FMU amplifies rounding errors, and beyond that sample an importer's double-precision run "
        f"could differ from the reference by more than {REPRODUCIBLE:g} of the largest output.")
    return f"""# {model}

{model}.fmu is {what} of `{spec.name}`, an FMI {fmi_version}.0 Co-Simulation FMU exported by swreg {__version__}
(binaries for {platform} and the other platforms in its `binaries/` folder; C sources in `sources/`).
{extra}
## Simulation

- Sampling time Ts = {Ts!r} s: every communication step must be a positive multiple of Ts (fixed step
  {Ts!r} s, as in {model}_ref.opt); other steps are refused with a log message.
- {model}_in.csv gives {inputs} at t_k = k Ts, k = 0 .. {K - 1}, held over each step (sample and hold).{cut}
- {model}_ref.csv holds the outputs an importer records when it sets the inputs of t_k before the step from
  t_k and reads the outputs after it (FMI 2.0; FMI 3.0 Step Mode): the row at t_k (k >= 1) is computed with
  the inputs of t_(k-1) still held. At the switching instants of sigma this row uses the previous mode.

## Reference

The reference was computed by swreg's numpy model of the loop (`cosim.reference`), not by the FMU; the
inputs are those of the closed loop of plant and regulator under swreg's experiment. fmpy reproduces it:

    fmpy simulate {model}.fmu --input-file {model}_in.csv --stop-time {grid_time_text((K - 1) * Ts)} \\
        --step-size {Ts!r} --output-interval {Ts!r}
"""


def _layout(dest, fmi_version, platform, model):
    return Path(dest) / "fmus" / f"{fmi_version}.0" / "cs" / platform / TOOL / __version__ / model


def check_destination(dest, spec, fmi_versions=(2, 3), overwrite=False):
    """Check, before any work, that the layout of ``spec``'s FMUs can be written into ``dest``; return it as a Path.

    Refuses a ``dest`` that is a file and, unless ``overwrite``, an earlier layout of the same models and swreg
    version (the precise check of every file follows when they are written).
    """
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise OutputError(f"{dest} exists and is not a folder")
    if not overwrite:
        for v in fmi_versions:
            for model in _model_names(spec).values():
                for old in sorted(dest.glob(f"fmus/{int(v)}.0/cs/*/{TOOL}/{__version__}/{model}/*"))[:1]:
                    raise OutputError(f"{old} exists; not overwriting it (use --force to replace the layout)")
    return dest


def write_cross_check(design, spec, dest, initial=(None, None, None), sigma=None, fmi_versions=(2, 3),
                      backend=DEFAULT_BACKEND, overwrite=False, exported=None):
    """Write the FMI Cross-Check layout of the plant and the regulator into ``dest``.

    Parameters
    ----------
    design, spec
        The regulator design and its switching system.
    dest : path
        The vendor folder (``fmus/...`` is created in it; other files in it are kept).
    initial : (x0, xg0, xr0)
        Initial states (``None``: the spec's), as for :func:`cosim.workflows.export_fmus`.
    sigma
        Switching signal, as for :func:`cosim.workflows.export_fmus`.
    fmi_versions : sequence of {2, 3}
    backend : {"native", "pythonfmu"}
    overwrite : bool
        Replace files of an earlier layout; otherwise any existing target is refused before anything is written.
    exported : dict, optional
        FMI version -> the dict :func:`cosim.workflows.export_fmus` returned for these same arguments; those
        FMUs are copied instead of built again (``swreg export --cross-check`` passes the ones it wrote).

    Returns
    -------
    list of Path
        The model folders written, one per FMI version, platform and FMU.
    """
    from cosim.workflows import _experiment_sigma, export_fmus

    x0, xg0, xr0 = initial
    check_backend(backend)
    fmi_versions = [check_fmi_version(v, backend) for v in fmi_versions]
    dest = check_destination(dest, spec, fmi_versions, overwrite)
    design.check_against(spec)
    sigma = _experiment_sigma(spec, sigma, fallback_to_example=True)
    names = _model_names(spec)
    tables = cross_check_tables(spec, design, sigma, x0, xg0, xr0)
    texts = {comp: (_csv_text(*inp), _csv_text(*ref)) for comp, (inp, ref) in tables.items()}
    written = []
    with tempfile.TemporaryDirectory(prefix="swreg-xc-") as tmp:
        built = {}
        for v in fmi_versions:
            fmus = (exported or {}).get(v) or export_fmus(design, spec, Path(tmp) / f"fmi{v}", x0, xg0, xr0,
                                                          sigma=sigma, backend=backend, fmi_version=v)
            for comp in ("plant", "regulator"):
                for platform in fmu_platforms(fmus[f"{comp}.fmu"]):
                    built[(v, platform, comp)] = fmus[f"{comp}.fmu"]
        files = {}
        for (v, platform, comp), fmu in built.items():
            model = names[comp]
            folder = _layout(dest, v, platform, model)
            written.append(folder)
            files[folder / f"{model}.fmu"] = fmu
            files[folder / f"{model}_in.csv"] = texts[comp][0]
            files[folder / f"{model}_ref.csv"] = texts[comp][1]
            samples = len(tables[comp][1][1])
            files[folder / f"{model}_ref.opt"] = _opt_text(spec.sampling_time, samples)
            files[folder / "ReadMe.md"] = _readme(comp, model, v, platform, spec, samples, len(sigma), backend)
        with staged(list(files), force=overwrite) as stage:
            for target, content in files.items():
                if isinstance(content, Path):
                    shutil.copyfile(content, stage[target])
                else:
                    Path(stage[target]).write_text(content, encoding="utf-8", newline="\n")
    return sorted(written)
