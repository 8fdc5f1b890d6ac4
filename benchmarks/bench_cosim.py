"""Co-simulation cost per closed-loop step (fmpy master + two pythonfmu FMUs) next to
the numpy simulation of the same loop, for 100 and 100,000 samples of the worked example.

Usage: python benchmarks/bench_cosim.py
"""

import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from cosim import simulate_closed_loop
from cosim.master import cosimulate
from plant_fmu import default_spec
from plant_fmu.fmu import build_plant_fmu
from regulator_fmu import synthesize
from regulator_fmu.fmu import build_regulator_fmu


def main():
    spec = default_spec()
    design = synthesize(spec)
    with tempfile.TemporaryDirectory() as tmp:
        plant = build_plant_fmu(spec, Path(tmp) / "plant.fmu")
        reg = build_regulator_fmu(design, Path(tmp) / "regulator.fmu")
        cosimulate(plant, reg, [1] * 10, progress=False)  # warm-up: load libraries once
        print(f"python {sys.version.split()[0]}, numpy {np.__version__}; worked example, paper's sigma repeated")
        print(f"{'samples':>9} {'co-sim [s]':>11} {'per step [us]':>14} {'numpy [s]':>10} {'per step [us]':>14} "
              f"{'ratio':>7} {'max |diff|':>11} {'co-sim peak py-heap [MB]':>25}")
        for K in (100, 100_000):
            sigma = np.resize(spec.experiment.sigma, K)
            tracemalloc.start()
            t = time.perf_counter()
            res = cosimulate(plant, reg, sigma, progress=False)
            t_co = time.perf_counter() - t
            peak = tracemalloc.get_traced_memory()[1] / 2 ** 20
            tracemalloc.stop()
            t = time.perf_counter()
            ref = simulate_closed_loop(spec, design, sigma)
            t_np = time.perf_counter() - t
            print(f"{K:>9} {t_co:>11.3f} {1e6 * t_co / K:>14.1f} {t_np:>10.3f} {1e6 * t_np / K:>14.1f} "
                  f"{t_co / t_np:>7.1f} {res.max_abs_difference(ref):>11.2e} {peak:>25.1f}", flush=True)


if __name__ == "__main__":
    main()
