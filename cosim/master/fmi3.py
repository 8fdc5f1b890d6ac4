"""The co-simulation master for FMI 3.0 Co-Simulation FMUs (fmpy's ``FMU3Slave``).

Two couplings, both through calling sequences that FMI 3.0 allows:

``"exact"`` (Event Mode, the paper's loop)
    The FMUs are instantiated with ``eventModeUsed = fmi3True``.  At sample
    ``k`` the master enters Event Mode on both (after initialization they are
    in it already), sets ``sigma(k)``, reads ``e(k)`` (and ``y``, ``r``) from
    the plant, sets ``e`` on the regulator, reads ``u(k)``, sets it on the
    plant, calls ``fmi3UpdateDiscreteStates`` (repeating the exchange while an
    FMU asks for another event iteration), ``fmi3EnterStepMode`` and steps
    both from ``t_k`` by ``h``.  In Event Mode, inputs may be set and outputs
    read in any order (FMI 3.0.2, 2.3 "State Machine and Semantics", "State: Event Mode": ``fmi3Get{VariableType}``
    there "might trigger computations"), so the feedthrough
    ``sigma(k), e(k) -> u(k)`` of the paper's loop is resolved at the sample.

``"jacobi"`` (Step Mode only)
    ``eventModeUsed = fmi3False``: the importer that does not use Event Mode.
    Each sample reads all outputs after the previous step, sets all inputs and
    steps both FMUs (no get after a set without a step in between, as 4.2 "State
    Machine for Co-Simulation", "State: Step Mode" requires).  The initial values are exchanged in
    Initialization Mode, where get and set may be interleaved.  Its transfer is
    :func:`cosim.reference.couplings.jacobi_transfer_model`.

The sample loop calls the FMU library's functions through ctypes prototypes
(value references and buffers prepared once), as the FMI 2.0 fast path does.
"""

from ctypes import CFUNCTYPE, addressof, c_bool, c_double, c_int, c_size_t, c_void_p, cast
from dataclasses import dataclass

from plant_fmu.errors import FMUError, SimulationError

from .fmi2 import FMUInstance, _CallFailed

__all__ = ["FMU3Instance", "Loop3", "MAX_EVENT_ITERATIONS"]

_LABELS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]

#: event iterations allowed per sample before the master gives up (swreg's FMUs need one)
MAX_EVENT_ITERATIONS = 50


@dataclass
class FMU3Instance(FMUInstance):
    """One instantiated FMI 3.0 co-simulation FMU with its value references by name and its log.

    :class:`cosim.master.FMUInstance` with FMI 3.0's instantiation and
    initialization (``refs``, ``expect``, ``groups``, ``count``, ``messages``,
    ``close`` are shared); ``fmu`` is fmpy's ``FMU3Slave``.
    """

    event_mode: bool = False

    def open(self, event_mode=True, md=None):
        """Extract and instantiate (``eventModeUsed = event_mode``, logging on, no early return)."""
        from fmpy import extract, read_model_description
        from fmpy.fmi3 import FMU3Slave

        if not self.path.is_file():
            raise FMUError(f"FMU file {self.path} does not exist")
        try:
            self.md = md if md is not None else read_model_description(str(self.path))
        except Exception as exc:  # noqa: BLE001 - fmpy raises many kinds for a bad file
            raise FMUError(f"{self.path} is not a readable FMU: {exc}") from None
        if self.md.fmiVersion != "3.0" or self.md.coSimulation is None:
            raise FMUError(f"{self.path} is not an FMI 3.0 co-simulation FMU")
        if event_mode and not self.md.coSimulation.hasEventMode:
            raise SimulationError(f"{self.path.name} has no Event Mode (hasEventMode is false); "
                                  "use coupling='jacobi'")
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.causality = {v.name: v.causality for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.unzipdir = extract(str(self.path))

        def logger(env, status, category, message):
            self.log.append((_LABELS[status] if 0 <= status < len(_LABELS) else str(status),
                             message.decode("utf-8", "replace")))

        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)
        self.fmu.instantiate(loggingOn=True, eventModeUsed=bool(event_mode), earlyReturnAllowed=False,
                             logMessage=logger)
        self.event_mode = bool(event_mode)
        self._instantiated = True
        return self

    def enter_initialization(self, start_time=0.0, parameters=None):
        """Enter Initialization Mode and set Float64 ``parameters`` (name -> value)."""
        self.fmu.enterInitializationMode(startTime=start_time)
        self._initialized = True
        if parameters:
            names = list(parameters)
            self.fmu.setFloat64(self.refs(names), [float(parameters[n]) for n in names])
        return self

    def initialize(self, start_time=0.0, parameters=None):
        """Initialization Mode with ``parameters``, then exit it (Event Mode or Step Mode, per ``event_mode``)."""
        self.enter_initialization(start_time, parameters)
        self.fmu.exitInitializationMode()
        return self


