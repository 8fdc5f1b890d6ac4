"""Build pythonfmu FMUs with a complete ModelStructure.

pythonfmu writes ``ModelStructure/Outputs`` without dependencies and no
``InitialUnknowns``; :func:`build_fmu` rewrites the structure so that the
FMU passes ``fmpy validate`` and tells importers which inputs each output
depends on.  It also keeps the building process clean: the slave module is
imported from a temporary copy and removed from ``sys.modules`` and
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

from .exceptions import FMUError

__all__ = ["build_fmu", "check_destination"]


def check_destination(dest, overwrite):
    """Return ``dest`` as a Path ending in ``.fmu``; refuse an existing file unless ``overwrite``."""
    dest = Path(dest)
    if dest.suffix != ".fmu":
        raise FMUError(f"FMU file name must end in .fmu; got {dest}")
    if dest.exists() and not overwrite:
        raise FMUError(f"{dest} exists already; not overwriting it")
    if not dest.parent.is_dir():
        raise FMUError(f"folder {dest.parent} does not exist")
    return dest


def _rewrite_structure(xml_bytes, outputs, initial_unknowns):
    root = ET.fromstring(xml_bytes)
    names = [sv.get("name") for sv in root.find("ModelVariables").findall("ScalarVariable")]
    index = {name: k + 1 for k, name in enumerate(names)}
    old = root.find("ModelStructure")
    if old is not None:
        root.remove(old)
    ms = ET.SubElement(root, "ModelStructure")

    def unknowns(tag, table):
        if not table:
            return
        node = ET.SubElement(ms, tag)
        for name, deps in table.items():
            attrib = {"index": str(index[name]), "dependencies": " ".join(str(index[d]) for d in deps)}
            ET.SubElement(node, "Unknown", attrib)

    unknowns("Outputs", outputs)
    unknowns("InitialUnknowns", initial_unknowns)
    text = ET.tostring(root, encoding="unicode")
    return minidom.parseString(text).toprettyxml(indent="  ", encoding="UTF-8")


def build_fmu(slave_file, data, data_name, dest, outputs, initial_unknowns, overwrite=False):
    """Build an FMU from a slave script and its data resource.

    Parameters
    ----------
    slave_file : path
        The self-contained slave module (its stem names the module inside the FMU).
    data : dict
        JSON-able data written to the resource ``data_name``.
    dest : path
        The ``.fmu`` file to write.
    outputs, initial_unknowns : dict
        Variable name -> names of the variables it depends on, for
        ``ModelStructure/Outputs`` and ``ModelStructure/InitialUnknowns``.
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    pathlib.Path
    """
    from pythonfmu import FmuBuilder

    dest = check_destination(dest, overwrite)
    slave_file = Path(slave_file)
    module = slave_file.stem
    saved_path = list(sys.path)
    had_module = module in sys.modules
    with tempfile.TemporaryDirectory(prefix="swreg_fmu_") as tmp:
        tmp = Path(tmp)
        src = tmp / "src"
        src.mkdir()
        script = src / slave_file.name
        shutil.copy2(slave_file, script)
        (src / data_name).write_text(json.dumps(data))
        try:
            built = FmuBuilder.build_FMU(script, dest=tmp / "out", project_files=[src / data_name],
                                         canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        except Exception as exc:  # noqa: BLE001 - pythonfmu raises plain exceptions of many kinds
            raise FMUError(f"pythonfmu could not build {dest.name}: {exc}") from exc
        finally:
            sys.path[:] = saved_path
            if not had_module:
                sys.modules.pop(module, None)
        staged = tmp / "staged.fmu"
        with zipfile.ZipFile(built) as zin, zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                payload = zin.read(item.filename)
                if item.filename == "modelDescription.xml":
                    payload = _rewrite_structure(payload, outputs, initial_unknowns)
                zout.writestr(item, payload)
        shutil.move(str(staged), dest)  # a rename when on the same file system
    return dest
