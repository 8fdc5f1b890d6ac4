"""The one pythonfmu slave base shared by swreg's plant, regulator and switching FMUs.

Self-contained at run time: it needs only numpy and pythonfmu (which the FMU
carries).  The FMU's interface travels in the resource ``swreg_data.json``
(written from the same declaration as the native backend's), so the slaves
register exactly the declared variables.  A subclass keeps only its
equations: :meth:`setup`, :meth:`initialize_state`, :meth:`compute_outputs`,
:meth:`step` and, for parameter checks, :meth:`check_parameter`.

pythonfmu turns any Python exception into ``fmi2Fatal``, so nothing here
raises: every fault is logged through the FMU logger and answered as the
native FMUs answer it where pythonfmu lets a slave choose.  The steps follow
the native rules (samples counted from ``currentCommunicationPoint + h``
rounded to the sample grid, a sliver that ends on the current sample is an OK
no-op, a step may end between samples with ``steps_between_samples = 1``, at
most :data:`MAX_STEP_SAMPLES` samples per step, a regulator step of k >= 2
samples logs its note once), but pythonfmu gives a slave only OK or
``fmi2Discard`` for a step, and OK for a get or a set: a refused step is
``fmi2Discard`` (logged as an error), a refused *set* is logged as an error and
the value ignored (a sigma outside 0..N is kept, logged as an error, so that
the next step is refused), and outputs read with no mode in force are 0 with a
warning in the log.

At build time this module is copied into the FMU as
``swreg_<version>_base.py`` (and the slaves as ``swreg_<version>_<kind>.py``),
so FMUs of different swreg versions can share one Python process.
"""

import json
import math
import os

import numpy as np
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

DATA_FILE = "swreg_data.json"
#: the step-policy parameter every swreg FMU ends with (plant_fmu.fmi.interface.STEPS_BETWEEN_SAMPLES; this
#: module is copied into the FMU and imports nothing of swreg)
STEPS_BETWEEN_SAMPLES = "steps_between_samples"
#: the bound of one step's work, in samples (as the native FMUs')
MAX_STEP_SAMPLES = 10 ** 7
#: relative tolerance of "on the sample grid", in samples
GRID_TOL = 1e-9


