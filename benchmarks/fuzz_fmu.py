"""Fuzz swreg's native FMUs under AddressSanitizer and UndefinedBehaviorSanitizer.

Each FMU's ``sources/`` (the C that ships in the FMU) is compiled together with
``benchmarks/fuzz_host.c`` into one executable with ``-fsanitize=address,undefined
-fno-sanitize-recover=all``, which then makes random calls: call sequences in any
state, NaN/inf/huge values on valid and invalid value references, random step sizes,
and serialized FMU states that are bit-flipped, byte-randomized, truncated (half of
them with a valid checksum again, so the field validation is reached).  A crash, a
sanitizer report or an ``fmi*Fatal`` answer is a failure.

Usage::

    python benchmarks/fuzz_fmu.py                       # 1e6 calls over the six FMUs (FMI 2.0 and 3.0)
    python benchmarks/fuzz_fmu.py --calls 20000 --fmu plant.fmu --fmu regulator.fmu

Prints one row per FMU and a total; exits 1 when any run failed, 77 when the
compiler has no sanitizer runtime.
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

HOST = Path(__file__).resolve().with_name("fuzz_host.c")
FLAGS = ["-std=c99", "-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
         "-fno-sanitize-recover=all"]
ENV = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0:exitcode=86", "UBSAN_OPTIONS": "print_stacktrace=1"}


def compiler():
    """The C compiler (``$CC``, else cc or gcc), or None."""
    cc = os.environ.get("CC", "").split()
    return cc or ([shutil.which("cc") or shutil.which("gcc")] if shutil.which("cc") or shutil.which("gcc") else None)


def sanitizers_available(workdir):
    """True when the compiler builds and runs a program under ASan and UBSan."""
    cc = compiler()
    if cc is None:
        return False
    src, exe = Path(workdir) / "probe.c", Path(workdir) / "probe"
    src.write_text("int main(void) { return 0; }\n")
    try:
        built = subprocess.run(cc + FLAGS + ["-o", str(exe), str(src)], capture_output=True, timeout=120)
        return built.returncode == 0 and subprocess.run([str(exe)], capture_output=True, timeout=60).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def build_host(fmu, workdir):
    """Compile ``fuzz_host.c`` with the FMU's sources under the sanitizers; the executable's path."""
    fmu = Path(fmu)
    unzip = Path(workdir) / fmu.stem
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzip)
        xml = z.read("modelDescription.xml").decode()
    fmi3 = 'fmiVersion="3.0"' in xml
    sources = sorted(str(p) for p in (unzip / "sources").glob("*.c"))
    exe = unzip / "fuzz_host"
    cmd = compiler() + FLAGS + (["-DSWREG_FUZZ_FMI3"] if fmi3 else []) + ["-I", str(unzip / "sources"), "-o",
                                                                        str(exe), str(HOST)] + sources + ["-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        raise RuntimeError(f"building the fuzz host for {fmu.name} failed: {r.stderr.strip()[:500]}")
    return exe, "3.0" if fmi3 else "2.0"


def run(exe, calls, seed):
    """One fuzz run: ``(counts dict, crashed, sanitizer reports, stderr excerpt)``."""
    env = {**os.environ, **ENV}
    r = subprocess.run([str(exe), str(calls), str(seed)], capture_output=True, text=True, env=env, timeout=3600)
    reports = len(re.findall(r"ERROR: (Address|Leak)Sanitizer|runtime error:", r.stderr))
    m = re.search(r"calls (\d+) ok (\d+) warning (\d+) discard (\d+) error (\d+) fatal (\d+)", r.stdout)
    counts = dict(zip(("calls", "ok", "warning", "discard", "error", "fatal"), map(int, m.groups()))) if m else {}
    crashed = r.returncode != 0 or not m
    return counts, crashed, reports, r.stderr[-2000:]


def build_default_fmus(workdir):
    """Plant, regulator and switching FMUs of the default example, FMI 2.0 and 3.0."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from plant_fmu import default_spec
    from plant_fmu.models.plant import build_plant_fmu
    from plant_fmu.models.switching import build_switching_fmu
    from regulator_fmu import synthesize
    from regulator_fmu.models.regulator import build_regulator_fmu

    spec = default_spec()
    design = synthesize(spec)
    out = []
    for v in (2, 3):
        d = Path(workdir) / f"fmi{v}"
        d.mkdir()
        out += [build_plant_fmu(spec, d / "plant.fmu", fmi_version=v),
                build_regulator_fmu(design, d / "regulator.fmu", fmi_version=v),
                build_switching_fmu(spec.experiment.sigma, spec.sampling_time, d / "switching.fmu", spec.n_modes,
                                    fmi_version=v)]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=1_000_000, help="calls in all (split over the FMUs and seeds)")
    ap.add_argument("--seeds", type=int, default=2, help="runs per FMU, each with its own seed")
    ap.add_argument("--fmu", action="append", default=[], help="an FMU to fuzz (default: the six example FMUs)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="swreg_fuzz_") as tmp:
        if not sanitizers_available(tmp):
            print("the C compiler has no AddressSanitizer/UBSan runtime; nothing fuzzed")
            return 77
        fmus = [Path(f) for f in args.fmu] or build_default_fmus(tmp)
        per_run = max(1, -(-args.calls // (len(fmus) * args.seeds)))  # rounded up: at least --calls in all
        print(f"{'FMU':<24} {'FMI':>4} {'calls':>9} {'ok':>8} {'warning':>8} {'error':>8} {'fatal':>6} "
              f"{'crashes':>8} {'sanitizer':>9}")
        total = {"calls": 0, "crashes": 0, "reports": 0, "fatal": 0}
        for k, fmu in enumerate(fmus):
            exe, version = build_host(fmu, Path(tmp) / f"h{k}")
            row = {"calls": 0, "ok": 0, "warning": 0, "error": 0, "fatal": 0, "discard": 0}
            crashes = reports = 0
            for seed in range(args.seeds):
                counts, crashed, rep, err = run(exe, per_run, 1000 * k + seed + 1)
                for key in row:
                    row[key] += counts.get(key, 0)
                crashes += crashed
                reports += rep
                if crashed or rep:
                    print(f"--- {fmu.name} seed {seed}: {err}", file=sys.stderr)
            name = f"{fmu.parent.name}/{fmu.name}"
            print(f"{name:<24} {version:>4} {row['calls']:>9} {row['ok']:>8} {row['warning']:>8} {row['error']:>8} "
                  f"{row['fatal']:>6} {crashes:>8} {reports:>9}")
            total["calls"] += row["calls"]
            total["crashes"] += crashes
            total["reports"] += reports
            total["fatal"] += row["fatal"]
        print(f"{'total':<24} {'':>4} {total['calls']:>9} {'':>8} {'':>8} {'':>8} {total['fatal']:>6} "
              f"{total['crashes']:>8} {total['reports']:>9}")
    return 0 if total["crashes"] == total["reports"] == total["fatal"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
