"""Cost per closed-loop sample of the worked example in every way swreg runs it, in one run.

For each backend (native C, pythonfmu) it times ``cosimulate`` (swreg's fmpy
master) and, for the native FMUs, the C host (``cosim/host/swreg_fmi_host.c``,
started with an empty environment, timing only its loop); next to them the
numpy simulation of the same loop.  The timed runs alternate (numpy, native,
pythonfmu, numpy, ...) ``--repeat`` times and the table gives medians, and the
median of the per-round ratios to numpy, so a machine whose speed drifts still
gives honest ratios.  Every run is checked against numpy (max |diff|).

Usage: python benchmarks/bench_cosim.py [--samples 100000] [--repeat 5]
"""

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cosim import simulate_closed_loop
from cosim.interop.c_host import HOST_SOURCE, write_host_config
from cosim.master import cosimulate
from plant_fmu import default_spec
from plant_fmu.models.plant import build_plant_fmu
from regulator_fmu import synthesize
from regulator_fmu.models.regulator import build_regulator_fmu


def _c_host(tmp, plant, reg, sigma):
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    exe = Path(tmp) / "swreg_fmi_host"
    subprocess.run([cc, "-O2", "-o", str(exe), str(HOST_SOURCE), "-ldl"], check=True, capture_output=True)
    work = Path(tmp) / "host"
    work.mkdir()
    cfg = write_host_config(plant, reg, sigma, work, timing=True)

    def run():
        r = subprocess.run(["env", "-i", str(exe), str(cfg)], capture_output=True, text=True, check=True)
        lines = r.stdout.strip().splitlines()
        last = np.array([float(v) for v in lines[-2].split()[1:]])
        return float(lines[-1].split()[1]) * 1e-3, last  # us per sample, e at the last sample
    return run


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    spec = default_spec()
    design = synthesize(spec)
    K = args.samples
    sigma = np.resize(spec.experiment.sigma, K)
    with tempfile.TemporaryDirectory() as tmp:
        fmus = {}
        for backend in ("native", "pythonfmu"):
            fmus[backend] = (build_plant_fmu(spec, Path(tmp) / f"plant_{backend}.fmu", backend=backend),
                             build_regulator_fmu(design, Path(tmp) / f"regulator_{backend}.fmu", backend=backend))
            cosimulate(*fmus[backend], [1] * 10, progress=False)  # warm-up: load the libraries once
        host = _c_host(tmp, *fmus["native"], sigma)
        ref = simulate_closed_loop(spec, design, sigma)
        times = {name: [] for name in ("numpy", "native", "pythonfmu", "c_host")}
        diffs = {name: 0.0 for name in times}
        for _ in range(args.repeat):
            t = time.perf_counter()
            simulate_closed_loop(spec, design, sigma)
            times["numpy"].append(1e6 * (time.perf_counter() - t) / K)
            for backend in ("native", "pythonfmu"):
                t = time.perf_counter()
                res = cosimulate(*fmus[backend], sigma, progress=False)
                times[backend].append(1e6 * (time.perf_counter() - t) / K)
                diffs[backend] = max(diffs[backend], res.max_abs_difference(ref))
            if host is not None:
                us, last = host()
                times["c_host"].append(us)
                diffs["c_host"] = max(diffs["c_host"], float(np.abs(last - ref.e[-1]).max()))
        scale = max(float(np.abs(getattr(ref, c)).max()) for c in ("e", "y", "r", "u"))
        print(f"python {sys.version.split()[0]}, numpy {np.__version__}; worked example, the paper's sigma "
              f"repeated to {K} samples; {args.repeat} alternating rounds, medians")
        print()
        print("| engine | per sample [us] | ratio to numpy (median of rounds) | max abs diff to numpy |")
        print("|---|---|---|---|")
        labels = {"numpy": "numpy loop (cosim.reference.loop)", "native": "cosimulate, native FMUs",
                  "pythonfmu": "cosimulate, pythonfmu FMUs", "c_host": "C host (env -i), native FMUs, loop only"}
        for name, label in labels.items():
            if not times[name]:
                print(f"| {label} | (no C compiler) | | |")
                continue
            ratios = [a / b for a, b in zip(times[name], times["numpy"])]
            diff = "reference" if name == "numpy" else f"{diffs[name]:.1e}" + (" (last sample)" if name == "c_host"
                                                                               else "")
            print(f"| {label} | {statistics.median(times[name]):.3f} | {statistics.median(ratios):.3f} | {diff} |")
        print(f"\n(values reach {scale:.2e} on this run (the ramp references grow): differences are absolute)")


if __name__ == "__main__":
    main()
