"""The co-simulation master: plant.fmu + regulator.fmu on fmpy's FMI 2.0 API.

At sample ``k`` (``t_k = t0 + k h``) the master sets ``sigma(k)`` on both
FMUs, reads ``e(k)`` (and ``y``, ``r``) from the plant, sets the regulator's
``e``, reads ``u(k)``, sets the plant's ``u`` and steps both FMUs from
``t_k`` by ``h``.  Instances and extracted folders are always freed, also on
error.  :func:`cosimulate` is the documented entry point and doubles as a
test harness for any FMU pair with the same variable names.
"""

import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plant_fmu.exceptions import FMUError, SimulationError
from plant_fmu.spec import parse_sigma

from .results import Results

__all__ = ["cosimulate", "FMUInstance", "indexed_count"]

_LABELS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


def indexed_count(names, prefix):
    """How many of ``prefix[1]``, ``prefix[2]``, ... are among ``names`` (counting stops at the first gap)."""
    names = set(names)
    k = 0
    while f"{prefix}[{k + 1}]" in names:
        k += 1
    return k


@dataclass
class FMUInstance:
    """One instantiated co-simulation FMU with its value references by name and its log."""

    path: Path
    name: str
    md: object = None
    fmu: object = None
    unzipdir: str = None
    vr: dict = field(default_factory=dict)
    log: list = field(default_factory=list)
    _callbacks: object = None
    _instantiated: bool = False
    _initialized: bool = False

    def open(self):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy import calloc, free

        if not self.path.is_file():
            raise FMUError(f"FMU file {self.path} does not exist")
        try:
            self.md = read_model_description(str(self.path))
        except Exception as exc:  # noqa: BLE001 - fmpy raises many kinds for a bad file
            raise FMUError(f"{self.path} is not a readable FMU: {exc}") from None
        if self.md.fmiVersion != "2.0" or self.md.coSimulation is None:
            raise FMUError(f"{self.path} is not an FMI 2.0 co-simulation FMU")
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.causality = {v.name: v.causality for v in self.md.modelVariables}
        self.unzipdir = extract(str(self.path))

        def logger(component, instance_name, status, category, message):
            self.log.append((_LABELS[status] if 0 <= status < len(_LABELS) else str(status),
                             message.decode("utf-8", "replace")))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(cb)
        except Exception:  # noqa: BLE001 - the proxy only formats variadic messages
            pass
        self._callbacks = (cb, logger)  # keep the ctypes callbacks alive
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)
        self._instantiated = True
        return self

    def initialize(self, start_time=0.0, parameters=None):
        """Set up the experiment, set Real ``parameters`` (name -> value) and leave initialization mode."""
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        if parameters:
            names = list(parameters)
            self.fmu.setReal(self.refs(names), [float(parameters[n]) for n in names])
        self.fmu.exitInitializationMode()
        self._initialized = True
        return self

    def refs(self, names):
        missing = [n for n in names if n not in self.vr]
        if missing:
            raise SimulationError(f"{self.path.name} has no variable {', '.join(missing)}")
        return [self.vr[n] for n in names]

    def expect(self, role, names, causality):
        """Raise unless every variable exists with the given causality."""
        for name in names:
            got = self.causality.get(name)
            if got != causality:
                found = "is missing" if got is None else f"has causality {got}"
                raise SimulationError(f"{self.path.name} does not have the {role} interface: {name} {found}; "
                                      f"expected causality {causality}")

    def count(self, prefix):
        return indexed_count(self.vr, prefix)

    def close(self):
        try:
            if self._initialized:
                self.fmu.terminate()
        except Exception:  # noqa: BLE001 - freeing must go on
            pass
        try:
            if self._instantiated:
                self.fmu.freeInstance()
        except Exception:  # noqa: BLE001
            pass
        self._instantiated = self._initialized = False
        if self.unzipdir:
            shutil.rmtree(self.unzipdir, ignore_errors=True)
            self.unzipdir = None

    def messages(self):
        return "; ".join(f"[{s}] {m}" for s, m in self.log if s != "OK")


class _Progress:
    """A plain progress bar on stderr, shown only on a terminal for long runs."""

    def __init__(self, total, enabled):
        self.total = total
        self.enabled = enabled and total >= 5000 and sys.stderr.isatty()
        self.last = -1

    def update(self, k):
        if not self.enabled:
            return
        pct = int(100 * (k + 1) / self.total)
        if pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\rco-simulating [{bar:<25}] {pct:3d}% ({k + 1}/{self.total} samples)")
            if k + 1 == self.total:
                sys.stderr.write("\n")
            sys.stderr.flush()


def _params(inst, prefix, values):
    """``{prefix[1]: v1, ...}`` checked against the FMU's parameter count; empty when ``values`` is None."""
    if values is None:
        return {}
    values = np.asarray(values, dtype=float).ravel()
    count = inst.count(prefix)
    if values.shape[0] != count:
        raise SimulationError(f"{prefix} has {values.shape[0]} entries; {inst.path.name} expects {count}")
    if not np.all(np.isfinite(values)):
        raise SimulationError(f"{prefix} has a non-finite entry")
    return {f"{prefix}[{j + 1}]": v for j, v in enumerate(values)}


