"""Synthesis time and peak memory: the worked example, then growing sizes.

Each case runs in a fresh subprocess, so its peak resident memory (ru_maxrss)
and its time are its own.  Times exclude imports; "first" is the first
synthesis in the process, "warm" the median of three more (example only),
"verify" the time of ``verify`` on the design, and "kind" the certificate
kind that certified the loop.  Random systems: ramp references (ng = 2p),
modes near a stable nominal plant (``tests/_systems.random_solvable_spec``),
n = 6 ... 60 and 2 ... 8 modes.  The load average is printed before and
after: the machine may be shared.

Usage: python benchmarks/bench_synthesis.py [--max-seconds S] [--max-n N]
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, resource, sys, time, warnings
sys.path.insert(0, TESTS_DIR)
warnings.simplefilter("ignore")
t0 = time.perf_counter()
from plant_fmu import default_spec
from regulator_fmu import synthesize, verify
from helpers.systems import random_solvable_spec
t_import = time.perf_counter() - t0
case = json.loads(sys.argv[1])
if case["kind"] == "example":
    spec = default_spec()
else:
    spec = random_solvable_spec(case["n"], case["m"], case["p"], case["modes"], seed=case.get("seed", 0))
t = time.perf_counter()
design = synthesize(spec)
first = time.perf_counter() - t
warm = []
for _ in range(case.get("repeat", 0)):
    t = time.perf_counter()
    synthesize(spec)
    warm.append(time.perf_counter() - t)
t = time.perf_counter()
v = verify(spec, design)
t_verify = time.perf_counter() - t
warm.sort()
print(json.dumps({"import_s": t_import, "first_s": first, "warm_s": warm[len(warm) // 2] if warm else None,
                  "verify_s": t_verify, "certified": v.certified, "n_e": spec.n_e, "nr": design.nr,
                  "kind": v.certificate_kind + " (" + v.certificate_source + ")",
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def run(case, timeout):
    code = CHILD.replace("TESTS_DIR", repr(str(ROOT / "tests")))
    try:
        r = subprocess.run([sys.executable, "-c", code, json.dumps(case)], capture_output=True, text=True,
                           timeout=timeout, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"error": f"over {timeout:g} s"}
    if r.returncode != 0:
        return {"error": r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit {r.returncode}"}
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-seconds", type=float, default=600, help="time limit per case")
    ap.add_argument("--max-n", type=int, default=60, help="skip random systems with more plant states")
    args = ap.parse_args()
    cases = [{"kind": "example", "repeat": 3, "label": "worked example (n=6, m=3, p=2, ng=4, 2 modes)"}]
    for n, modes in [(n, k) for n in (6, 12, 24, 40, 60) for k in (2, 4, 8)]:
        cases.append({"kind": "random", "n": n, "m": 3, "p": 2, "modes": modes, "repeat": 0,
                      "label": f"random ramps n={n}, m=3, p=2, ng=4, {modes} modes"})
    print(f"python {sys.version.split()[0]}, one subprocess per case, limit {args.max_seconds:g} s each, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'case':<48} {'first [s]':>10} {'warm [s]':>9} {'verify [s]':>10} {'peak RSS [MB]':>14}  certified  kind")
    for case in cases:
        if case.get("n", 0) > args.max_n:
            continue
        res = run(case, args.max_seconds)
        if "error" in res:
            print(f"{case['label']:<48} {'-':>10} {'-':>9} {'-':>10} {'-':>14}  {res['error']}")
            continue
        warm = f"{res['warm_s']:.3f}" if res["warm_s"] is not None else "-"
        print(f"{case['label']:<48} {res['first_s']:>10.3f} {warm:>9} {res['verify_s']:>10.3f} "
              f"{res['peak_rss_mb']:>14.0f}  {str(res['certified']):<9}  {res['kind']}", flush=True)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
