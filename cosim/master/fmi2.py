"""The co-simulation master: plant.fmu + regulator.fmu, FMI 2.0 or FMI 3.0, on fmpy.

:func:`cosimulate` is the documented entry point and doubles as a test
harness for any FMU pair with the same variable names.  It dispatches on the
FMUs' ``fmiVersion`` and runs one of two couplings:

``coupling="exact"`` (default): the paper's loop
    At sample ``k`` (``t_k = t0 + k h``) ``sigma(k)`` goes to both FMUs,
    ``e(k)`` from the plant to the regulator, ``u(k)`` back to the plant, then
    both step from ``t_k`` by ``h``: the feedthrough ``sigma(k), e(k) -> u(k)``
    is resolved at the sample.

    - FMI 3.0: in Event Mode, where the standard allows setting inputs and
      reading outputs in any order (:mod:`cosim.master.fmi3`).
    - FMI 2.0: in the slaveInitialized state, by ``fmi2SetInteger(sigma)``,
      ``fmi2GetReal(e)``, ``fmi2SetReal(e)``, ``fmi2GetReal(u)``,
      ``fmi2SetReal(u)``, ``fmi2DoStep``.  **FMI 2.0 does not allow it**: no
      ``fmi2GetXXX`` may follow an ``fmi2SetXXX`` without an ``fmi2DoStep`` in
      between (FMI 2.0.5, 4.2.4).  swreg's FMUs answer such a read with the
      outputs of the inputs just set (they compute outputs on read), so the
      loop is exact with them; with other FMUs the master warns
      (:class:`ExactCouplingWarning`) and the result depends on the FMU.

``coupling="jacobi"``: the conforming order of libcosim
    Initial values are exchanged in Initialization Mode (where get and set may
    be interleaved); then each sample reads all outputs after the previous
    step, sets all inputs and steps both FMUs.  FMI 3.0 FMUs are instantiated
    with ``eventModeUsed = fmi3False`` and stay in Step Mode.  A feedthrough
    reaches the other FMU one sample late: at a switching instant ``k`` the
    plant gets ``u(k)`` computed with ``sigma(k-1)``.  Its numpy model is
    :func:`cosim.reference.couplings.jacobi_transfer_model`.

Instances and extracted folders are always freed, also on error.
"""

import shutil
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plant_fmu.errors import FMUError, SimulationError, debug_enabled
from plant_fmu.fmi.interface import PLANT_ROLE, REGULATOR_ROLE, SWITCHING_ROLE, groups_of
from plant_fmu.signals import as_sigma

from cosim.results import Results

__all__ = ["cosimulate", "FMUInstance", "indexed_count", "COUPLINGS", "ExactCouplingWarning", "is_swreg_fmu",
           "switching_table"]

_LABELS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]

#: the couplings of :func:`cosimulate`
COUPLINGS = ("exact", "jacobi")


class ExactCouplingWarning(UserWarning):
    """``coupling="exact"`` on FMI 2.0 FMUs that swreg did not write.

    The exact FMI 2.0 loop reads outputs after setting inputs without a step in
    between, which FMI 2.0 does not allow; swreg's FMUs answer it, other FMUs
    may return stale values or refuse.
    """


def is_swreg_fmu(md):
    """True when swreg wrote the FMU described by ``md`` (fmpy's ModelDescription).

    The native backend writes ``generationTool="swreg <version>"``; the
    pythonfmu backend writes ``generationTool="PythonFMU ..."`` with
    ``author="swreg"``.
    """
    tool = (md.generationTool or "").strip()
    return tool.startswith("swreg ") or tool == "swreg" or (tool.startswith("PythonFMU") and
                                                            (md.author or "").strip() == "swreg")


def indexed_count(names, prefix):
    """How many of ``prefix[1]``, ``prefix[2]``, ... are among ``names`` (counting stops at the first gap)."""
    return len(groups_of(names).get(prefix, []))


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
    call_logger: object = None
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
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name,
                             fmiCallLogger=self.call_logger)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)
        self._instantiated = True
        return self

    def enter_initialization(self, start_time=0.0, parameters=None):
        """Set up the experiment, enter initialization mode and set Real ``parameters`` (name -> value)."""
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        self._initialized = True
        if parameters:
            names = list(parameters)
            self.fmu.setReal(self.refs(names), [float(parameters[n]) for n in names])
        return self

    def initialize(self, start_time=0.0, parameters=None):
        """Set up the experiment, set Real ``parameters`` (name -> value) and leave initialization mode."""
        self.enter_initialization(start_time, parameters)
        self.fmu.exitInitializationMode()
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

    @property
    def groups(self):
        """The FMU's variable groups (``{"e": ["e[1]", "e[2]"], ...}``), from its modelDescription."""
        return groups_of(self.vr)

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


