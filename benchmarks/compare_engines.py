"""The paper's experiment in every engine swreg's FMUs run in, against the paper's loop (numpy).

Prints, per engine (and FMI version, coupling), the largest deviation of e and of u
from the numpy simulation of the paper's loop over the 100 samples (rows aligned on
the sample time), and the final |e|.  The fmpy master with coupling="exact" equals
it (FMI 2.0 through reads after writes, FMI 3.0 in Event Mode); every conforming
Jacobi transfer lags one sample at the switching instants.

Usage: python benchmarks/compare_engines.py   (needs gcc for the C host, libcosimpy for libcosim)
"""

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from cosim import simulate_closed_loop
from cosim.interop.c_host import HOST3_SOURCE, HOST_SOURCE, write_host_config
from cosim.doctor import host_environment
from cosim.workflows import export_fmus
from cosim.master import cosimulate
from plant_fmu import default_spec
from regulator_fmu import synthesize


def main():
    spec = default_spec()
    design = synthesize(spec)
    sigma = spec.experiment.sigma
    K = len(sigma)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        f = export_fmus(design, spec, tmp / "fmus")
        f3 = export_fmus(design, spec, tmp / "fmus3", fmi_version=3)
        master = simulate_closed_loop(spec, design)  # the paper's loop: every row is compared with it
        rows = []
        for label, fmus, coupling in (("swreg master, FMI 2.0, exact", f, "exact"),
                                      ("swreg master, FMI 3.0, exact (Event Mode)", f3, "exact"),
                                      ("swreg master, FMI 2.0, jacobi", f, "jacobi"),
                                      ("swreg master, FMI 3.0, jacobi (Step Mode)", f3, "jacobi")):
            res = cosimulate(fmus["plant.fmu"], fmus["regulator.fmu"], sigma, progress=False, coupling=coupling)
            rows.append((label, np.abs(res.e - master.e).max(), np.abs(res.u - master.u).max(),
                         np.abs(res.e[-1]).max()))
        if shutil.which("gcc"):
            exe = tmp / "host"
            subprocess.run(["gcc", "-O2", "-o", str(exe), str(HOST_SOURCE), "-ldl"], check=True)
            cfg = write_host_config(f["plant.fmu"], f["regulator.fmu"], sigma, tmp)
            env, _ = host_environment()
            env["PATH"] = os.environ.get("PATH", "")
            out = subprocess.run([str(exe), str(cfg)], capture_output=True, text=True, env=env, check=True).stdout
            e = np.array([[float(v) for v in line.split()[1:]] for line in out.strip().splitlines()])
            rows.append(("C host (dlopen, FMI 2.0 C API, exact order)", np.abs(e - master.e).max(), float("nan"),
                         np.abs(e[-1]).max()))
            exe3 = tmp / "host3"
            subprocess.run(["gcc", "-O2", "-o", str(exe3), str(HOST3_SOURCE), "-ldl"], check=True)
            cfg3 = write_host_config(f3["plant.fmu"], f3["regulator.fmu"], sigma, tmp / "h3")
            out = subprocess.run([str(exe3), str(cfg3)], capture_output=True, text=True, env=env, check=True).stdout
            e = np.array([[float(v) for v in line.split()[1:]] for line in out.strip().splitlines()])
            rows.append(("C host (dlopen, FMI 3.0 C API, Event Mode)", np.abs(e - master.e).max(), float("nan"),
                         np.abs(e[-1]).max()))
        try:
            from cosim.interop.libcosim import run_fmus_libcosim, run_ssp_libcosim

            lc = run_ssp_libcosim(f["system.ssp"], K, spec.p, spec.m)
            rows.append(("libcosim, system.ssp (FMI 2.0)", np.abs(lc.e - master.e).max(), np.abs(lc.u - master.u).max(),
                         np.abs(lc.e[-1]).max()))
            lc2 = run_fmus_libcosim(f["plant.fmu"], f["regulator.fmu"], f["switching.fmu"], K, spec.sampling_time,
                                    spec.p, spec.m)
            rows.append(("libcosim, FMUs one by one (FMI 2.0)", np.abs(lc2.e - master.e).max(),
                         np.abs(lc2.u - master.u).max(), np.abs(lc2.e[-1]).max()))
        except Exception as exc:  # noqa: BLE001 - report and go on
            rows.append((f"libcosim: not run ({exc})", np.nan, np.nan, np.nan))
        from fmpy.ssp.simulation import simulate_ssp

        from cosim.interop.ssp import fmpy_parameter_set

        r = simulate_ssp(str(f["system.ssp"]), stop_time=K * spec.sampling_time, step_size=spec.sampling_time,
                         parameter_set=fmpy_parameter_set(int(sigma[0])))
        e = np.column_stack([r[f"plant.e[{j + 1}]"] for j in range(spec.p)])[:K - 1]  # row k holds t_{k+1}
        u = np.column_stack([r[f"plant.u[{j + 1}]"] for j in range(spec.m)])[:K - 1]
        rows.append(("fmpy simulate_ssp, system.ssp (FMI 2.0)", np.abs(e - master.e[1:]).max(),
                     np.abs(u - master.u[1:]).max(),
                     np.abs(e[-1]).max()))
        # fmpy's simulate_fmu runs one FMU: the FMI 3.0 regulator, driven by the paper's e(k) and sigma(k).
        # The regulator alone is unstable (spectral radius of N_i about 1.4), so the rounding of fmpy's input
        # interpolation (1e-16) grows by that factor per sample: compare over the first 40 samples (one switch)
        from fmpy import simulate_fmu

        K40 = 40
        table = np.zeros(K40, dtype=[("time", float)] + [(f"e[{j + 1}]", float) for j in range(spec.p)]
                         + [("sigma", np.int32)])
        table["time"] = spec.sampling_time * np.arange(K40)
        for j in range(spec.p):
            table[f"e[{j + 1}]"] = master.e[:K40, j]
        table["sigma"] = sigma[:K40]
        for use_event_mode in (False, True):
            r = simulate_fmu(str(f3["regulator.fmu"]), stop_time=(K40 - 1) * spec.sampling_time,
                             output_interval=spec.sampling_time, input=table,
                             output=[f"u[{j + 1}]" for j in range(spec.m)], use_event_mode=use_event_mode)
            last = [np.flatnonzero(np.isclose(r["time"], spec.sampling_time * k))[-1] for k in range(K40)]
            u = np.column_stack([r[f"u[{j + 1}]"] for j in range(spec.m)])[last]
            rows.append((f"fmpy simulate_fmu, regulator.fmu 3.0, {'event mode' if use_event_mode else 'step mode'}"
                         f", k<{K40}", float("nan"), np.abs(u - master.u[:K40]).max(), float("nan")))
    print(f"worked example, {K} samples, paper's sigma; deviations from the paper's loop (numpy)")
    print(f"{'engine':<46} {'max |e - e_paper|':>18} {'max |u - u_paper|':>18} {'final max |e|':>14}")
    for name, de, du, ef in rows:
        print(f"{name:<46} {de:>18.3e} {du:>18.3e} {ef:>14.3e}")


if __name__ == "__main__":
    main()