class SwregSlave(Fmi2Slave):
    """FMI side of a swreg pythonfmu slave: variables, value store, faults, FMU state."""

    author = "swreg"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        with open(os.path.join(self.resources, DATA_FILE)) as fh:
            data = json.load(fh)
        itf = data["interface"]
        self.description = itf["description"]
        start, stop, step = itf["default_experiment"]
        self.default_experiment = DefaultExperiment(start_time=start, stop_time=stop, step_size=step)
        self.Ts = float(step)
        self.info = itf["variables"]
        self.v = [0.0 if var["start"] is None else float(var["start"]) for var in self.info]
        self.slot = {}
        for var in self.info:
            self.slot.setdefault(var["group"], []).append(var["vr"])
        self.slot = {g: slice(vrs[0], vrs[-1] + 1) for g, vrs in self.slot.items()}
        # value references by type, and the inputs by type: the fast paths of get and set
        self.vrs_of = {t: frozenset(var["vr"] for var in self.info if var["type"] == t) for t in ("Real", "Integer")}
        self.inputs_of = {t: frozenset(var["vr"] for var in self.info if var["type"] == t and
                                       var["causality"] == "input") for t in ("Real", "Integer")}
        self.vr_sigma = self.slot["sigma"].start
        self.vr_unset = self.slot["sigma_when_unset"].start if "sigma_when_unset" in self.slot else -1
        self.vr_between = self.slot[STEPS_BETWEEN_SAMPLES].start
        self.samples = 0
        self.t0 = 0.0
        self.warned_multi_sample = False
        self.dirty = True
        self.initialized = False
        self.terminated = False
        self.setup(data["model"])
        for var in self.info:
            cls = Real if var["type"] == "Real" else Integer
            kwargs = {"causality": getattr(Fmi2Causality, var["causality"]),
                      "variability": getattr(Fmi2Variability, var["variability"]),
                      "description": var["description"], "getter": lambda vr=var["vr"]: self._value(vr)}
            if var["initial"] is not None:
                kwargs["initial"] = getattr(Fmi2Initial, var["initial"])
            if var["start"] is not None and var["causality"] in ("input", "parameter"):
                kwargs["start"] = var["start"]
            if var["causality"] in ("input", "parameter"):
                kwargs["setter"] = lambda value, vr=var["vr"]: None  # sets go through set_real / set_integer
            self.register_variable(cls(var["name"], **kwargs))
        self.initialize_state()

    # --- what a model supplies ----------------------------------------------------------------
    def setup(self, data):
        """Read the model's data (matrices) from the resource file."""

    def initialize_state(self):
        """Set the internal state from the parameters."""

    def compute_outputs(self):
        """Write every output into ``self.v``."""

    def step(self, steps):
        """Advance ``steps`` samples with the inputs held; return None, or a message when refused."""
        return None

    def check_parameter(self, vr, value):
        """None when ``value`` is valid for parameter ``vr``, else a message."""
        return None

    def check_input(self, vr, value):
        """None when ``value`` may be stored in the Integer input ``vr``, else a message."""
        return None

    #: None when a step of several samples with the inputs held is what the model means, else the note logged
    #: once per instance (the regulator's: another controller than the certified one)
    multi_sample_note = None

    # --- helpers for models -------------------------------------------------------------------
    def values(self, group):
        return self.v[self.slot[group]]

    def put(self, group, values):
        """Store a numpy vector (or a list of floats) into the variables of ``group``."""
        self.v[self.slot[group]] = values.tolist() if isinstance(values, np.ndarray) else [float(x) for x in values]

    def active_mode(self, n_modes):
        """The mode in force: sigma, or sigma_when_unset while sigma is 0 (when that names a mode)."""
        sigma = int(self.v[self.vr_sigma])
        if sigma == 0:
            unset = int(self.v[self.vr_unset])
            return unset if 1 <= unset <= n_modes else sigma
        return sigma

    # --- value access (never raises) ------------------------------------------------------------
    def _value(self, vr):
        if self.dirty:
            self.compute_outputs()
            self.dirty = False
        return self.v[vr]

    def _refuse_set(self, message):
        self.log(message + "; value ignored", Fmi2Status.error)

    def _set(self, vrs, values, type_name):
        if self.inputs_of[type_name].issuperset(vrs):  # the fast path: inputs only
            v = self.v
            for vr, value in zip(vrs, values):
                v[vr] = value
                msg = self.check_input(vr, value) if type_name == "Integer" else None
                if msg is not None:  # kept, so that the next step is refused (pythonfmu cannot refuse a set)
                    self.log(msg, Fmi2Status.error)
            self.dirty = True
            return
        try:
            for vr, value in zip(vrs, values):
                var = self.info[vr] if 0 <= vr < len(self.info) else None
                if var is None or var["type"] != type_name:
                    self._refuse_set(f"no {type_name} variable has the value reference {vr}")
                    continue
                if var["causality"] not in ("input", "parameter"):
                    what = "an output" if var["causality"] == "output" else "a calculated parameter"
                    self._refuse_set(f"{var['name']} is {what} and cannot be set")
                    continue
                if var["causality"] == "parameter":
                    if self.initialized:
                        self._refuse_set(f"{var['name']} is a fixed parameter; it can be set only before "
                                         "fmi2ExitInitializationMode")
                        continue
                    msg = (self._check_step_policy(value) if vr == self.vr_between else
                           self.check_parameter(vr, value))
                    if msg is not None:
                        self._refuse_set(msg)
                        continue
                self.v[vr] = float(value)
                if var["causality"] == "parameter":
                    self.initialize_state()
                    self.samples = 0
            self.dirty = True
        except Exception as exc:  # noqa: BLE001 - pythonfmu would turn it into fmi2Fatal
            self.log(f"internal error while setting values: {exc!r}", Fmi2Status.error)

    def _get(self, vrs, type_name, convert):
        if self.vrs_of[type_name].issuperset(vrs):  # the fast path: every reference valid
            if self.dirty:
                self.compute_outputs()
                self.dirty = False
            v = self.v
            return [v[vr] for vr in vrs] if type_name == "Real" else [int(v[vr]) for vr in vrs]
        out = []
        for vr in vrs:
            var = self.info[vr] if 0 <= vr < len(self.info) else None
            if var is None or var["type"] != type_name:
                self.log(f"no {type_name} variable has the value reference {vr}", Fmi2Status.error)
                out.append(convert(0))
                continue
            out.append(convert(self._value(vr)))
        return out

    def set_real(self, vrs, values):
        self._set(vrs, values, "Real")

    def set_integer(self, vrs, values):
        self._set(vrs, values, "Integer")

    def get_real(self, vrs):
        return self._get(vrs, "Real", float)

    def get_integer(self, vrs):
        return self._get(vrs, "Integer", int)

    # --- FMI --------------------------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if start_time is not None and math.isfinite(start_time):
            self.t0 = float(start_time)

    def enter_initialization_mode(self):
        self.initialize_state()
        self.samples = 0
        self.dirty = True

    def exit_initialization_mode(self):
        self.initialize_state()
        self.samples = 0
        self.initialized = True
        self.dirty = True

    def terminate(self):
        self.terminated = True

    def do_step(self, current_time, step_size):
        try:
            if not self.initialized or self.terminated:
                self.log("fmi2DoStep is not allowed " + ("after fmi2Terminate" if self.terminated else
                                                         "before fmi2ExitInitializationMode"), Fmi2Status.error)
                return False
            steps, msg = self._samples_of(current_time, step_size)
            if msg is not None:
                self.log(msg, Fmi2Status.error)
                return False
            if steps == 0:  # a sliver, or a step short of the next sample: nothing to compute
                return True
            msg = self.step(steps)
            if msg is not None:
                self.log(msg, Fmi2Status.error)
                return False
            self.samples += steps
            self.dirty = True
            if steps >= 2 and self.multi_sample_note and not self.warned_multi_sample:
                self.warned_multi_sample = True
                self.log(f"a step of {steps} samples: {self.multi_sample_note}", Fmi2Status.warning)
            return True
        except Exception as exc:  # noqa: BLE001 - pythonfmu would turn it into fmi2Fatal
            self.log(f"internal error in doStep: {exc!r}; step refused", Fmi2Status.error)
            return False

    @staticmethod
    def _check_step_policy(value):
        if value in (0, 1):
            return None
        return (f"{STEPS_BETWEEN_SAMPLES} = {value} is neither 0 (steps end on the sample grid) nor 1 (steps may end "
                "between samples)")

    def _samples_of(self, t, h):
        """``(steps, None)``: the samples from the FMU's time to ``t + h``; else ``(0, message)``.

        As the native core: with ``steps_between_samples = 0`` the step starts on
        the FMU's sample and ``t + h`` is rounded to the grid; with 1 it may start
        and end inside sample intervals, and the samples are the grid points in
        ``(t, t + h]`` (within rounding).
        """
        if not (math.isfinite(h) and h > 0 and math.isfinite(t)):
            return 0, f"step size {h:g} s from t = {t:g} s is not a positive finite time; step refused"
        start, end = (t - self.t0) / self.Ts, (t + h - self.t0) / self.Ts
        tol = GRID_TOL * max(1.0, abs(end))
        between = self.v[self.vr_between] != 0
        if not (math.floor(start + tol) == self.samples if between else abs(start - self.samples) <= tol):
            return 0, (f"the step starts at t = {t!r} s, but the FMU is at t = {self.t0 + self.samples * self.Ts!r} s "
                       f"(sample {self.samples}{', up to the next sample' if between else ''}); step refused")
        if not end - self.samples < MAX_STEP_SAMPLES + 0.5:
            return 0, (f"step size {h:g} s is {end - self.samples:g} samples of Ts = {self.Ts:g} s, more than the "
                       f"{MAX_STEP_SAMPLES} samples one step may advance; step refused (step in shorter pieces)")
        k_end = math.floor(end + tol) if between else math.floor(end + 0.5)
        if not between and not abs(end - k_end) <= tol:
            return 0, (f"step size {h:g} s from t = {t:g} s is not a positive multiple of the sampling time "
                       f"Ts = {self.Ts:g} s (it does not end on the sample grid); step refused (a step may end "
                       f"between samples only with the parameter {STEPS_BETWEEN_SAMPLES} = 1)")
        return max(0, k_end - self.samples), None

    def _get_fmu_state(self):
        return {"v": list(self.v), "s": [float(x) for x in self.s], "samples": int(self.samples),
                "initialized": self.initialized, "terminated": self.terminated, "t0": self.t0}

    def _set_fmu_state(self, state):
        self.v = [float(x) for x in state["v"]]
        self.s = np.array(state["s"], dtype=float)
        self.samples = int(state["samples"])
        self.initialized = bool(state["initialized"])
        self.terminated = bool(state["terminated"])
        self.t0 = float(state["t0"])
        self.dirty = True

    # helpers for the models' messages
    def finite_inputs(self, group):
        """None when every input of ``group`` is finite, else the message of a refused step."""
        values = self.v[self.slot[group]]
        if all(map(math.isfinite, values)):
            return None
        first = self.slot[group].start
        bad = [f"{self.info[first + j]['name']} = {x}" for j, x in enumerate(values) if not math.isfinite(x)]
        return f"non-finite input {', '.join(bad)}; step refused"


