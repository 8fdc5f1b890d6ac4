"""The closed loop's FMI calls, prepared once: one loop per (FMI version, coupling), chosen from :data:`LOOPS`.

The FMI calls of a sample go straight to the functions of the library that
fmpy loaded, through ctypes prototypes that take addresses: value references
and buffers are laid out once, and the outputs are read straight into the
result rows, so a sample allocates nothing.

========  ==========  =====================================================================================
version   coupling    a sample
========  ==========  =====================================================================================
2.0       exact       set sigma, get e (y, r), set e, get u, set u, step both (outside FMI 2.0, 4.2.4)
2.0       jacobi      get all outputs, set sigma, e and u, step both
3.0       exact       Event Mode: enter, set sigma, exchange, update discrete states, enter Step Mode, step
3.0       jacobi      Step Mode only (``eventModeUsed = false``): as FMI 2.0 jacobi
========  ==========  =====================================================================================

The Jacobi loops start from :func:`initial_exchange` in Initialization Mode.
"""

import sys
from ctypes import CFUNCTYPE, addressof, c_bool, c_double, c_int, c_int32, c_size_t, c_uint, c_void_p, cast
from dataclasses import dataclass

import numpy as np

from plant_fmu.errors import SimulationError

from cosim.progress import bar_text, draw_line

from .instance import FMI2Instance, FMI3Instance

__all__ = ["LOOPS", "Coupling", "initial_exchange", "Progress", "MAX_EVENT_ITERATIONS"]

#: event iterations allowed per sample before the master gives up (swreg's FMUs need one)
MAX_EVENT_ITERATIONS = 50


class _CallFailed(SimulationError):
    """An FMI call of the loop returned Discard or worse (reported with the FMUs' log by the master)."""


def _fail(call):
    raise _CallFailed(f"{call} failed")


class Progress:
    """The co-simulation's progress bar on stderr (:func:`cosim.progress.bar_text`), only on a terminal and for
    long runs."""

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
            draw_line(sys.stderr, bar_text("co-simulating", k + 1, self.total, "samples"))
            if k + 1 == self.total:
                sys.stderr.write("\n")


def _component(fmu):
    """The instance pointer of an fmpy FMU as a plain address."""
    c = fmu.component
    return c if isinstance(c, int) else c.value if hasattr(c, "value") else c


def _function(fmu, proto, name):
    """The FMI function ``name`` of fmpy's loaded library as a ctypes prototype taking plain addresses."""
    return proto(cast(getattr(fmu.dll, name), c_void_p).value)


class _Loop:
    """Value references and buffers of the closed loop, laid out once (both FMI versions: ``unsigned int`` VRs,
    32-bit ``sigma``); ``k`` is the sample being run (for the master's error message)."""

    def __init__(self, plant, reg, p, m):
        self._keep = []

        def vrs(inst, names):
            refs = (c_uint * len(names))(*inst.refs(names))
            self._keep.append(refs)
            return refs

        self.plant, self.reg = plant, reg
        self.p, self.m = p, m
        self.p_sigma, self.r_sigma = vrs(plant, ["sigma"]), vrs(reg, ["sigma"])
        self.p_out = vrs(plant, plant.groups["e"] + plant.groups["y"] + plant.groups["r"])
        self.p_u, self.r_u = vrs(plant, plant.groups["u"]), vrs(reg, reg.groups["u"])
        self.r_e = vrs(reg, reg.groups["e"])
        self.sigma = (c_int32 * 1)()
        self.k = -1


_DATA2 = CFUNCTYPE(c_int, c_void_p, c_void_p, c_size_t, c_void_p)
_STEP2 = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_int)