def _check_role(inst, role):
    """Raise unless the FMU has every group of ``role`` with the right causality; returns the group sizes."""
    groups = inst.groups
    for kind, names in (("input", role.inputs), ("output", role.outputs)):
        for g in names:
            if g not in groups or not groups[g]:
                raise SimulationError(f"{inst.path.name} does not have the {role.name} interface "
                                      f"({', '.join(role.inputs)} inputs, {', '.join(role.outputs)} outputs): "
                                      f"no variable {g if g == 'sigma' else g + '[1]'}")
            inst.expect(role.name, groups[g], kind)
    return {g: len(groups[g]) for g in role.inputs + role.outputs}


class _CallFailed(SimulationError):
    """An FMI call of the loop returned fmi2Discard or worse (reported with the FMUs' log by the master)."""


class _Loop:
    """The closed loop's FMI calls, prepared once.

    The eight FMI calls of a sample go straight to the functions of the library
    that fmpy loaded, through ctypes prototypes that take addresses: value
    references and buffers are laid out once, and ``fmi2GetReal`` writes
    straight into the result rows, so a sample allocates nothing.  When an FMI
    call logger is set on an fmpy instance (``fmiCallLogger``), the loop goes
    through fmpy's logging wrappers instead.
    """

    def __init__(self, plant, reg, p, m):
        from fmpy.fmi2 import fmi2Integer, fmi2ValueReference

        self._keep = []

        def vrs(inst, names):
            refs = (fmi2ValueReference * len(names))(*inst.refs(names))
            self._keep.append(refs)
            return refs

        self.p, self.m = p, m
        self.pf, self.rf = plant.fmu, reg.fmu
        self.p_sigma, self.r_sigma = vrs(plant, ["sigma"]), vrs(reg, ["sigma"])
        self.p_out = vrs(plant, plant.groups["e"] + plant.groups["y"] + plant.groups["r"])
        self.p_u, self.r_u = vrs(plant, plant.groups["u"]), vrs(reg, reg.groups["u"])
        self.r_e = vrs(reg, reg.groups["e"])
        self.sigma = (fmi2Integer * 1)()
        self.k = -1

    @staticmethod
    def _raw(fmu):
        """``(setInteger, getReal, setReal, doStep)`` taking plain addresses, from fmpy's loaded library."""
        from ctypes import CFUNCTYPE, c_double, c_int, c_size_t, c_void_p, cast

        data = CFUNCTYPE(c_int, c_void_p, c_void_p, c_size_t, c_void_p)
        step = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_int)
        lib = fmu.dll
        return tuple(proto(cast(getattr(lib, name), c_void_p).value) for proto, name in (
            (data, "fmi2SetInteger"), (data, "fmi2GetReal"), (data, "fmi2SetReal"), (step, "fmi2DoStep")))

    def _prepare(self, out, u_out):
        """Components, raw functions, buffer addresses and result-row layout shared by both loops."""
        from ctypes import addressof as a

        assert out.flags.c_contiguous and u_out.flags.c_contiguous and out.dtype == u_out.dtype == np.float64
        pc, rc = self.pf.component, self.rf.component
        pc = pc if isinstance(pc, int) else pc.value if hasattr(pc, "value") else pc
        rc = rc if isinstance(rc, int) else rc.value if hasattr(rc, "value") else rc
        return (pc, rc, *self._raw(self.pf), *self._raw(self.rf), a(self.p_sigma), a(self.r_sigma), a(self.p_out),
                a(self.p_u), a(self.r_u), a(self.r_e), a(self.sigma), self.sigma, self.p, self.m, 3 * self.p,
                out.ctypes.data, u_out.ctypes.data, out.strides[0], u_out.strides[0])

    def run(self, sigma, t0, h, out, u_out, bar):
        if getattr(self.pf, "fmiCallLogger", None) is not None or getattr(self.rf, "fmiCallLogger", None) is not None:
            return self._run_logged(sigma, t0, h, out, u_out, bar)
        (pc, rc, p_set_int, p_get, p_set, p_step, r_set_int, r_get, r_set, r_step, p_sigma, r_sigma, p_out, p_u, r_u,
         r_e, sig, sig_buf, p, m, n3, out_row, u_row, out_stride, u_stride) = self._prepare(out, u_out)
        for k in range(sigma.shape[0]):
            self.k = k
            t = t0 + k * h
            o, u = out_row + k * out_stride, u_row + k * u_stride
            sig_buf[0] = int(sigma[k])
            if p_set_int(pc, p_sigma, 1, sig) > 1 or r_set_int(rc, r_sigma, 1, sig) > 1:
                self._fail("fmi2SetInteger(sigma)")
            if p_get(pc, p_out, n3, o) > 1:
                self._fail("plant fmi2GetReal(e, y, r)")
            if r_set(rc, r_e, p, o) > 1:  # e(k): the first p values of the plant's outputs
                self._fail("regulator fmi2SetReal(e)")
            if r_get(rc, r_u, m, u) > 1:
                self._fail("regulator fmi2GetReal(u)")
            if p_set(pc, p_u, m, u) > 1:
                self._fail("plant fmi2SetReal(u)")
            if p_step(pc, t, h, 1) > 1:
                self._fail("plant fmi2DoStep")
            if r_step(rc, t, h, 1) > 1:
                self._fail("regulator fmi2DoStep")
            bar.update(k)

    def run_jacobi(self, sigma, t0, h, out, u_out, bar):
        """The conforming FMI 2.0 order: read all outputs (after the previous step), set all inputs, step both."""
        (pc, rc, p_set_int, p_get, p_set, p_step, r_set_int, r_get, r_set, r_step, p_sigma, r_sigma, p_out, p_u, r_u,
         r_e, sig, sig_buf, p, m, n3, out_row, u_row, out_stride, u_stride) = self._prepare(out, u_out)
        for k in range(sigma.shape[0]):
            self.k = k
            t = t0 + k * h
            o, u = out_row + k * out_stride, u_row + k * u_stride
            if p_get(pc, p_out, n3, o) > 1:
                self._fail("plant fmi2GetReal(e, y, r)")
            if r_get(rc, r_u, m, u) > 1:
                self._fail("regulator fmi2GetReal(u)")
            sig_buf[0] = int(sigma[k])
            if p_set_int(pc, p_sigma, 1, sig) > 1 or r_set_int(rc, r_sigma, 1, sig) > 1:
                self._fail("fmi2SetInteger(sigma)")
            if r_set(rc, r_e, p, o) > 1:
                self._fail("regulator fmi2SetReal(e)")
            if p_set(pc, p_u, m, u) > 1:
                self._fail("plant fmi2SetReal(u)")
            if p_step(pc, t, h, 1) > 1:
                self._fail("plant fmi2DoStep")
            if r_step(rc, t, h, 1) > 1:
                self._fail("regulator fmi2DoStep")
            bar.update(k)

    def _run_logged(self, sigma, t0, h, out, u_out, bar):
        """The same loop through fmpy's wrappers, which log every call to ``fmiCallLogger``."""
        pf, rf = self.pf, self.rf
        p_out = [int(v) for v in self.p_out]
        p_u, r_u, r_e = [int(v) for v in self.p_u], [int(v) for v in self.r_u], [int(v) for v in self.r_e]
        p = self.p
        for k in range(sigma.shape[0]):
            self.k = k
            t = t0 + k * h
            s = [int(sigma[k])]
            pf.setInteger([int(self.p_sigma[0])], s)
            rf.setInteger([int(self.r_sigma[0])], s)
            vals = pf.getReal(p_out)
            rf.setReal(r_e, vals[:p])
            u = rf.getReal(r_u)
            pf.setReal(p_u, u)
            out[k] = vals
            u_out[k] = u
            pf.doStep(t, h)
            rf.doStep(t, h)
            bar.update(k)

    @staticmethod
    def _fail(call):
        raise _CallFailed(f"{call} failed")


