"""FMI 2.0 co-simulation slave of a swreg switching regulator.

Self-contained: it needs only numpy and pythonfmu (which the FMU carries) and
reads its matrices from the resource file ``swreg_regulator_data.json``.

    x_r(k+1) = N_i x_r(k) + M_i e(k),    u(k) = L_i x_r(k) + K_i e(k),   i = sigma(k)

Outputs are computed when read, from the current state and the current
inputs ``e`` and ``sigma``, so ``u`` at communication point ``t_k`` is
``u(k)``.  ``doStep(t, h)`` with ``h = k Ts`` advances ``k`` samples with the
inputs held.  A step that is not a positive multiple of ``Ts``, a ``sigma``
outside ``1..N`` or a non-finite input is logged as an error and refused
(status fmi2Discard).  The parameter ``sigma_when_unset`` (default 0: off)
names a mode to use while ``sigma`` is 0, for engines that start every
connection at zero.
"""

import json
import math
import os

import numpy as np
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

DATA_FILE = "swreg_regulator_data.json"


class SwregRegulator(Fmi2Slave):
    author = "swreg"
    description = "Switching regulator synthesized by swreg (geometric approach, quadratic stability)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        with open(os.path.join(self.resources, DATA_FILE)) as fh:
            data = json.load(fh)
        self.Ts = float(data["Ts"])
        self.modes = [{k: np.array(md[k], dtype=float) for k in ("N", "M", "L", "K")} for md in data["modes"]]
        first = self.modes[0]
        self.nr, self.p = first["M"].shape
        self.m = first["L"].shape[0]
        self.n_modes = len(self.modes)
        self.xr0 = np.array(data["xr0"], dtype=float)
        self.xr = self.xr0.copy()
        self.e = np.zeros(self.p)
        self.sigma = 1
        self.sigma_when_unset = 0
        self.samples = 0
        self._warned_sigma = None
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=float(data["stop_time"]),
                                                    step_size=self.Ts)

        for j in range(self.p):
            self.register_variable(Real(
                f"e[{j + 1}]", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                start=0.0, description=f"error input {j + 1} (reference minus output), held over each step",
                getter=lambda j=j: float(self.e[j]), setter=lambda v, j=j: self._set_e(j, v)))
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
        for j in range(self.m):
            self.register_variable(Real(
                f"u[{j + 1}]", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                initial=Fmi2Initial.calculated, description=f"control output {j + 1} at the current sample",
                getter=lambda j=j: self._control(j)))
        for j in range(self.nr):
            self.register_variable(Real(
                f"xr0[{j + 1}]", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                initial=Fmi2Initial.exact, description=f"initial regulator state {j + 1}",
                getter=lambda j=j: float(self.xr0[j]), setter=lambda v, j=j: self._set_xr0(j, v)))
        self.register_variable(Real(
            "Ts", causality=Fmi2Causality.calculatedParameter, variability=Fmi2Variability.fixed,
            initial=Fmi2Initial.calculated, description="sampling time in seconds (fixed by the design)",
            getter=lambda: self.Ts))

    def _set_e(self, j, v):
        self.e[j] = float(v)

    def _set_sigma(self, v):
        self.sigma = int(v)

    def _set_sigma_when_unset(self, v):
        self.sigma_when_unset = int(v)

    def _active(self):
        """The mode in force: sigma, or sigma_when_unset while sigma is 0 (when that is enabled)."""
        if self.sigma == 0 and 1 <= self.sigma_when_unset <= self.n_modes:
            return self.sigma_when_unset
        return self.sigma

    def _set_xr0(self, j, v):
        self.xr0[j] = float(v)
        if self.samples == 0:
            self.xr = self.xr0.copy()

    def _control(self, j):
        active = self._active()
        if not 1 <= active <= self.n_modes:
            if self._warned_sigma != self.sigma:
                self._warned_sigma = self.sigma
                self.log(f"sigma = {self.sigma} is outside the modes 1..{self.n_modes}; outputs are NaN",
                         Fmi2Status.error)
            return float("nan")
        md = self.modes[active - 1]
        return float(md["L"][j] @ self.xr + md["K"][j] @ self.e)

    def exit_initialization_mode(self):
        self.xr = self.xr0.copy()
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
        if not np.all(np.isfinite(self.e)):
            bad = [f"e[{j + 1}] = {self.e[j]}" for j in range(self.p) if not math.isfinite(self.e[j])]
            return self._refuse(f"non-finite input {', '.join(bad)}; step refused")
        md = self.modes[active - 1]
        N, M, e = md["N"], md["M"], self.e
        xr = self.xr
        for _ in range(steps):
            xr = N @ xr + M @ e
        self.xr = xr
        self.samples += steps
        return True

    def _get_fmu_state(self):
        return {"xr": self.xr.tolist(), "e": self.e.tolist(), "sigma": int(self.sigma),
                "sigma_when_unset": int(self.sigma_when_unset), "xr0": self.xr0.tolist(),
                "samples": int(self.samples)}

    def _set_fmu_state(self, state):
        self.xr = np.array(state["xr"], dtype=float)
        self.e = np.array(state["e"], dtype=float)
        self.sigma = int(state["sigma"])
        self.sigma_when_unset = int(state["sigma_when_unset"])
        self.xr0 = np.array(state["xr0"], dtype=float)
        self.samples = int(state["samples"])