class _Loop2(_Loop):
    """The FMI 2.0 loops (eight calls a sample).  With an FMI call logger on the fmpy instances
    (``fmiCallLogger``), the exact loop goes through fmpy's logging wrappers instead."""

    def _prepare(self, out, u_out):
        """Components, raw functions, buffer addresses and result-row layout shared by both loops."""
        a = addressof
        assert out.flags.c_contiguous and u_out.flags.c_contiguous and out.dtype == u_out.dtype == np.float64
        raw = []
        for fmu in (self.plant.fmu, self.reg.fmu):
            raw += [_component(fmu)]
        for fmu in (self.plant.fmu, self.reg.fmu):
            raw += [_function(fmu, proto, name) for proto, name in (
                (_DATA2, "fmi2SetInteger"), (_DATA2, "fmi2GetReal"), (_DATA2, "fmi2SetReal"), (_STEP2, "fmi2DoStep"))]
        return (*raw, a(self.p_sigma), a(self.r_sigma), a(self.p_out), a(self.p_u), a(self.r_u), a(self.r_e),
                a(self.sigma), self.sigma, self.p, self.m, 3 * self.p, out.ctypes.data, u_out.ctypes.data,
                out.strides[0], u_out.strides[0])

    def exact(self, sigma, t0, h, out, u_out, bar):
        """The paper's order: set sigma, get e (y, r), set e, get u, set u, step both."""
        if self.plant.call_logger is not None or self.reg.call_logger is not None:
            return self._exact_logged(sigma, t0, h, out, u_out, bar)
        (pc, rc, p_set_int, p_get, p_set, p_step, r_set_int, r_get, r_set, r_step, p_sigma, r_sigma, p_out, p_u, r_u,
         r_e, sig, sig_buf, p, m, n3, out_row, u_row, out_stride, u_stride) = self._prepare(out, u_out)
        for k in range(sigma.shape[0]):
            self.k = k
            t = t0 + k * h
            o, u = out_row + k * out_stride, u_row + k * u_stride
            sig_buf[0] = int(sigma[k])
            if p_set_int(pc, p_sigma, 1, sig) > 1 or r_set_int(rc, r_sigma, 1, sig) > 1:
                _fail("fmi2SetInteger(sigma)")
            if p_get(pc, p_out, n3, o) > 1:
                _fail("plant fmi2GetReal(e, y, r)")
            if r_set(rc, r_e, p, o) > 1:  # e(k): the first p values of the plant's outputs
                _fail("regulator fmi2SetReal(e)")
            if r_get(rc, r_u, m, u) > 1:
                _fail("regulator fmi2GetReal(u)")
            if p_set(pc, p_u, m, u) > 1:
                _fail("plant fmi2SetReal(u)")
            if p_step(pc, t, h, 1) > 1:
                _fail("plant fmi2DoStep")
            if r_step(rc, t, h, 1) > 1:
                _fail("regulator fmi2DoStep")
            bar.update(k)

    def jacobi(self, sigma, t0, h, out, u_out, bar):
        """The conforming FMI 2.0 order: read all outputs (after the previous step), set all inputs, step both."""
        (pc, rc, p_set_int, p_get, p_set, p_step, r_set_int, r_get, r_set, r_step, p_sigma, r_sigma, p_out, p_u, r_u,
         r_e, sig, sig_buf, p, m, n3, out_row, u_row, out_stride, u_stride) = self._prepare(out, u_out)
        for k in range(sigma.shape[0]):
            self.k = k
            t = t0 + k * h
            o, u = out_row + k * out_stride, u_row + k * u_stride
            if p_get(pc, p_out, n3, o) > 1:
                _fail("plant fmi2GetReal(e, y, r)")
            if r_get(rc, r_u, m, u) > 1:
                _fail("regulator fmi2GetReal(u)")
            sig_buf[0] = int(sigma[k])
            if p_set_int(pc, p_sigma, 1, sig) > 1 or r_set_int(rc, r_sigma, 1, sig) > 1:
                _fail("fmi2SetInteger(sigma)")
            if r_set(rc, r_e, p, o) > 1:
                _fail("regulator fmi2SetReal(e)")
            if p_set(pc, p_u, m, u) > 1:
                _fail("plant fmi2SetReal(u)")
            if p_step(pc, t, h, 1) > 1:
                _fail("plant fmi2DoStep")
            if r_step(rc, t, h, 1) > 1:
                _fail("regulator fmi2DoStep")
            bar.update(k)

    def _exact_logged(self, sigma, t0, h, out, u_out, bar):
        """The exact loop through fmpy's wrappers, which log every call to ``fmiCallLogger``."""
        pf, rf = self.plant.fmu, self.reg.fmu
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


