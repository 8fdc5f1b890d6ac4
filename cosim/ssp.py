"""SSP 1.0 export: the closed loop of switching.fmu, plant.fmu and regulator.fmu as ``system.ssp``.

``system.ssp`` is a zip with ``SystemStructure.ssd`` and the three FMUs under
``resources/``.  Wiring: switching.sigma -> plant.sigma and regulator.sigma,
plant.e[j] -> regulator.e[j], regulator.u[j] -> plant.u[j].  The initial
states are parameter values of the plant and regulator components, and the
default experiment (0 to ``samples * Ts``) carries the step size ``Ts`` in
the Open Simulation Platform annotation that libcosim reads.
"""

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from plant_fmu.exceptions import FMUError
from plant_fmu.files import atomic_write, check_target

__all__ = ["write_ssp", "SSD_NS", "fmpy_parameter_set"]

SSD_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
for _prefix, _uri in SSD_NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(prefix, tag):
    return f"{{{SSD_NS[prefix]}}}{tag}"


def _component(parent, name, source, connectors, parameters):
    comp = ET.SubElement(parent, _q("ssd", "Component"),
                         {"name": name, "type": "application/x-fmu-sharedlibrary", "source": source})
    conns = ET.SubElement(comp, _q("ssd", "Connectors"))
    for cname, kind, typ in connectors:
        c = ET.SubElement(conns, _q("ssd", "Connector"), {"name": cname, "kind": kind})
        ET.SubElement(c, _q("ssc", typ))
    if parameters:
        bindings = ET.SubElement(comp, _q("ssd", "ParameterBindings"))
        binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
        values = ET.SubElement(binding, _q("ssd", "ParameterValues"))
        pset = ET.SubElement(values, _q("ssv", "ParameterSet"), {"version": "1.0", "name": f"{name}_initial_state"})
        params = ET.SubElement(pset, _q("ssv", "Parameters"))
        for pname, value in parameters:
            p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": pname})
            ET.SubElement(p, _q("ssv", "Real"), {"value": repr(float(value))})
    return comp


def system_structure(m, p, x0, xg0, xr0, stop_time, step, name="swreg_closed_loop"):
    """The ``SystemStructure.ssd`` document as an ElementTree element."""
    root = ET.Element(_q("ssd", "SystemStructureDescription"), {"version": "1.0", "name": name})
    system = ET.SubElement(root, _q("ssd", "System"), {"name": "closed_loop"})
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    _component(elements, "switching", "resources/switching.fmu", [("sigma", "output", "Integer")], [])
    plant_conn = ([(f"u[{j}]", "input", "Real") for j in range(1, m + 1)] + [("sigma", "input", "Integer")]
                  + [(f"{v}[{j}]", "output", "Real") for v in ("e", "y", "r") for j in range(1, p + 1)]
                  + [(f"x0[{j}]", "parameter", "Real") for j in range(1, len(x0) + 1)]
                  + [(f"xg0[{j}]", "parameter", "Real") for j in range(1, len(xg0) + 1)])
    _component(elements, "plant", "resources/plant.fmu", plant_conn,
               [(f"x0[{j + 1}]", v) for j, v in enumerate(x0)] + [(f"xg0[{j + 1}]", v) for j, v in enumerate(xg0)])
    reg_conn = ([(f"e[{j}]", "input", "Real") for j in range(1, p + 1)] + [("sigma", "input", "Integer")]
                + [(f"u[{j}]", "output", "Real") for j in range(1, m + 1)]
                + [(f"xr0[{j}]", "parameter", "Real") for j in range(1, len(xr0) + 1)])
    _component(elements, "regulator", "resources/regulator.fmu", reg_conn,
               [(f"xr0[{j + 1}]", v) for j, v in enumerate(xr0)])
    connections = ET.SubElement(system, _q("ssd", "Connections"))

    def connect(a, ac, b, bc):
        ET.SubElement(connections, _q("ssd", "Connection"),
                      {"startElement": a, "startConnector": ac, "endElement": b, "endConnector": bc})

    connect("switching", "sigma", "plant", "sigma")
    connect("switching", "sigma", "regulator", "sigma")
    for j in range(1, p + 1):
        connect("plant", f"e[{j}]", "regulator", f"e[{j}]")
    for j in range(1, m + 1):
        connect("regulator", f"u[{j}]", "plant", f"u[{j}]")
    exp = ET.SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0.0", "stopTime": repr(float(stop_time))})
    annotations = ET.SubElement(exp, _q("ssd", "Annotations"))
    ann = ET.SubElement(annotations, _q("ssc", "Annotation"), {"type": "com.opensimulationplatform"})
    algo = ET.SubElement(ann, _q("osp", "Algorithm"))
    ET.SubElement(algo, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": repr(float(step))})
    return root


def write_ssp(dest, plant_fmu, regulator_fmu, switching_fmu, m, p, x0, xg0, xr0, stop_time, step,
              overwrite=False):
    """Write ``system.ssp`` with the three FMUs and the wiring of the closed loop.

    Parameters
    ----------
    dest : path
        The ``.ssp`` file; an existing one is kept unless ``overwrite``.  It is
        written atomically, mode ``0666 & ~umask`` like every file swreg writes.
    plant_fmu, regulator_fmu, switching_fmu : path
        The FMUs to pack (as ``resources/plant.fmu`` etc.).
    m, p : int
        Plant inputs and error components.
    x0, xg0, xr0 : sequence of float
        Initial states, written as parameter values.
    stop_time, step : float
        Default experiment.
    """
    dest = check_target(dest, overwrite, suffix=".ssp")
    for path in (plant_fmu, regulator_fmu, switching_fmu):
        if not Path(path).is_file():
            raise FMUError(f"FMU file {path} does not exist")
    root = system_structure(m, p, list(x0), list(xg0), list(xr0), stop_time, step)
    ET.indent(root)
    ssd = ET.tostring(root, encoding="UTF-8", xml_declaration=True)

    def write(tmp):
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", ssd)
            for name, path in (("plant.fmu", plant_fmu), ("regulator.fmu", regulator_fmu),
                               ("switching.fmu", switching_fmu)):
                z.write(path, f"resources/{name}")

    return atomic_write(dest, write, force=overwrite, suffix=".ssp")


def fmpy_parameter_set(mode):
    """A parameter set for ``fmpy.ssp.simulation.simulate_ssp`` that sets ``sigma_when_unset = mode``.

    fmpy's SSP engine starts every connection at zero and moves values only
    after a step, so on its first step the plant and the regulator get
    ``sigma = 0`` (and the regulator ``e = 0``).  With this parameter set they
    use ``mode`` (the first mode of the switching signal) while ``sigma`` is
    0; the fault semantics stay as they are for every other engine.
    """
    from types import SimpleNamespace

    return SimpleNamespace(parameters=[SimpleNamespace(name=f"{c}.sigma_when_unset", value=int(mode))
                                       for c in ("plant", "regulator")])
