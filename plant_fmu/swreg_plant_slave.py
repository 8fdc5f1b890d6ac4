"""FMI 2.0 co-simulation slave of a swreg switching plant with its exosystem.

Self-contained: it needs only numpy and pythonfmu (which the FMU carries) and
reads its matrices from the resource file ``swreg_plant_data.json``.  Module
and resource names are unique to swreg's plant so that the FMU can share a
Python process with other pythonfmu FMUs.

Semantics: the state is ``(x, xg)`` at sample ``k``; outputs are computed
from it and the current ``sigma`` when read, so the outputs at communication
point ``t_k`` are those of sample ``k``.  ``doStep(t, h)`` with ``h = k Ts``
advances ``k`` samples with ``u`` and ``sigma`` held.  A step that is not a
positive multiple of ``Ts``, a ``sigma`` outside ``1..N`` or a non-finite
input is logged as an error and the step is refused (status fmi2Discard).
The parameter ``sigma_when_unset`` (default 0: off) names a mode to use while
``sigma`` is 0, for engines that start every connection at zero.
"""

import json
import math
import os

import numpy as np
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

DATA_FILE = "swreg_plant_data.json"


class SwregPlant(Fmi2Slave):
    author = "swreg"
    description = "Discrete-time linear switching plant with exosystem (swreg)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        with open(os.path.join(self.resources, DATA_FILE)) as fh:
            data = json.load(fh)
        self.Ts = float(data["Ts"])
        self.modes = [{k: np.array(md[k], dtype=float) for k in ("A", "B", "C", "Ag", "Eg", "D")}
                      for md in data["modes"]]
        first = self.modes[0]
        self.n, self.m = first["B"].shape
        self.p, self.ng = first["Eg"].shape
        self.n_modes = len(self.modes)
        self.x0 = np.array(data["x0"], dtype=float)
        self.xg0 = np.array(data["xg0"], dtype=float)
        self.x = self.x0.copy()
        self.xg = self.xg0.copy()
        self.u = np.zeros(self.m)
        self.sigma = 1
        self.sigma_when_unset = 0
        self.samples = 0
        self._warned_sigma = None
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=float(data["stop_time"]),
                                                    step_size=self.Ts)

        for j in range(self.m):
            self.register_variable(Real(
                f"u[{j + 1}]", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                start=0.0, description=f"plant input {j + 1}, held over each step",
                getter=lambda j=j: float(self.u[j]), setter=lambda v, j=j: self._set_u(j, v)))
        self.register_variable(Integer(
            "sigma", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete, start=1,
            description=f"active mode 1..{self.n_modes} (switching signal)",
            getter=lambda: int(self.sigma), setter=self._set_sigma))
        self.register_variable(Integer(
            "sigma_when_unset", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            initial=Fmi2Initial.exact, start=0,
            description="mode to use while sigma is 0, for engines that start their connections at zero "
                        "(e.g. fmpy's SSP engine); 0 (default): a sigma of 0 is an error",
            getter=lambda: int(self.sigma_when_unset), setter=self._set_sigma_when_unset))
        for name, what, fn in (("e", "error (reference minus output)", self._error),
                               ("y", "regulated output C x", self._output),
                               ("r", "reference Eg xg", self._reference)):
            for j in range(self.p):
                self.register_variable(Real(
                    f"{name}[{j + 1}]", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                    initial=Fmi2Initial.calculated, description=f"{what}, component {j + 1}, at the current sample",
                    getter=lambda j=j, fn=fn: fn(j)))
        for j in range(self.n):
            self.register_variable(Real(
                f"x0[{j + 1}]", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                initial=Fmi2Initial.exact, description=f"initial plant state {j + 1}",
                getter=lambda j=j: float(self.x0[j]), setter=lambda v, j=j: self._set_vec(self.x0, j, v)))
        for j in range(self.ng):
            self.register_variable(Real(
                f"xg0[{j + 1}]", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                initial=Fmi2Initial.exact, description=f"initial exosystem state {j + 1}",
                getter=lambda j=j: float(self.xg0[j]), setter=lambda v, j=j: self._set_vec(self.xg0, j, v)))
        self.register_variable(Real(
            "Ts", causality=Fmi2Causality.calculatedParameter, variability=Fmi2Variability.fixed,
            initial=Fmi2Initial.calculated, description="sampling time in seconds (fixed by the design)",
            getter=lambda: self.Ts))

    # --- setters -------------------------------------------------------------------------------
    def _set_u(self, j, v):
        self.u[j] = float(v)

    def _set_sigma(self, v):
        self.sigma = int(v)

    def _set_sigma_when_unset(self, v):
        self.sigma_when_unset = int(v)

    def _active(self):
        """The mode in force: sigma, or sigma_when_unset while sigma is 0 (when that is enabled)."""
        if self.sigma == 0 and 1 <= self.sigma_when_unset <= self.n_modes:
            return self.sigma_when_unset
        return self.sigma

    def _set_vec(self, vec, j, v):
        vec[j] = float(v)
        # parameters set before initialization define the initial state
        if self.samples == 0:
            self.x = self.x0.copy()
            self.xg = self.xg0.copy()

    # --- outputs at the current sample ----------------------------------------------------------
    def _mode(self):
        active = self._active()
        if 1 <= active <= self.n_modes:
            return self.modes[active - 1]
        if self._warned_sigma != self.sigma:
            self._warned_sigma = self.sigma
            self.log(f"sigma = {self.sigma} is outside the modes 1..{self.n_modes}; outputs are NaN",
                     Fmi2Status.error)
        return None

    def _output(self, j):
        md = self._mode()
        return float("nan") if md is None else float(md["C"][j] @ self.x)

    def _reference(self, j):
        md = self._mode()
        return float("nan") if md is None else float(md["Eg"][j] @ self.xg)

    def _error(self, j):
        md = self._mode()
        return float("nan") if md is None else float(md["Eg"][j] @ self.xg - md["C"][j] @ self.x)

    # --- FMI ----------------------------------------------------------------------------------
    def exit_initialization_mode(self):
        self.x = self.x0.copy()
        self.xg = self.xg0.copy()
        self.samples = 0

    def _refuse(self, msg):
        self.log(msg, Fmi2Status.error)
        return False

    def do_step(self, current_time, step_size):
        k = step_size / self.Ts
        steps = int(round(k))
        if not (math.isfinite(k) and steps >= 1 and abs(k - steps) <= 1e-9 * max(1.0, k)):
            return self._refuse(f"step size {step_size!r} s is not a positive multiple of the sampling time "
                                f"Ts = {self.Ts!r} s; step refused")
        active = self._active()
        if not 1 <= active <= self.n_modes:
            return self._refuse(f"sigma = {self.sigma} is outside the modes 1..{self.n_modes}; step refused")
        if not np.all(np.isfinite(self.u)):
            bad = [f"u[{j + 1}] = {self.u[j]}" for j in range(self.m) if not math.isfinite(self.u[j])]
            return self._refuse(f"non-finite input {', '.join(bad)}; step refused")
        md = self.modes[active - 1]
        A, B, D, Ag = md["A"], md["B"], md["D"], md["Ag"]
        x, xg, u = self.x, self.xg, self.u
        for _ in range(steps):
            x, xg = A @ x + B @ u + D @ xg, Ag @ xg
        self.x, self.xg = x, xg
        self.samples += steps
        return True

    def _get_fmu_state(self):
        return {"x": self.x.tolist(), "xg": self.xg.tolist(), "u": self.u.tolist(), "sigma": int(self.sigma),
                "sigma_when_unset": int(self.sigma_when_unset),
                "x0": self.x0.tolist(), "xg0": self.xg0.tolist(), "samples": int(self.samples)}

    def _set_fmu_state(self, state):
        self.x = np.array(state["x"], dtype=float)
        self.xg = np.array(state["xg"], dtype=float)
        self.u = np.array(state["u"], dtype=float)
        self.sigma = int(state["sigma"])
        self.sigma_when_unset = int(state["sigma_when_unset"])
        self.x0 = np.array(state["x0"], dtype=float)
        self.xg0 = np.array(state["xg0"], dtype=float)
        self.samples = int(state["samples"])
