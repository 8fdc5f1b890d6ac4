"""Support for the C host ``swreg_fmi_host.c`` (shipped in ``cosim/host/``): extract the FMUs, write its config."""

import zipfile
from pathlib import Path

import numpy as np

from plant_fmu.exceptions import FMUError

from .master import indexed_count

__all__ = ["write_host_config", "HOST_SOURCE"]

HOST_SOURCE = Path(__file__).resolve().parent / "host" / "swreg_fmi_host.c"


def write_host_config(plant_fmu, regulator_fmu, sigma, workdir):
    """Extract both FMUs into ``workdir`` and write ``host.cfg`` for ``swreg_fmi_host``.

    Returns the config path; the host prints ``k e[1] .. e[p]`` per sample.
    """
    from fmpy import read_model_description

    workdir = Path(workdir)
    lines = []
    refs = {}
    for role, path in (("plant", plant_fmu), ("reg", regulator_fmu)):
        md = read_model_description(str(path))
        target = workdir / f"{role}_fmu"
        with zipfile.ZipFile(path) as z:
            z.extractall(target)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        refs[role] = vr
        lines += [f"{role}_dir {target.resolve()}", f"{role}_id {md.coSimulation.modelIdentifier}",
                  f"{role}_guid {md.guid}"]
        if role == "plant":
            ts = float(md.defaultExperiment.stepSize)
    p, m = indexed_count(refs["plant"], "e"), indexed_count(refs["plant"], "u")
    try:
        lines += [f"p {p}", f"m {m}", f"ts {ts!r}",
                  f"plant_sigma {refs['plant']['sigma']}",
                  "plant_e " + " ".join(str(refs["plant"][f"e[{j}]"]) for j in range(1, p + 1)),
                  "plant_u " + " ".join(str(refs["plant"][f"u[{j}]"]) for j in range(1, m + 1)),
                  f"reg_sigma {refs['reg']['sigma']}",
                  "reg_e " + " ".join(str(refs["reg"][f"e[{j}]"]) for j in range(1, p + 1)),
                  "reg_u " + " ".join(str(refs["reg"][f"u[{j}]"]) for j in range(1, m + 1)),
                  "sigma " + " ".join(str(int(s)) for s in np.asarray(sigma))]
    except KeyError as exc:
        raise FMUError(f"the FMUs do not have swreg's interface: no variable {exc}") from None
    cfg = workdir / "host.cfg"
    cfg.write_text("\n".join(lines) + "\n")
    return cfg
