"""Campaign throughput: closed-loop samples per second and peak memory of ``run_campaign`` on the worked
example, in-process and on a Dask LocalCluster of 1 and 2 workers, for 10^5 and 10^6 runs x 100 samples.

Usage: python benchmarks/bench_campaign.py [--runs 100000 1000000] [--samples 100] [--repeat 3]

Each configuration runs in a fresh Python process (so peak memory is its own); the table gives the median
over ``--repeat`` runs.  "samples/s" counts the simulation and metrics (the chunks' work, from the first chunk
submitted to the last result gathered); "samples per CPU-s" divides by the CPU time of the chunks' threads
(what the engine costs, whatever the machine's load); "wall" adds cluster start-up and the summary.  The worst-case search and
the FMU replay are off (they cost about a second whatever R is).  Peak memory is the largest resident set of the
process plus its worker processes, sampled every 50 ms; "baseline" is the process before the campaign (imports).
Prints a markdown table.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

CONFIGS = (("in-process", None), ("--workers 1", 1), ("--workers 2", 2))


def _rss_tree():
    import psutil

    me = psutil.Process()
    total = 0
    for proc in [me] + me.children(recursive=True):
        try:
            total += proc.memory_info().rss
        except psutil.Error:
            pass
    return total


def one(design_path, runs, samples, workers):
    """Run one campaign; print a JSON line with the timings and memory."""
    from cosim.campaign import run_campaign
    from plant_fmu import default_spec
    from regulator_fmu import load_design

    spec, design = default_spec(), load_design(design_path)
    if workers is not None:
        import dask.distributed  # noqa: F401 - import before the baseline is taken
    try:
        import psutil  # noqa: F401
        have_psutil = True
    except ImportError:
        have_psutil = False
    baseline = _rss_tree() if have_psutil else 0
    peak = [baseline]
    stop = threading.Event()

    def watch():
        while not stop.wait(0.05):
            peak[0] = max(peak[0], _rss_tree())

    watcher = threading.Thread(target=watch, daemon=True) if have_psutil else None
    if watcher:
        watcher.start()
    t = time.perf_counter()
    res = run_campaign(spec, design, runs=runs, samples=samples, signal="iid", seed=1, replay=False,
                       search_iterations=0, workers=workers)
    wall = time.perf_counter() - t
    stop.set()
    if watcher:
        watcher.join()
        peak[0] = max(peak[0], _rss_tree())
    print(json.dumps({"seconds": res.execution["seconds"], "cpu": res.execution["cpu_seconds"], "wall": wall, "peak_rss": peak[0], "baseline": baseline,
                      "peak_max": res.summary["peak_abs_error_max"]}))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--one", nargs=4, metavar=("DESIGN", "RUNS", "SAMPLES", "WORKERS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        d, r, k, w = args.one
        one(d, int(r), int(k), None if w == "none" else int(w))
        return
    import numpy as np

    from plant_fmu import default_spec
    from regulator_fmu import synthesize

    with tempfile.TemporaryDirectory() as tmp:
        design_path = Path(tmp) / "design.json"
        synthesize(default_spec()).save(design_path)
        load = os.getloadavg()
        print(f"python {sys.version.split()[0]}, numpy {np.__version__}, {os.cpu_count()} cores, load average "
              f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} at start; worked example (d = 20 loop states), "
              f"iid signal, {args.samples} samples per run, median of {args.repeat}\n")
        print("| runs | mode | samples/s (median) | min..max | samples per CPU-s | wall [s] | peak memory [MB] | "
              "baseline [MB] |")
        print("|---:|---|---:|---:|---:|---:|---:|---:|")
        results = {}
        for runs in args.runs:
            for label, workers in CONFIGS:
                got = []
                for _ in range(args.repeat):
                    r = subprocess.run([sys.executable, __file__, "--one", str(design_path), str(runs),
                                        str(args.samples), "none" if workers is None else str(workers)],
                                       capture_output=True, text=True, timeout=3600)
                    if r.returncode != 0:
                        sys.exit(f"benchmark run failed: {r.stderr.strip().splitlines()[-1:]}")
                    got.append(json.loads(r.stdout.strip().splitlines()[-1]))
                rates = [runs * args.samples / g["seconds"] for g in got]
                peaks = {g["peak_max"] for g in got}
                results[(runs, label)] = peaks
                print(f"| {runs:.0e} | {label} | {statistics.median(rates) / 1e6:.2f}·10⁶ | "
                      f"{min(rates) / 1e6:.2f}..{max(rates) / 1e6:.2f}·10⁶ | "
                      f"{statistics.median(runs * args.samples / g['cpu'] for g in got) / 1e6:.2f}·10⁶ | "
                      f"{statistics.median(g['wall'] for g in got):.2f} | "
                      f"{max(g['peak_rss'] for g in got) / 2 ** 20:.0f} | "
                      f"{statistics.median(g['baseline'] for g in got) / 2 ** 20:.0f} |", flush=True)
        load = os.getloadavg()
        print(f"\nload average at the end {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}")
        for runs in args.runs:
            same = len(set().union(*(results[(runs, label)] for label, _ in CONFIGS))) == 1
            print(f"{runs:.0e} runs: peak |e| max identical in every mode: {same}")


if __name__ == "__main__":
    main()
