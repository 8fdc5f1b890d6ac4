"""The pythonfmu backend: Python slaves run inside the host by pythonfmu.

The slave module (equations only) and the shared base
(:mod:`plant_fmu.fmi.slave_base`) are copied into the FMU under names
versioned with swreg's version (``swreg_v0_2_0_plant``, ``swreg_v0_2_0_base``),
so FMUs of different swreg versions can share one Python process.  The
interface travels in ``resources/swreg_data.json``, and the ModelStructure
that pythonfmu writes (outputs without dependencies, no InitialUnknowns) is
rewritten from the same declaration as the native backend's.  Building imports
the slave from a temporary copy and removes it from ``sys.modules`` and
``sys.path`` afterwards, so an FMU loaded later in the same process runs the
copy inside the FMU.
"""

import json
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.dom import minidom
from xml.etree import ElementTree as ET

from ..errors import FMUError
from ..files import install
from . import fmi2

__all__ = ["build_pythonfmu_fmu", "module_names"]

BASE = Path(__file__).resolve().with_name("slave_base.py")


def module_names(kind):
    """``(slave module, base module)`` names inside the FMU, versioned with swreg's version."""
    from .. import __version__

    tag = "swreg_v" + __version__.replace(".", "_").replace("-", "_").replace("+", "_")
    return f"{tag}_{kind}", f"{tag}_base"


def _rewrite_model_description(xml_bytes, interface):
    """pythonfmu's modelDescription with the declared ranges and ModelStructure of ``interface``."""
    root = ET.fromstring(xml_bytes)
    svs = root.find("ModelVariables").findall("ScalarVariable")
    names = [sv.get("name") for sv in svs]
    expected = [v.name for v in interface.variables]
    if names != expected:
        raise FMUError(f"pythonfmu wrote the variables {names[:4]}...; expected the declared {expected[:4]}...")
    for sv, var in zip(svs, interface.variables):
        for key, value in fmi2.range_attributes(var).items():
            sv.find(var.type).set(key, value)
    old = root.find("ModelStructure")
    if old is not None:
        root.remove(old)
    fmi2.model_structure(interface, root)
    text = ET.tostring(root, encoding="unicode")
    return minidom.parseString(text).toprettyxml(indent="  ", encoding="UTF-8")


def build_pythonfmu_fmu(model, dest):
    """Build ``model`` with pythonfmu into ``dest`` (checked by the caller); returns the path."""
    try:
        from pythonfmu import FmuBuilder
    except ImportError:
        raise FMUError("the pythonfmu backend needs pythonfmu: pip install pythonfmu") from None

    dest = Path(dest)
    slave_module, base_module = module_names(model.interface.kind)
    saved_path = list(sys.path)
    had = {m: m in sys.modules for m in (slave_module, base_module)}
    with tempfile.TemporaryDirectory(prefix="swreg_fmu_") as tmp:
        tmp = Path(tmp)
        src = tmp / "src"
        src.mkdir()
        script = src / f"{slave_module}.py"
        shutil.copyfile(model.slave_source, script)
        base = src / f"{base_module}.py"
        shutil.copyfile(BASE, base)
        data = src / "swreg_data.json"
        data.write_text(json.dumps({"interface": model.interface.to_dict(), "model": model.slave_data}))
        try:
            built = FmuBuilder.build_FMU(script, dest=tmp / "out", project_files=[base, data],
                                         canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        except Exception as exc:  # noqa: BLE001 - pythonfmu raises plain exceptions of many kinds
            raise FMUError(f"pythonfmu could not build {dest.name}: {exc}") from exc
        finally:
            sys.path[:] = saved_path
            for m, present in had.items():
                if not present:
                    sys.modules.pop(m, None)
        staged = tmp / "staged.fmu"
        with zipfile.ZipFile(built) as zin, zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                payload = zin.read(item.filename)
                if item.filename == "modelDescription.xml":
                    payload = _rewrite_model_description(payload, model.interface)
                zout.writestr(item, payload)
        install(staged, dest)
    return dest
