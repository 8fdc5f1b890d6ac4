"""What the five platforms' binaries cost at export, in one run.

For each FMU of ``swreg reproduce`` (plant, regulator, switching) and for the whole export that
``reproduce`` runs (``export_fmus``: the three FMUs and ``system.ssp``) it times three ways:

- ``gcc host``: the host C compiler, this machine's binary only (what swreg does without ziglang);
- ``zig host``: ``zig cc``, this machine's binary only (``--platforms host``);
- ``zig all``: ``zig cc``, the five platforms (the default), compiled in parallel processes, with an
  empty export cache (a new design);
- ``zig all cached``: the same FMU again, its binaries found in the export cache (``reproduce`` run again
  on the same spec).

The ways alternate ``--repeat`` times and the table gives medians and the median of the per-round
ratios to ``gcc host``. zig's C runtimes must be built once per machine before (the first export
on a machine pays that once: see the README); the script does one untimed warm-up export first.
With ``--reproduce`` it also times ``reproduce`` end to end, host-only against all platforms.

Usage: python benchmarks/bench_export.py [--repeat 3] [--fmi-version 2] [--reproduce]
"""

import argparse
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path

from cosim.workflows import FMUOptions, export_fmus, reproduce
from plant_fmu import default_spec
from plant_fmu.fmi import native
from plant_fmu.models.plant import build_plant_fmu
from plant_fmu.models.switching import build_switching_fmu
from regulator_fmu import synthesize
from regulator_fmu.models.regulator import build_regulator_fmu

WAYS = {"gcc host": "host", "zig host": "host", "zig all": "all", "zig all cached": "all"}


def _timed(fn, way, out, cache):
    """Seconds of ``fn(out, platforms)`` built the way ``way`` says (export cache in ``cache``)."""
    saved = native.find_cross_compiler
    if way.startswith("gcc"):
        native.find_cross_compiler = lambda: None
    os.environ["SWREG_CACHE_DIR"] = str(cache if way == "zig all cached" else out / "empty-cache")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = time.perf_counter()
            fn(out, WAYS[way])
            return time.perf_counter() - t
    finally:
        native.find_cross_compiler = saved


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--fmi-version", type=int, choices=[2, 3], default=2)
    ap.add_argument("--reproduce", action="store_true", help="also time reproduce end to end")
    args = ap.parse_args()
    if native.find_cross_compiler() is None:
        raise SystemExit("bench_export needs ziglang (pip install ziglang)")
    spec = default_spec()
    design = synthesize(spec)
    v = args.fmi_version
    sigma = spec.experiment.sigma.tolist()
    cases = {
        "plant.fmu": lambda out, p: build_plant_fmu(spec, out / "plant.fmu", fmi_version=v, platforms=p),
        "regulator.fmu": lambda out, p: build_regulator_fmu(design, out / "regulator.fmu", fmi_version=v,
                                                            platforms=p),
        "switching.fmu": lambda out, p: build_switching_fmu(sigma, spec.sampling_time, out / "switching.fmu",
                                                            fmi_version=v, platforms=p),
        "export_fmus (reproduce's export)": lambda out, p: export_fmus(design, spec, out / "fmus", fmi_version=v,
                                                                       platforms=p),
    }
    if args.reproduce:
        cases["reproduce (end to end)"] = lambda out, p: reproduce(out / "r", progress=False,
                                                                   fmu=FMUOptions(fmi_version=v, platforms=p))
    times = {(c, w): [] for c in cases for w in WAYS}
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        os.environ["SWREG_CACHE_DIR"] = str(cache)
        export_fmus(design, spec, Path(tmp) / "warm", fmi_version=v, platforms="all")  # zig's C runtimes, once
        if args.reproduce:
            reproduce(Path(tmp) / "warm-r", progress=False, fmu=FMUOptions(fmi_version=v, platforms="all"))
        for r in range(args.repeat):
            for case, fn in cases.items():
                for way in WAYS:
                    out = Path(tmp) / f"{r}-{len(times[case, way])}-{way.replace(' ', '_')}-{abs(hash(case))}"
                    out.mkdir()
                    times[case, way].append(_timed(fn, way, out, cache))
    print(f"FMI {v}.0, {args.repeat} rounds, {os.cpu_count()} cores; seconds (median) and ratio to gcc host")
    print(f"| {'what':34s} | {'gcc host':>9s} | {'zig host':>9s} | {'zig all (5)':>11s} | {'all/gcc':>7s} "
          f"| {'all - gcc':>9s} | {'all cached':>10s} |")
    print(f"|{'-' * 36}|{'-' * 11}|{'-' * 11}|{'-' * 13}|{'-' * 9}|{'-' * 11}|{'-' * 12}|")
    for case in cases:
        med = {w: statistics.median(times[case, w]) for w in WAYS}
        ratio = statistics.median(a / g for a, g in zip(times[case, "zig all"], times[case, "gcc host"]))
        print(f"| {case:34s} | {med['gcc host']:9.2f} | {med['zig host']:9.2f} | {med['zig all']:11.2f} "
              f"| {ratio:7.2f} | {med['zig all'] - med['gcc host']:+9.2f} | {med['zig all cached']:10.2f} |")


if __name__ == "__main__":
    main()