_DATA3 = CFUNCTYPE(c_int, c_void_p, c_void_p, c_size_t, c_void_p, c_size_t)
_PLAIN3 = CFUNCTYPE(c_int, c_void_p)
_UPDATE3 = CFUNCTYPE(c_int, c_void_p, c_void_p, c_void_p, c_void_p, c_void_p, c_void_p, c_void_p)
_STEP3 = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_bool, c_void_p, c_void_p, c_void_p, c_void_p)


class _Raw3:
    """The FMI 3.0 functions of one instance as prototypes taking plain addresses, and their output flags."""

    def __init__(self, inst, who):
        fmu = inst.fmu
        self.who = who
        self.c = _component(fmu)
        self.set_int = _function(fmu, _DATA3, "fmi3SetInt32")
        self.get = _function(fmu, _DATA3, "fmi3GetFloat64")
        self.set = _function(fmu, _DATA3, "fmi3SetFloat64")
        self.enter_event = _function(fmu, _PLAIN3, "fmi3EnterEventMode")
        self.enter_step = _function(fmu, _PLAIN3, "fmi3EnterStepMode")
        self.update = _function(fmu, _UPDATE3, "fmi3UpdateDiscreteStates")
        self.step = _function(fmu, _STEP3, "fmi3DoStep")
        # output flags of fmi3UpdateDiscreteStates (discreteStatesNeedUpdate, terminateSimulation, ...,
        # nextEventTimeDefined) and of fmi3DoStep (eventHandlingNeeded, terminateSimulation, earlyReturn)
        self.flags = (c_bool * 6)()
        self.next_time = c_double()
        self.last_time = c_double()
        base = addressof(self.flags)
        self.f = [base + j for j in range(6)]
        self.next_addr, self.last_addr = addressof(self.next_time), addressof(self.last_time)