_DATA = CFUNCTYPE(c_int, c_void_p, c_void_p, c_size_t, c_void_p, c_size_t)
_PLAIN = CFUNCTYPE(c_int, c_void_p)
_UPDATE = CFUNCTYPE(c_int, c_void_p, c_void_p, c_void_p, c_void_p, c_void_p, c_void_p, c_void_p)
_STEP = CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_bool, c_void_p, c_void_p, c_void_p, c_void_p)


class _Raw:
    """The FMI 3.0 functions of one instance, as ctypes prototypes taking plain addresses."""

    def __init__(self, inst):
        lib = inst.fmu.dll
        c = inst.fmu.component
        self.c = c if isinstance(c, int) else c.value if hasattr(c, "value") else c

        def fn(proto, name):
            return proto(cast(getattr(lib, name), c_void_p).value)

        self.set_int = fn(_DATA, "fmi3SetInt32")
        self.get = fn(_DATA, "fmi3GetFloat64")
        self.set = fn(_DATA, "fmi3SetFloat64")
        self.enter_event = fn(_PLAIN, "fmi3EnterEventMode")
        self.enter_step = fn(_PLAIN, "fmi3EnterStepMode")
        self.update = fn(_UPDATE, "fmi3UpdateDiscreteStates")
        self.step = fn(_STEP, "fmi3DoStep")
        # output flags of fmi3UpdateDiscreteStates and fmi3DoStep
        self.flags = (c_bool * 6)()
        self.next_time = c_double()
        self.last_time = c_double()
        base = addressof(self.flags)
        self.f = [base + j for j in range(6)]
        self.next_addr, self.last_addr = addressof(self.next_time), addressof(self.last_time)


