"""Cost per closed-loop sample: the FMI 3.0 Event Mode loop against the FMI 2.0 loop (and both Jacobi loops).

The same design, exported as native FMI 2.0 and FMI 3.0 FMUs, co-simulated by
``cosim.master.cosimulate`` for K samples of the worked example's signal
repeated; each configuration is run ``--repeat`` times in an interleaved
order, and the table gives the median time per sample, its ratio to the
FMI 2.0 exact loop and the largest deviation from the numpy loop (or from the
Jacobi transfer model).  The machine is shared: read the medians and the ratios.

Usage: python benchmarks/bench_fmi3.py [--samples 100000] [--repeat 5]
"""

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cosim import simulate_closed_loop
from cosim.master import cosimulate
from cosim.reference.couplings import jacobi_transfer_model
from plant_fmu import default_spec
from plant_fmu.models.plant import build_plant_fmu
from regulator_fmu import synthesize
from regulator_fmu.models.regulator import build_regulator_fmu

CONFIGS = (("FMI 2.0, exact (set sigma, get e, set e, get u, set u, step)", 2, "exact", "numpy"),
           ("FMI 3.0, exact in Event Mode (+ enter Event/Step Mode, update)", 3, "exact", "numpy"),
           ("FMI 2.0, jacobi (get all, set all, step)", 2, "jacobi", "jacobi model"),
           ("FMI 3.0, jacobi in Step Mode (eventModeUsed = false)", 3, "jacobi", "jacobi model"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    spec = default_spec()
    design = synthesize(spec)
    K = args.samples
    sigma = np.resize(spec.experiment.sigma, K)
    refs = {"numpy": simulate_closed_loop(spec, design, sigma),
            "jacobi model": jacobi_transfer_model(spec, design, sigma)}
    with tempfile.TemporaryDirectory() as tmp:
        fmus = {}
        for v in (2, 3):
            d = Path(tmp) / f"fmi{v}"
            d.mkdir()
            fmus[v] = (build_plant_fmu(spec, d / "plant.fmu", fmi_version=v),
                       build_regulator_fmu(design, d / "regulator.fmu", fmi_version=v))
        for _, v, coupling, _ in CONFIGS:  # warm-up: load the libraries once
            cosimulate(*fmus[v], sigma[:10], progress=False, coupling=coupling)
        times = {c: [] for c in CONFIGS}
        dev = {}
        for _ in range(args.repeat):
            for c in CONFIGS:
                _, v, coupling, ref = c
                t = time.perf_counter()
                res = cosimulate(*fmus[v], sigma, progress=False, coupling=coupling)
                times[c].append(time.perf_counter() - t)
                dev[c] = res.max_abs_difference(refs[ref])
    base = statistics.median(times[CONFIGS[0]]) / K
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}; worked example (n=6, nr=10, p=2, m=3), "
          f"{K} samples, paper's sigma repeated, median of {args.repeat} interleaved runs\n")
    print("| loop | FMI calls per sample | median per sample [µs] | min [µs] | ratio to FMI 2.0 exact | "
          "max deviation | from |")
    print("|---|---|---|---|---|---|---|")
    calls = {(2, "exact"): 8, (3, "exact"): 14, (2, "jacobi"): 8, (3, "jacobi"): 8}
    for c in CONFIGS:
        name, v, coupling, ref = c
        med = statistics.median(times[c]) / K
        print(f"| {name} | {calls[(v, coupling)]} | {1e6 * med:.2f} | {1e6 * min(times[c]) / K:.2f} | "
              f"{med / base:.2f} | {dev[c]:.1e} | {ref} |")


if __name__ == "__main__":
    main()
