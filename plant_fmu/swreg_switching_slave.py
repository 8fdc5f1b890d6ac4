"""FMI 2.0 co-simulation slave of a swreg switching signal.

Self-contained (pythonfmu only).  The resource ``swreg_switching_data.json``
holds the mode for every sample; after the table ends the last mode is held.
The output ``sigma`` at communication point ``t_k`` is the mode of sample
``k``; ``doStep(t, h)`` with ``h = k Ts`` advances ``k`` samples.  A step
that is not a positive multiple of ``Ts`` is logged as an error and refused
(status fmi2Discard).
"""

import json
import math
import os

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

DATA_FILE = "swreg_switching_data.json"


class SwregSwitching(Fmi2Slave):
    author = "swreg"
    description = "Piecewise-constant switching signal sigma(k) from a per-sample table (swreg)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        with open(os.path.join(self.resources, DATA_FILE)) as fh:
            data = json.load(fh)
        self.Ts = float(data["Ts"])
        self.table = [int(s) for s in data["sigma"]]
        self.samples = 0
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=len(self.table) * self.Ts,
                                                    step_size=self.Ts)
        self.register_variable(Integer(
            "sigma", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
            initial=Fmi2Initial.calculated, description="active mode at the current sample",
            getter=self._sigma))
        self.register_variable(Integer(
            "samples", causality=Fmi2Causality.calculatedParameter, variability=Fmi2Variability.fixed,
            initial=Fmi2Initial.calculated, description="length of the switching table (the last mode is held after it)",
            getter=lambda: len(self.table)))
        self.register_variable(Real(
            "Ts", causality=Fmi2Causality.calculatedParameter, variability=Fmi2Variability.fixed,
            initial=Fmi2Initial.calculated, description="sampling time in seconds", getter=lambda: self.Ts))

    def _sigma(self):
        return self.table[min(self.samples, len(self.table) - 1)]

    def exit_initialization_mode(self):
        self.samples = 0

    def do_step(self, current_time, step_size):
        k = step_size / self.Ts
        steps = int(round(k))
        if not (math.isfinite(k) and steps >= 1 and abs(k - steps) <= 1e-9 * max(1.0, k)):
            self.log(f"step size {step_size!r} s is not a positive multiple of the sampling time Ts = {self.Ts!r} s; "
                     "step refused", Fmi2Status.error)
            return False
        self.samples += steps
        return True

    def _get_fmu_state(self):
        return {"samples": int(self.samples)}

    def _set_fmu_state(self, state):
        self.samples = int(state["samples"])
