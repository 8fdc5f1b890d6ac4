"""pythonfmu slave of swreg's switching-signal FMU: sigma(k) = table[min(k, samples - 1)].

Only the equations; the FMI side is the shared base.  Copied into the FMU as
``swreg_<version>_switching.py`` beside ``swreg_<version>_base.py``.
"""

import importlib

import numpy as np

_base = importlib.import_module(__name__.rsplit("_", 1)[0] + "_base")


class SwregSwitching(_base.SwregSlave):
    def setup(self, data):
        self.table = [int(s) for s in data["sigma"]]
        self.s = np.zeros(1)

    def check_parameter(self, vr, value):
        return f"{self.info[vr]['name']} cannot be set"

    def compute_outputs(self):
        self.v[self.slot["sigma"].start] = float(self.table[min(self.samples, len(self.table) - 1)])
        self.v[self.slot["samples"].start] = float(len(self.table))
        self.v[self.slot["Ts"].start] = self.Ts