def cosimulate(plant_fmu, regulator_fmu, sigma, x0=None, xg0=None, xr0=None, t0=0.0, step=None,
               progress=True):
    """Co-simulate a plant FMU and a regulator FMU under a switching signal.

    Parameters
    ----------
    plant_fmu, regulator_fmu : path
        FMI 2.0 co-simulation FMUs with swreg's interface: the plant has
        inputs ``u[1..m]``, ``sigma`` and outputs ``e``, ``y``, ``r``
        (``[1..p]``); the regulator has inputs ``e[1..p]``, ``sigma`` and
        outputs ``u[1..m]``.
    sigma : sequence of int or dict
        Mode per sample, or ``{"schedule": [[k0, mode], ...], "samples": K}``.
    x0, xg0, xr0 : array_like, optional
        Initial states, set as the FMUs' parameters (the FMUs' defaults otherwise).
    t0 : float
        Start time.
    step : float, optional
        Communication step; defaults to the FMUs' ``Ts``.
    progress : bool
        Show a progress bar on a terminal for long runs.

    Returns
    -------
    Results
        One row per sample ``t_k = t0 + k h``, ``k = 0 .. K-1``.

    Raises
    ------
    SimulationError, FMUError
        With the FMU's own log messages when a call fails.
    """
    if isinstance(sigma, dict):
        sigma = parse_sigma({"schedule": sigma["schedule"]}, samples=sigma.get("samples")) \
            if "schedule" in sigma else parse_sigma(sigma)
    else:
        sigma = parse_sigma(list(np.asarray(sigma).tolist()))
    plant = FMUInstance(Path(plant_fmu), "plant")
    reg = FMUInstance(Path(regulator_fmu), "regulator")
    instances = []
    k = -1
    try:
        for inst in (plant, reg):
            inst.open()
            instances.append(inst)
        p, m = plant.count("e"), plant.count("u")
        if p == 0 or m == 0:
            raise SimulationError(f"{plant.path.name} does not have the plant interface (u[..] inputs, e[..] outputs)")
        plant.expect("plant", [f"{n}[{j + 1}]" for n in ("e", "y", "r") for j in range(p)], "output")
        plant.expect("plant", [f"u[{j + 1}]" for j in range(m)] + ["sigma"], "input")
        reg.expect("regulator", [f"u[{j + 1}]" for j in range(m)], "output")
        reg.expect("regulator", [f"e[{j + 1}]" for j in range(p)] + ["sigma"], "input")
        if reg.count("e") != p or reg.count("u") != m:
            raise SimulationError(f"interface mismatch: the plant has {p} errors and {m} inputs, the regulator "
                                  f"takes {reg.count('e')} errors and gives {reg.count('u')} inputs")
        plant.initialize(t0, {**_params(plant, "x0", x0), **_params(plant, "xg0", xg0)})
        reg.initialize(t0, _params(reg, "xr0", xr0))
        ts = [inst.fmu.getReal(inst.refs(["Ts"]))[0] if "Ts" in inst.vr else None for inst in instances]
        if ts[0] is not None and ts[1] is not None and abs(ts[0] - ts[1]) > 1e-12 * max(1.0, ts[0]):
            raise SimulationError(f"sampling times differ: plant Ts = {ts[0]!r} s, regulator Ts = {ts[1]!r} s")
        h = step if step is not None else (ts[0] if ts[0] is not None else plant.md.defaultExperiment.stepSize)
        h = float(h)

        p_sigma, r_sigma = plant.refs(["sigma"]), reg.refs(["sigma"])
        p_out = plant.refs([f"{n}[{j + 1}]" for n in ("e", "y", "r") for j in range(p)])
        p_u = plant.refs([f"u[{j + 1}]" for j in range(m)])
        r_e = reg.refs([f"e[{j + 1}]" for j in range(p)])
        r_u = reg.refs([f"u[{j + 1}]" for j in range(m)])
        K = sigma.shape[0]
        time = np.empty(K)
        out = np.empty((K, 3 * p))
        u_out = np.empty((K, m))
        bar = _Progress(K, progress)
        pf, rf = plant.fmu, reg.fmu
        for k in range(K):
            t = t0 + k * h
            s = [int(sigma[k])]
            pf.setInteger(p_sigma, s)
            rf.setInteger(r_sigma, s)
            vals = pf.getReal(p_out)
            rf.setReal(r_e, vals[:p])
            u = rf.getReal(r_u)
            pf.setReal(p_u, u)
            time[k] = t
            out[k] = vals
            u_out[k] = u
            pf.doStep(t, h)
            rf.doStep(t, h)
            bar.update(k)
        return Results(time=time, sigma=sigma.copy(), e=out[:, :p], y=out[:, p:2 * p], r=out[:, 2 * p:],
                       u=u_out)
    except (SimulationError, FMUError):
        raise
    except Exception as exc:  # noqa: BLE001 - fmpy signals failures with plain exceptions
        logs = "; ".join(f"{inst.name}: {inst.messages()}" for inst in (plant, reg) if inst.messages())
        where = f" at sample {k}" if k >= 0 else ""
        raise SimulationError(f"co-simulation failed{where}: {exc}" + (f" ({logs})" if logs else "")) from None
    finally:
        for inst in (reg, plant):
            inst.close()
