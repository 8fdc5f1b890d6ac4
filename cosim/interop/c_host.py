"""Support for the C hosts (shipped in ``cosim/host/``): extract the FMUs, write their config.

``swreg_fmi_host.c`` runs FMI 2.0 FMUs in the exact order (outside the FMI 2.0
calling sequence, relying on swreg's FMUs); ``swreg_fmi3_host.c`` runs FMI 3.0
FMUs in Event Mode (the paper's loop as FMI 3.0 allows).  Both read the same
config.
"""

import zipfile
from pathlib import Path

import numpy as np

from plant_fmu.errors import FMUError

from plant_fmu.fmi.interface import PLANT_ROLE, REGULATOR_ROLE, groups_of

__all__ = ["write_host_config", "HOST_SOURCE", "HOST3_SOURCE"]

HOST_SOURCE = Path(__file__).resolve().parent / "host" / "swreg_fmi2_host.c"
HOST3_SOURCE = Path(__file__).resolve().parent / "host" / "swreg_fmi3_host.c"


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