class _Loop3(_Loop):
    """The FMI 3.0 loops.  Every FMI call goes through a local name (no attribute lookups in the loop); the
    rarely taken branches (another event iteration, a time event, a flag raised by fmi3DoStep) leave it."""

    def _exchange(self, P, R, o, u):
        """The paper's exchange at one instant: e from the plant to the regulator, u back (sigma set before)."""
        p, m = self.p, self.m
        if P.get(P.c, addressof(self.p_out), 3 * p, o, 3 * p) > 1:
            _fail("plant fmi3GetFloat64(e, y, r)")
        if R.set(R.c, addressof(self.r_e), p, o, p) > 1:
            _fail("regulator fmi3SetFloat64(e)")
        if R.get(R.c, addressof(self.r_u), m, u, m) > 1:
            _fail("regulator fmi3GetFloat64(u)")
        if P.set(P.c, addressof(self.p_u), m, u, m) > 1:
            _fail("plant fmi3SetFloat64(u)")

    def _prepare(self, out, u_out):
        """What both loops bind to local names: the raw functions, flags and addresses of the two instances
        (calls both loops make), sigma, the value references and the result rows."""
        P, R = _Raw3(self.plant, "plant"), _Raw3(self.reg, "regulator")
        return (P, R, P.c, R.c, P.set_int, R.set_int, P.get, R.get, P.set, R.set, P.step, R.step, P.flags, R.flags,
                P.f, R.f, P.last_addr, R.last_addr, addressof(self.sigma), self.sigma, addressof(self.p_sigma),
                addressof(self.r_sigma), *(addressof(a) for a in (self.p_out, self.p_u, self.r_u, self.r_e)),
                self.p, self.m, 3 * self.p, out.ctypes.data, u_out.ctypes.data, out.strides[0], u_out.strides[0])

    def exact(self, sigma, t0, h, out, u_out, bar):
        """The exact loop in Event Mode (both FMUs instantiated with eventModeUsed, and initialized)."""
        (P, R, pc, rc, p_set_int, r_set_int, p_get, r_get, p_set, r_set, p_step, r_step, pf, rf, pa, ra, p_last,
         r_last, sig, sig_buf, p_sigma, r_sigma, p_out, p_u, r_u, r_e, p, m, n3, out_row, u_row, out_stride,
         u_stride) = self._prepare(out, u_out)
        p_enter_event, r_enter_event, p_enter_step, r_enter_step = P.enter_event, R.enter_event, P.enter_step, \
            R.enter_step
        p_update, r_update, p_next, r_next = P.update, R.update, P.next_addr, R.next_addr
        after_step = self._after_step
        for k in range(sigma.shape[0]):
            self.k = k
            t = t0 + k * h
            o, u = out_row + k * out_stride, u_row + k * u_stride
            if k > 0:  # after fmi3ExitInitializationMode the FMUs are in Event Mode already
                if p_enter_event(pc) > 1 or r_enter_event(rc) > 1:
                    _fail("fmi3EnterEventMode")
            sig_buf[0] = int(sigma[k])
            if p_set_int(pc, p_sigma, 1, sig, 1) > 1 or r_set_int(rc, r_sigma, 1, sig, 1) > 1:
                _fail("fmi3SetInt32(sigma)")
            if p_get(pc, p_out, n3, o, n3) > 1:
                _fail("plant fmi3GetFloat64(e, y, r)")
            if r_set(rc, r_e, p, o, p) > 1:
                _fail("regulator fmi3SetFloat64(e)")
            if r_get(rc, r_u, m, u, m) > 1:
                _fail("regulator fmi3GetFloat64(u)")
            if p_set(pc, p_u, m, u, m) > 1:
                _fail("plant fmi3SetFloat64(u)")
            if p_update(pc, pa[0], pa[1], pa[2], pa[3], pa[4], p_next) > 1:
                _fail("plant fmi3UpdateDiscreteStates")
            if r_update(rc, ra[0], ra[1], ra[2], ra[3], ra[4], r_next) > 1:
                _fail("regulator fmi3UpdateDiscreteStates")
            if pf[0] or pf[1] or pf[4] or rf[0] or rf[1] or rf[4]:
                self._event_iteration(P, R, t, h, o, u)
            if p_enter_step(pc) > 1 or r_enter_step(rc) > 1:
                _fail("fmi3EnterStepMode")
            if p_step(pc, t, h, True, pa[0], pa[1], pa[2], p_last) > 1:
                _fail("plant fmi3DoStep")
            if pf[0] or pf[1] or pf[2]:
                after_step(P, t, h)
            if r_step(rc, t, h, True, ra[0], ra[1], ra[2], r_last) > 1:
                _fail("regulator fmi3DoStep")
            if rf[0] or rf[1] or rf[2]:
                after_step(R, t, h)
            bar.update(k)

    def jacobi(self, sigma, t0, h, out, u_out, bar):
        """The Step-Mode-only loop (eventModeUsed = false): read all outputs, set all inputs, step both."""
        (P, R, pc, rc, p_set_int, r_set_int, p_get, r_get, p_set, r_set, p_step, r_step, pf, rf, pa, ra, p_last,
         r_last, sig, sig_buf, p_sigma, r_sigma, p_out, p_u, r_u, r_e, p, m, n3, out_row, u_row, out_stride,
         u_stride) = self._prepare(out, u_out)
        after_step = self._after_step
        for k in range(sigma.shape[0]):
            self.k = k
            t = t0 + k * h
            o, u = out_row + k * out_stride, u_row + k * u_stride
            if p_get(pc, p_out, n3, o, n3) > 1:
                _fail("plant fmi3GetFloat64(e, y, r)")
            if r_get(rc, r_u, m, u, m) > 1:
                _fail("regulator fmi3GetFloat64(u)")
            sig_buf[0] = int(sigma[k])
            if p_set_int(pc, p_sigma, 1, sig, 1) > 1 or r_set_int(rc, r_sigma, 1, sig, 1) > 1:
                _fail("fmi3SetInt32(sigma)")
            if r_set(rc, r_e, p, o, p) > 1:
                _fail("regulator fmi3SetFloat64(e)")
            if p_set(pc, p_u, m, u, m) > 1:
                _fail("plant fmi3SetFloat64(u)")
            if p_step(pc, t, h, True, pa[0], pa[1], pa[2], p_last) > 1:
                _fail("plant fmi3DoStep")
            if pf[0] or pf[1] or pf[2]:
                after_step(P, t, h)
            if r_step(rc, t, h, True, ra[0], ra[1], ra[2], r_last) > 1:
                _fail("regulator fmi3DoStep")
            if rf[0] or rf[1] or rf[2]:
                after_step(R, t, h)
            bar.update(k)

    def _after_step(self, X, t, h):
        """fmi3DoStep of ``X`` raised eventHandlingNeeded, terminateSimulation or earlyReturn (``X.flags[0..2]``).

        The one place both FMI 3.0 loops react to those flags; today the master steps whole samples only and
        stops with a one-line error.
        """
        raise SimulationError(f"the {X.who} FMU asked for event handling or termination, or returned early, in the "
                              f"step from t = {t:g} s; the master steps whole samples only")

    def _event_iteration(self, P, R, t, h, o, u):
        """The flags of the first fmi3UpdateDiscreteStates asked for more: check them, iterate while needed."""
        again = self._check_update(P, t, h)
        again = self._check_update(R, t, h) or again
        for _ in range(MAX_EVENT_ITERATIONS):
            if not again:
                return
            self._exchange(P, R, o, u)  # a new super-dense instant: exchange again
            again = self._update(P, t, h)
            again = self._update(R, t, h) or again
        raise SimulationError(f"the event iteration at t = {t:g} s did not end after {MAX_EVENT_ITERATIONS} rounds")

    def _update(self, X, t, h):
        """fmi3UpdateDiscreteStates; returns True when the FMU asks for another event iteration."""
        f = X.f
        if X.update(X.c, f[0], f[1], f[2], f[3], f[4], X.next_addr) > 1:
            _fail(f"{X.who} fmi3UpdateDiscreteStates")
        return self._check_update(X, t, h)

    @staticmethod
    def _check_update(X, t, h):
        if X.flags[1]:
            raise SimulationError(f"the {X.who} FMU asked to terminate the simulation at t = {t:g} s")
        if X.flags[4] and X.next_time.value < t + h - 1e-9 * max(1.0, abs(t + h)):
            raise SimulationError(f"the {X.who} FMU announces a time event at t = {X.next_time.value:g} s, inside "
                                  f"the sample from {t:g} s; the master steps whole samples only")
        return bool(X.flags[0])


