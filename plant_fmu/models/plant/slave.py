"""pythonfmu slave of swreg's plant FMU: only the equations (the FMI side is the shared base).

    e(k) = Eg_i xg(k) - C_i x(k),  y(k) = C_i x(k),  r(k) = Eg_i xg(k)
    x(k+1) = A_i x(k) + B_i u(k) + D_i xg(k),  xg(k+1) = Ag_i xg(k),      i = sigma(k)

Internal state ``s = [x; xg]``.  Copied into the FMU as ``swreg_<version>_plant.py``
beside ``swreg_<version>_base.py``.
"""

import importlib

import numpy as np

_base = importlib.import_module(__name__.rsplit("_", 1)[0] + "_base")


class SwregPlant(_base.SwitchedSlave):
    def setup(self, data):
        self.n_modes = len(data["modes"])
        self.n = len(data["x0"])
        self.phi, self.gam, self.out = [], [], []
        for md in data["modes"]:
            A, B, C, Ag, Eg, D = (np.array(md[k], dtype=float) for k in ("A", "B", "C", "Ag", "Eg", "D"))
            n, ng = A.shape[0], Ag.shape[0]
            self.phi.append(np.block([[A, D], [np.zeros((ng, n)), Ag]]))
            self.gam.append(np.vstack([B, np.zeros((ng, B.shape[1]))]))
            # e, y, r stacked, in the order of the interface (e[1..p], y[1..p], r[1..p])
            self.out.append(np.block([[-C, Eg], [C, np.zeros_like(Eg)], [np.zeros_like(C), Eg]]))
        self.s = np.zeros(self.n + len(data["xg0"]))
        self.p = self.out[0].shape[0] // 3
        self.outputs = slice(self.slot["e"].start, self.slot["r"].stop)

    def initialize_state(self):
        self.s = np.array(self.values("x0") + self.values("xg0"), dtype=float)

    def compute_outputs(self):
        i = self.active_mode(self.n_modes)
        if 1 <= i <= self.n_modes:
            self.v[self.outputs] = (self.out[i - 1] @ self.s).tolist()
        else:
            self.v[self.outputs] = self.no_mode(3 * self.p)
        self.v[self.slot["Ts"].start] = self.Ts

    def step(self, steps):
        i = self.active_mode(self.n_modes)
        refused = self.step_refusal(i, "u")
        if refused is not None:
            return refused
        phi, gu = self.phi[i - 1], self.gam[i - 1] @ np.array(self.values("u"))
        s = self.s
        for _ in range(steps):
            s = phi @ s + gu
        self.s = s
        return None
