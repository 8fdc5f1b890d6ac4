"""The paper's experiment in every engine swreg's FMUs run in, against swreg's fmpy master.

Prints, per engine, the largest deviation of e and of u from the master over the
100 samples (rows aligned on the sample time), and the final |e|.

Usage: python benchmarks/compare_engines.py   (needs gcc for the C host, libcosimpy for libcosim)
"""

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from cosim import simulate_closed_loop
from cosim.c_host import HOST_SOURCE, write_host_config
from cosim.doctor import host_environment
from cosim.experiment import export_fmus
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
        master = cosimulate(f["plant.fmu"], f["regulator.fmu"], sigma, progress=False)
        rows = []
        ref = simulate_closed_loop(spec, design)
        rows.append(("numpy simulation of the design", np.abs(ref.e - master.e).max(), np.abs(ref.u - master.u).max(),
                     np.abs(ref.e[-1]).max()))
        if shutil.which("gcc"):
            exe = tmp / "host"
            subprocess.run(["gcc", "-O2", "-o", str(exe), str(HOST_SOURCE), "-ldl"], check=True)
            cfg = write_host_config(f["plant.fmu"], f["regulator.fmu"], sigma, tmp)
            env, _ = host_environment()
            env["PATH"] = os.environ.get("PATH", "")
            out = subprocess.run([str(exe), str(cfg)], capture_output=True, text=True, env=env, check=True).stdout
            e = np.array([[float(v) for v in line.split()[1:]] for line in out.strip().splitlines()])
            rows.append(("C host (dlopen, FMI 2.0 C API)", np.abs(e - master.e).max(), float("nan"), np.abs(e[-1]).max()))
        try:
            from cosim.libcosim_engine import run_fmus_libcosim, run_ssp_libcosim

            lc = run_ssp_libcosim(f["system.ssp"], K, spec.p, spec.m)
            rows.append(("libcosim, system.ssp", np.abs(lc.e - master.e).max(), np.abs(lc.u - master.u).max(),
                         np.abs(lc.e[-1]).max()))
            lc2 = run_fmus_libcosim(f["plant.fmu"], f["regulator.fmu"], f["switching.fmu"], K, spec.sampling_time,
                                    spec.p, spec.m)
            rows.append(("libcosim, FMUs wired one by one", np.abs(lc2.e - master.e).max(),
                         np.abs(lc2.u - master.u).max(), np.abs(lc2.e[-1]).max()))
        except Exception as exc:  # noqa: BLE001 - report and go on
            rows.append((f"libcosim: not run ({exc})", np.nan, np.nan, np.nan))
        from fmpy.ssp.simulation import simulate_ssp

        from cosim.ssp import fmpy_parameter_set

        r = simulate_ssp(str(f["system.ssp"]), stop_time=K * spec.sampling_time, step_size=spec.sampling_time,
                         parameter_set=fmpy_parameter_set(int(sigma[0])))
        e = np.column_stack([r[f"plant.e[{j + 1}]"] for j in range(spec.p)])[:K - 1]  # row k holds t_{k+1}
        u = np.column_stack([r[f"plant.u[{j + 1}]"] for j in range(spec.m)])[:K - 1]
        rows.append(("fmpy simulate_ssp, system.ssp", np.abs(e - master.e[1:]).max(), np.abs(u - master.u[1:]).max(),
                     np.abs(e[-1]).max()))
    print(f"worked example, {K} samples, paper's sigma; deviations from swreg's fmpy master")
    print(f"{'engine':<40} {'max |e - e_master|':>19} {'max |u - u_master|':>19} {'final max |e|':>14}")
    for name, de, du, ef in rows:
        print(f"{name:<40} {de:>19.3e} {du:>19.3e} {ef:>14.3e}")


if __name__ == "__main__":
    main()