def _fmi_version(path):
    """``"2.0"`` or ``"3.0"`` (anything else is refused by the instance classes), from the modelDescription."""
    from fmpy import read_model_description

    path = Path(path)
    if not path.is_file():
        raise FMUError(f"FMU file {path} does not exist")
    try:
        md = read_model_description(str(path))
    except Exception as exc:  # noqa: BLE001 - fmpy raises many kinds for a bad file
        raise FMUError(f"{path} is not a readable FMU: {exc}") from None
    return md.fmiVersion, md


def _sampling_time(inst, version):
    if "Ts" not in inst.vr:
        return None
    get = inst.fmu.getFloat64 if version == "3.0" else inst.fmu.getReal
    return get(inst.refs(["Ts"]))[0]


def cosimulate(plant_fmu, regulator_fmu, sigma, x0=None, xg0=None, xr0=None, t0=0.0, step=None,
               progress=True, coupling="exact", fmi_call_logger=None):
    """Co-simulate a plant FMU and a regulator FMU under a switching signal.

    Parameters
    ----------
    plant_fmu, regulator_fmu : path
        FMI 2.0 or FMI 3.0 co-simulation FMUs (both of the same version) with
        swreg's interface (:data:`plant_fmu.fmi.PLANT_ROLE`,
        :data:`plant_fmu.fmi.REGULATOR_ROLE`): the plant has inputs
        ``u[1..m]``, ``sigma`` and outputs ``e``, ``y``, ``r`` (``[1..p]``);
        the regulator has inputs ``e[1..p]``, ``sigma`` and outputs
        ``u[1..m]``.  Either backend, or FMUs of your own.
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
    coupling : {"exact", "jacobi"}
        ``"exact"``: the paper's loop (FMI 3.0: in Event Mode; FMI 2.0: relies
        on the FMUs answering reads after writes, warns with
        :class:`ExactCouplingWarning` when they are not swreg's).
        ``"jacobi"``: the conforming order of libcosim (see the module docstring).
    fmi_call_logger : callable, optional
        FMI 2.0 with ``coupling="exact"``: called with a line for every FMI
        call (fmpy's ``fmiCallLogger``); the loop then runs through fmpy's
        logging wrappers (slower, same results to the bit).

    Returns
    -------
    Results
        One row per sample ``t_k = t0 + k h``, ``k = 0 .. K-1``: the outputs
        the master read at ``t_k`` (for ``"jacobi"``: after the step to
        ``t_k``, before the inputs of sample ``k`` were set).

    Raises
    ------
    SimulationError, FMUError
        With the FMU's own log messages when a call fails.

    Notes
    -----
    The value references and buffers are prepared once; a sample costs eight
    FMI calls on FMI 2.0 and fourteen on FMI 3.0 in Event Mode (enter Event
    Mode, set sigma, exchange, update discrete states, enter Step Mode and
    step on each FMU), and no allocation.
    """
    if coupling not in COUPLINGS:
        raise SimulationError(f"unknown coupling {coupling!r}; expected one of {', '.join(COUPLINGS)}")
    sigma = as_sigma(sigma)
    (pv, pmd), (rv, rmd) = _fmi_version(plant_fmu), _fmi_version(regulator_fmu)
    if pv != rv:
        raise SimulationError(f"the plant is an FMI {pv} FMU and the regulator an FMI {rv} FMU; the master couples "
                              "two FMUs of the same FMI version")
    if pv == "2.0" and coupling == "exact":
        foreign = [Path(f).name for f, md in ((plant_fmu, pmd), (regulator_fmu, rmd)) if not is_swreg_fmu(md)]
        if foreign:
            warnings.warn(f"coupling='exact' reads outputs after setting inputs without an fmi2DoStep in between, "
                          f"which FMI 2.0 does not allow (FMI 2.0.5, 4.2.4); swreg's FMUs answer it, but "
                          f"{' and '.join(foreign)} {'is' if len(foreign) == 1 else 'are'} not swreg's: the result "
                          f"depends on how {'it answers' if len(foreign) == 1 else 'they answer'} "
                          "(use coupling='jacobi' or FMI 3.0 FMUs)", ExactCouplingWarning, stacklevel=2)
    if fmi_call_logger is not None and (pv != "2.0" or coupling != "exact"):
        raise SimulationError("fmi_call_logger is supported for FMI 2.0 FMUs with coupling='exact'")
    if pv == "3.0":
        from cosim.master.fmi3 import FMU3Instance, Loop3, initial_exchange

        plant, reg = FMU3Instance(Path(plant_fmu), "plant"), FMU3Instance(Path(regulator_fmu), "regulator")
        opened = [(plant, pmd), (reg, rmd)]
    else:
        from cosim.master.fmi3 import initial_exchange

        plant = FMUInstance(Path(plant_fmu), "plant", call_logger=fmi_call_logger)
        reg = FMUInstance(Path(regulator_fmu), "regulator", call_logger=fmi_call_logger)
        opened = [(plant, None), (reg, None)]
    loop = None
    try:
        for inst, md in opened:
            if pv == "3.0":
                inst.open(event_mode=(coupling == "exact"), md=md)
            else:
                inst.open()
        sizes = _check_role(plant, PLANT_ROLE)
        p, m = sizes["e"], sizes["u"]
        rsizes = _check_role(reg, REGULATOR_ROLE)
        if rsizes["e"] != p or rsizes["u"] != m:
            raise SimulationError(f"interface mismatch: the plant has {p} errors and {m} inputs, the regulator "
                                  f"takes {rsizes['e']} errors and gives {rsizes['u']} inputs")
        plant.enter_initialization(t0, {**_params(plant, "x0", x0), **_params(plant, "xg0", xg0)})
        reg.enter_initialization(t0, _params(reg, "xr0", xr0))
        if coupling == "jacobi" and sigma.shape[0]:
            initial_exchange(plant, reg, sigma[0])
        ts = [_sampling_time(inst, pv) for inst in (plant, reg)]
        plant.fmu.exitInitializationMode()
        reg.fmu.exitInitializationMode()
        if ts[0] is not None and ts[1] is not None and abs(ts[0] - ts[1]) > 1e-12 * max(1.0, ts[0]):
            raise SimulationError(f"sampling times differ: plant Ts = {ts[0]!r} s, regulator Ts = {ts[1]!r} s")
        h = step if step is not None else (ts[0] if ts[0] is not None else plant.md.defaultExperiment.stepSize)
        h = float(h)
        K = sigma.shape[0]
        out = np.empty((K, 3 * p))
        u_out = np.empty((K, m))
        bar = _Progress(K, progress)
        if pv == "3.0":
            loop = Loop3(plant, reg, p, m)
            (loop.run_event_mode if coupling == "exact" else loop.run_jacobi)(sigma, float(t0), h, out, u_out, bar)
        else:
            loop = _Loop(plant, reg, p, m)
            (loop.run if coupling == "exact" else loop.run_jacobi)(sigma, float(t0), h, out, u_out, bar)
        time = t0 + h * np.arange(K)
        return Results(time=time, sigma=sigma.copy(), e=out[:, :p], y=out[:, p:2 * p], r=out[:, 2 * p:],
                       u=u_out)
    except (SimulationError, FMUError) as exc:
        if not isinstance(exc, _CallFailed):
            raise
        logs = "; ".join(f"{inst.name}: {inst.messages()}" for inst in (plant, reg) if inst.messages())
        raise SimulationError(f"co-simulation failed at sample {loop.k}: {exc}" + (f" ({logs})" if logs else "")) \
            from None
    except Exception as exc:  # noqa: BLE001 - fmpy signals failures with plain exceptions
        logs = "; ".join(f"{inst.name}: {inst.messages()}" for inst in (plant, reg) if inst.messages())
        k = getattr(loop, "k", -1)
        where = f" at sample {k}" if k >= 0 else ""
        raise SimulationError(f"co-simulation failed{where}: {exc}" + (f" ({logs})" if logs else "")) \
            from (exc if debug_enabled() else None)
    finally:
        for inst in (reg, plant):
            inst.close()