class SwitchedSlave(SwregSlave):
    """What the switched models (plant, regulator) share: ``n_modes``, the parameter checks, the step checks."""

    n_modes = 0

    def check_parameter(self, vr, value):
        name = self.info[vr]["name"]
        if name == "sigma_when_unset":
            if not 0 <= value <= self.n_modes:
                return f"sigma_when_unset = {value} is outside 0..{self.n_modes} (0: off, else a mode)"
            return None
        if not math.isfinite(value):
            return f"{name} = {value}: initial states must be finite numbers"
        return None

    def check_input(self, vr, value):
        if vr == self.vr_sigma and not 0 <= value <= self.n_modes:
            return f"sigma = {value} is outside 0..{self.n_modes} (0: unset, else a mode); the next step is refused"
        return None

    def no_mode(self, count):
        """The outputs while no mode is in force: ``count`` zeros, with a warning in the log."""
        sigma = int(self.v[self.vr_sigma])
        why = ("sigma = 0 (unset) and sigma_when_unset = 0 (off): no mode is in force" if sigma == 0 else
               f"sigma = {sigma} is outside the modes 1..{self.n_modes}")
        self.log(f"{why}; the outputs read 0", Fmi2Status.warning)
        return [0.0] * count

    def step_refusal(self, mode, inputs):
        """None when ``mode`` is a mode and every input of group ``inputs`` is finite, else the message."""
        if not 1 <= mode <= self.n_modes:
            return f"sigma = {int(self.v[self.vr_sigma])} is outside the modes 1..{self.n_modes}; step refused"
        return self.finite_inputs(inputs)
