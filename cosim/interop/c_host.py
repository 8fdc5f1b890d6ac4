"""Support for the C hosts (shipped in ``cosim/interop/host/``): build them, extract the FMUs, write their config.

``swreg_fmi2_host.c`` runs FMI 2.0 FMUs in the exact order (outside the FMI 2.0
calling sequence, relying on swreg's FMUs); ``swreg_fmi3_host.c`` runs FMI 3.0
FMUs in Event Mode (the paper's loop as FMI 3.0 allows).  Both include
``swreg_host.h`` (loading a binary on Windows and POSIX, the config parser) and
build for any platform of :data:`plant_fmu.fmi.platforms.PLATFORMS`: with the
host C compiler for this machine, with ``zig cc`` for the others
(:func:`compile_host`).
"""

import subprocess
import zipfile
from pathlib import Path

import numpy as np

from plant_fmu.errors import FMUError

from plant_fmu.fmi.interface import PLANT_ROLE, REGULATOR_ROLE, groups_of

__all__ = ["write_host_config", "compile_host", "HOST_SOURCE", "HOST3_SOURCE", "HOST_HEADER"]

HOST_SOURCE = Path(__file__).resolve().parent / "host" / "swreg_fmi2_host.c"
HOST3_SOURCE = Path(__file__).resolve().parent / "host" / "swreg_fmi3_host.c"
HOST_HEADER = Path(__file__).resolve().parent / "host" / "swreg_host.h"


def compile_host(source, exe, platform=None):
    """Compile the C host ``source`` into ``exe`` for ``platform`` (an FMI 3.0 tuple; default this machine).

    This machine's platform is built with the host C compiler (``-ldl``), any other with
    ``zig cc`` (Linux against glibc 2.17), as :func:`plant_fmu.fmi.native.find_toolchain`
    decides for the FMUs. Returns ``exe``.

    Raises
    ------
    FMUError
        An unknown platform, no compiler for it, or a failed build (with the compiler's first line).
    """
    from plant_fmu.fmi.native import find_compiler, find_cross_compiler
    from plant_fmu.fmi.platforms import host_platform, parse_platforms

    target = parse_platforms(platform or "host")[0]
    flags = ["-O2", "-Wall", "-Wextra", "-o", str(exe), str(source)]
    if target == host_platform():
        cmd = find_compiler() + flags + (["-ldl"] if target.os == "linux" else [])
    else:
        zig = find_cross_compiler()
        if zig is None:
            raise FMUError(f"building a C host for {target.tuple} needs the cross C toolchain: pip install ziglang")
        cmd = zig + ["-target", target.zig_target] + flags
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        raise FMUError(f"building {Path(source).name} for {target.tuple} failed: "
                       f"{(r.stderr.strip().splitlines() or ['(no output)'])[0]}")
    return Path(exe)


def write_host_config(plant_fmu, regulator_fmu, sigma, workdir, timing=False):
    """Extract both FMUs into ``workdir`` and write ``host.cfg`` for ``swreg_fmi_host``.

    Returns the config path; the host prints ``k e[1] .. e[p]`` per sample
    (with ``timing``: only the last sample, then ``ns_per_sample X``, the
    closed loop's wall time per sample, measured inside the host).
    """
    from plant_fmu.fmi.describe import describe_fmu

    workdir = Path(workdir)
    lines = []
    refs = {}
    for role, path in (("plant", plant_fmu), ("reg", regulator_fmu)):
        md = describe_fmu(path)
        target = workdir / f"{role}_fmu"
        with zipfile.ZipFile(path) as z:
            z.extractall(target)
        vr = dict(md.value_references)
        refs[role] = vr
        lines += [f"{role}_dir {target.resolve()}", f"{role}_id {md.model_identifier}", f"{role}_guid {md.guid}"]
        if role == "plant":
            ts = float(md.step_size)
    groups = {role: groups_of(vr) for role, vr in refs.items()}
    for role, expected in (("plant", PLANT_ROLE), ("reg", REGULATOR_ROLE)):
        missing = [g for g in expected.inputs + expected.outputs if not groups[role].get(g)]
        if missing:
            raise FMUError(f"the {expected.name} FMU does not have swreg's interface: no {', '.join(missing)}")

    def line(key, role, group):
        return f"{key} " + " ".join(str(refs[role][name]) for name in groups[role][group])

    lines += [f"p {len(groups['plant']['e'])}", f"m {len(groups['plant']['u'])}", f"ts {ts!r}",
              line("plant_sigma", "plant", "sigma"), line("plant_e", "plant", "e"), line("plant_u", "plant", "u"),
              line("reg_sigma", "reg", "sigma"), line("reg_e", "reg", "e"), line("reg_u", "reg", "u"),
              "sigma " + " ".join(str(int(s)) for s in np.asarray(sigma))] + (["timing 1"] if timing else [])
    cfg = workdir / "host.cfg"
    cfg.write_text("\n".join(lines) + "\n")
    return cfg
