"""pythonfmu slave of swreg's regulator FMU: only the equations (the FMI side is the shared base).

    u(k) = L_i xr(k) + K_i e(k),   xr(k+1) = N_i xr(k) + M_i e(k),      i = sigma(k)

Internal state ``s = xr``.  Copied into the FMU as ``swreg_<version>_regulator.py``
beside ``swreg_<version>_base.py``.
"""

import importlib

import numpy as np

_base = importlib.import_module(__name__.rsplit("_", 1)[0] + "_base")


class SwregRegulator(_base.SwitchedSlave):
    multi_sample_note = ("the error e and sigma are held over every controller update of the step (u is not fed "
                         "back in between); a loop closed at k*Ts, k >= 2, is another controller than the certified "
                         "one, which is designed for communication at every sample Ts")

    def setup(self, data):
        self.n_modes = len(data["modes"])
        self.N = [np.array(md["N"], dtype=float) for md in data["modes"]]
        self.M = [np.array(md["M"], dtype=float) for md in data["modes"]]
        self.L = [np.array(md["L"], dtype=float).reshape(-1, len(data["xr0"])) for md in data["modes"]]
        self.K = [np.array(md["K"], dtype=float) for md in data["modes"]]
        self.feedthrough = any(np.any(K) for K in self.K)
        self.s = np.zeros(len(data["xr0"]))
        self.m = self.L[0].shape[0]

    def initialize_state(self):
        self.s = np.array(self.values("xr0"), dtype=float)

    def compute_outputs(self):
        i = self.active_mode(self.n_modes)
        if 1 <= i <= self.n_modes:
            u = self.L[i - 1] @ self.s
            self.put("u", u + self.K[i - 1] @ np.array(self.values("e")) if self.feedthrough else u)
        else:
            self.put("u", self.no_mode(self.m))
        self.v[self.slot["Ts"].start] = self.Ts

    def step(self, steps):
        i = self.active_mode(self.n_modes)
        refused = self.step_refusal(i, "e")
        if refused is not None:
            return refused
        N, me = self.N[i - 1], self.M[i - 1] @ np.array(self.values("e"))
        s = self.s
        for _ in range(steps):
            s = N @ s + me
        self.s = s
        return None