def switching_table(switching_fmu):
    """The per-sample modes of a switching FMU (swreg's interface: Integer output ``sigma``, ``samples``).

    The FMU is run for ``samples`` samples and ``sigma`` read at each, so this
    works for either backend (and for any FMU with that interface).

    Raises
    ------
    FMUError, SimulationError
    """
    version, md = _fmi_version(switching_fmu)
    if version == "3.0":
        from cosim.master.fmi3 import FMU3Instance

        inst = FMU3Instance(Path(switching_fmu), "switching")
    else:
        inst = FMUInstance(Path(switching_fmu), "switching")
    try:
        if version == "3.0":
            inst.open(event_mode=False, md=md)
        else:
            inst.open()
        _check_role(inst, SWITCHING_ROLE)
        if "samples" not in inst.vr:
            raise FMUError(f"{inst.path.name} is not a switching FMU of swreg (no 'samples')")
        inst.initialize()
        f = inst.fmu
        get_int = f.getInt32 if version == "3.0" else f.getInteger
        samples = int(get_int(inst.refs(["samples"]))[0])
        ts = float(_sampling_time(inst, version))
        ref = inst.refs(["sigma"])
        table = np.empty(samples, dtype=int)
        for k in range(samples):
            table[k] = get_int(ref)[0]
            f.doStep(k * ts, ts)
        return table
    except (FMUError, SimulationError):
        raise
    except Exception as exc:  # noqa: BLE001 - fmpy signals failures with plain exceptions
        raise FMUError(f"cannot read the switching table of {switching_fmu}: {exc}") from None
    finally:
        inst.close()