class Loop3:
    """The closed loop's FMI 3.0 calls, prepared once (see the module docstring for the two couplings)."""

    def __init__(self, plant, reg, p, m):
        from fmpy.fmi3 import fmi3Int32, fmi3ValueReference

        self._keep = []

        def vrs(inst, names):
            refs = (fmi3ValueReference * len(names))(*inst.refs(names))
            self._keep.append(refs)
            return refs

        self.plant, self.reg = plant, reg
        self.p, self.m = p, m
        self.p_sigma, self.r_sigma = vrs(plant, ["sigma"]), vrs(reg, ["sigma"])
        self.p_out = vrs(plant, plant.groups["e"] + plant.groups["y"] + plant.groups["r"])
        self.p_u, self.r_u = vrs(plant, plant.groups["u"]), vrs(reg, reg.groups["u"])
        self.r_e = vrs(reg, reg.groups["e"])
        self.sigma = (fmi3Int32 * 1)()
        self.k = -1

    @staticmethod
    def _fail(call):
        raise _CallFailed(f"{call} failed")

    def _exchange(self, P, R, o, u):
        """The paper's exchange at one instant: e from the plant to the regulator, u back (sigma set before)."""
        p, m = self.p, self.m
        if P.get(P.c, addressof(self.p_out), 3 * p, o, 3 * p) > 1:
            self._fail("plant fmi3GetFloat64(e, y, r)")
        if R.set(R.c, addressof(self.r_e), p, o, p) > 1:
            self._fail("regulator fmi3SetFloat64(e)")
        if R.get(R.c, addressof(self.r_u), m, u, m) > 1:
            self._fail("regulator fmi3GetFloat64(u)")
        if P.set(P.c, addressof(self.p_u), m, u, m) > 1:
            self._fail("plant fmi3SetFloat64(u)")

    def _update(self, X, who, t, h):
        """fmi3UpdateDiscreteStates; returns True when the FMU asks for another event iteration."""
        f = X.f
        if X.update(X.c, f[0], f[1], f[2], f[3], f[4], X.next_addr) > 1:
            self._fail(f"{who} fmi3UpdateDiscreteStates")
        return self._check_update(X, who, t, h)

    def run_event_mode(self, sigma, t0, h, out, u_out, bar):
        """The exact loop in Event Mode (both FMUs instantiated with eventModeUsed, and initialized).

        Every FMI call goes through a local name (no attribute lookups in the loop); the rarely
        taken branches (another event iteration, a time event, a request from doStep) leave it.
        """
        P, R = _Raw(self.plant), _Raw(self.reg)
        pc, rc = P.c, R.c
        p_enter_event, r_enter_event, p_enter_step, r_enter_step = P.enter_event, R.enter_event, P.enter_step, \
            R.enter_step
        p_set_int, r_set_int, p_get, r_get, p_set, r_set = P.set_int, R.set_int, P.get, R.get, P.set, R.set
        p_update, r_update, p_step, r_step = P.update, R.update, P.step, R.step
        pf, rf = P.flags, R.flags
        pa, ra = P.f, R.f
        p_next, r_next, p_last, r_last = P.next_addr, R.next_addr, P.last_addr, R.last_addr
        sig = addressof(self.sigma)
        sig_buf = self.sigma
        p_sigma, r_sigma = addressof(self.p_sigma), addressof(self.r_sigma)
        p_out, p_u, r_u, r_e = (addressof(a) for a in (self.p_out, self.p_u, self.r_u, self.r_e))
        p, m, n3 = self.p, self.m, 3 * self.p
        out_row, u_row = out.ctypes.data, u_out.ctypes.data
        out_stride, u_stride = out.strides[0], u_out.strides[0]
        fail = self._fail
        for k in range(sigma.shape[0]):
            self.k = k
            t = t0 + k * h
            o, u = out_row + k * out_stride, u_row + k * u_stride
            if k > 0:  # after fmi3ExitInitializationMode the FMUs are in Event Mode already
                if p_enter_event(pc) > 1 or r_enter_event(rc) > 1:
                    fail("fmi3EnterEventMode")
            sig_buf[0] = int(sigma[k])
            if p_set_int(pc, p_sigma, 1, sig, 1) > 1 or r_set_int(rc, r_sigma, 1, sig, 1) > 1:
                fail("fmi3SetInt32(sigma)")
            if p_get(pc, p_out, n3, o, n3) > 1:
                fail("plant fmi3GetFloat64(e, y, r)")
            if r_set(rc, r_e, p, o, p) > 1:
                fail("regulator fmi3SetFloat64(e)")
            if r_get(rc, r_u, m, u, m) > 1:
                fail("regulator fmi3GetFloat64(u)")
            if p_set(pc, p_u, m, u, m) > 1:
                fail("plant fmi3SetFloat64(u)")
            if p_update(pc, pa[0], pa[1], pa[2], pa[3], pa[4], p_next) > 1:
                fail("plant fmi3UpdateDiscreteStates")
            if r_update(rc, ra[0], ra[1], ra[2], ra[3], ra[4], r_next) > 1:
                fail("regulator fmi3UpdateDiscreteStates")
            if pf[0] or pf[1] or pf[4] or rf[0] or rf[1] or rf[4]:
                self._event_iteration(P, R, t, h, o, u)
            if p_enter_step(pc) > 1 or r_enter_step(rc) > 1:
                fail("fmi3EnterStepMode")
            if p_step(pc, t, h, True, pa[0], pa[1], pa[2], p_last) > 1:
                fail("plant fmi3DoStep")
            if pf[0] or pf[1] or pf[2]:
                self._step_request("plant", t)
            if r_step(rc, t, h, True, ra[0], ra[1], ra[2], r_last) > 1:
                fail("regulator fmi3DoStep")
            if rf[0] or rf[1] or rf[2]:
                self._step_request("regulator", t)
            bar.update(k)

    def _event_iteration(self, P, R, t, h, o, u):
        """The flags of the first fmi3UpdateDiscreteStates asked for more: check them, iterate while needed."""
        again = self._check_update(P, "plant", t, h)
        again = self._check_update(R, "regulator", t, h) or again
        for _ in range(MAX_EVENT_ITERATIONS):
            if not again:
                return
            self._exchange(P, R, o, u)  # a new super-dense instant: exchange again
            again = self._update(P, "plant", t, h)
            again = self._update(R, "regulator", t, h) or again
        raise SimulationError(f"the event iteration at t = {t:g} s did not end after {MAX_EVENT_ITERATIONS} rounds")

    def _check_update(self, X, who, t, h):
        if X.flags[1]:
            raise SimulationError(f"the {who} FMU asked to terminate the simulation at t = {t:g} s")
        if X.flags[4] and X.next_time.value < t + h - 1e-9 * max(1.0, abs(t + h)):
            raise SimulationError(f"the {who} FMU announces a time event at t = {X.next_time.value:g} s, inside "
                                  f"the sample from {t:g} s; the master steps whole samples only")
        return bool(X.flags[0])

    @staticmethod
    def _step_request(who, t):
        raise SimulationError(f"the {who} FMU asked for event handling or termination, or returned early, in the "
                              f"step from t = {t:g} s; the master steps whole samples only")

    def run_jacobi(self, sigma, t0, h, out, u_out, bar):
        """The Step-Mode-only loop (eventModeUsed = false): read all outputs, set all inputs, step both."""
        P, R = _Raw(self.plant), _Raw(self.reg)
        pc, rc = P.c, R.c
        p_set_int, r_set_int, p_get, r_get, p_set, r_set = P.set_int, R.set_int, P.get, R.get, P.set, R.set
        p_step, r_step = P.step, R.step
        pf, rf, pa, ra = P.flags, R.flags, P.f, R.f
        p_last, r_last = P.last_addr, R.last_addr
        p, m, n3 = self.p, self.m, 3 * self.p
        sig = addressof(self.sigma)
        sig_buf = self.sigma
        p_sigma, r_sigma = addressof(self.p_sigma), addressof(self.r_sigma)
        p_out, p_u, r_u, r_e = (addressof(a) for a in (self.p_out, self.p_u, self.r_u, self.r_e))
        out_row, u_row = out.ctypes.data, u_out.ctypes.data
        out_stride, u_stride = out.strides[0], u_out.strides[0]
        fail = self._fail
        for k in range(sigma.shape[0]):
            self.k = k
            t = t0 + k * h
            o, u = out_row + k * out_stride, u_row + k * u_stride
            if p_get(pc, p_out, n3, o, n3) > 1:
                fail("plant fmi3GetFloat64(e, y, r)")
            if r_get(rc, r_u, m, u, m) > 1:
                fail("regulator fmi3GetFloat64(u)")
            sig_buf[0] = int(sigma[k])
            if p_set_int(pc, p_sigma, 1, sig, 1) > 1 or r_set_int(rc, r_sigma, 1, sig, 1) > 1:
                fail("fmi3SetInt32(sigma)")
            if r_set(rc, r_e, p, o, p) > 1:
                fail("regulator fmi3SetFloat64(e)")
            if p_set(pc, p_u, m, u, m) > 1:
                fail("plant fmi3SetFloat64(u)")
            if p_step(pc, t, h, True, pa[0], pa[1], pa[2], p_last) > 1:
                fail("plant fmi3DoStep")
            if pf[0] or pf[1] or pf[2]:
                self._step_request("plant", t)
            if r_step(rc, t, h, True, ra[0], ra[1], ra[2], r_last) > 1:
                fail("regulator fmi3DoStep")
            if rf[0] or rf[1] or rf[2]:
                self._step_request("regulator", t)
            bar.update(k)


def initial_exchange(plant, reg, sigma0):
    """In Initialization Mode (get and set may be interleaved): sigma(0) to both, e(0) and u(0) across.

    This is what libcosim's initialization does; the Jacobi loop starts from it.
    """
    pf, rf = plant.fmu, reg.fmu
    s = [int(sigma0)]
    set_int = "setInt32" if hasattr(pf, "setInt32") else "setInteger"
    get_real = "getFloat64" if hasattr(pf, "getFloat64") else "getReal"
    set_real = "setFloat64" if hasattr(pf, "setFloat64") else "setReal"
    getattr(pf, set_int)(plant.refs(["sigma"]), s)
    getattr(rf, set_int)(reg.refs(["sigma"]), s)
    e = getattr(pf, get_real)(plant.refs(plant.groups["e"]))
    getattr(rf, set_real)(reg.refs(reg.groups["e"]), e)
    u = getattr(rf, get_real)(reg.refs(reg.groups["u"]))
    getattr(pf, set_real)(plant.refs(plant.groups["u"]), u)