def initial_exchange(plant, reg, sigma0):
    """In Initialization Mode (get and set may be interleaved): sigma(0) to both, e(0) and u(0) across.

    This is what libcosim's initialization does; the Jacobi loops start from it.
    """
    plant.set_int(["sigma"], [sigma0])
    reg.set_int(["sigma"], [sigma0])
    reg.set_real(reg.groups["e"], plant.get_real(plant.groups["e"]))
    plant.set_real(plant.groups["u"], reg.get_real(reg.groups["u"]))


@dataclass(frozen=True)
class Coupling:
    """How the master runs one (FMI version, coupling): the entries of :data:`LOOPS`.

    Attributes
    ----------
    instance : type
        The instance class (:class:`~cosim.master.instance.FMI2Instance` or ``FMI3Instance``).
    loop : type
        The prepared loop class; ``method`` names its sample loop.
    method : str
    event_mode : bool
        Instantiate for Event Mode.
    initial_exchange : bool
        Exchange the initial values in Initialization Mode (:func:`initial_exchange`).
    outside_standard : bool
        The loop relies on what the standard does not promise (reads after writes without a step).
    logs_calls : bool
        The loop can run through fmpy's FMI call logger.
    """

    instance: type
    loop: type
    method: str
    event_mode: bool = False
    initial_exchange: bool = False
    outside_standard: bool = False
    logs_calls: bool = False

    def bind(self, plant, reg, p, m):
        """``(loop, run)``: the loop prepared for two opened instances, and ``run(sigma, t0, h, out, u_out, bar)``."""
        loop = self.loop(plant, reg, p, m)
        return loop, getattr(loop, self.method)


#: the prepared loop of each (FMI version, coupling)
LOOPS = {
    ("2.0", "exact"): Coupling(FMI2Instance, _Loop2, "exact", outside_standard=True, logs_calls=True),
    ("2.0", "jacobi"): Coupling(FMI2Instance, _Loop2, "jacobi", initial_exchange=True),
    ("3.0", "exact"): Coupling(FMI3Instance, _Loop3, "exact", event_mode=True),
    ("3.0", "jacobi"): Coupling(FMI3Instance, _Loop3, "jacobi", initial_exchange=True),
}
