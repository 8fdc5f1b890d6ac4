"""SSP 1.0 export: the closed loop of switching.fmu, plant.fmu and regulator.fmu as ``system.ssp``.

``system.ssp`` is a zip with ``SystemStructure.ssd`` and the three FMUs under
``resources/``.  Wiring: switching.sigma -> plant.sigma and regulator.sigma,
plant.e[j] -> regulator.e[j], regulator.u[j] -> plant.u[j].  The initial
states are parameter values of the plant and regulator components, and the
default experiment (0 to ``samples * Ts``) carries the step size ``Ts`` in
the Open Simulation Platform annotation that libcosim reads, and the system
carries it in the OpenModelica annotation that OMSimulator's SSP import reads
(a weakly coupled system with the fixed-step master ``oms-ma``).  Both are
vendor annotations, so the document stays valid SSP 1.0.

Every component also gets ``steps_between_samples = 1``: the FMUs then accept
a master step that ends between two samples (they advance at each sample
instant a step reaches and hold their outputs in between), so an importer that
ignores the step size of the SSD still runs the sampled loop exactly, only with
more steps.  OMSimulator v3.0.0's Python API is one: it steps a weakly coupled
system at its 1 ms default.  At the SSD's own step ``Ts`` the parameter changes
nothing; a step of several samples still makes the regulator warn.  The FMUs on
their own keep ``steps_between_samples = 0``: a step off the sample grid is an
error there, so a misconfigured importer stops at once.
"""

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from plant_fmu.errors import FMUError
from plant_fmu.files import atomic_write, check_target
from plant_fmu.fmi.interface import STEPS_BETWEEN_SAMPLES, groups_of

__all__ = ["write_ssp", "SSD_NS", "fmpy_parameter_set"]

SSD_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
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
        pset = ET.SubElement(values, _q("ssv", "ParameterSet"), {"version": "1.0", "name": f"{name}_parameters"})
        params = ET.SubElement(pset, _q("ssv", "Parameters"))
        for pname, value in parameters:
            p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": pname})
            if isinstance(value, int):
                ET.SubElement(p, _q("ssv", "Integer"), {"value": str(value)})
            else:
                ET.SubElement(p, _q("ssv", "Real"), {"value": repr(float(value))})
    return comp


def _connectors(fmu):
    """``[(name, kind, type), ...]`` of an FMU's inputs, outputs and parameters, from its modelDescription."""
    from plant_fmu.fmi.describe import describe_fmu

    return [(v.name, v.causality, "Integer" if v.is_integer else "Real") for v in describe_fmu(fmu).variables.values()
            if v.causality in ("input", "output", "parameter")]


def _openmodelica_annotation(system, step):
    """OMSimulator's vendor annotation of ``system``: a weakly coupled system with its fixed-step master at ``step``.

    OMSimulator (v3.0) reads the system type and step size of an SSP 1.0
    system only from ``ssd:Annotations/ssc:Annotation[@type="org.openmodelica"]
    /oms:Annotations/oms:SimulationInformation``; without it the system has no
    type and the import fails (``[NewSystem] internal error``).  It matches the
    prefixed names (``oms:``, ``ssd:``, ``ssc:``) literally.
    """
    annotations = ET.SubElement(system, _q("ssd", "Annotations"))
    ann = ET.SubElement(annotations, _q("ssc", "Annotation"), {"type": "org.openmodelica"})
    info = ET.SubElement(ET.SubElement(ann, _q("oms", "Annotations")), _q("oms", "SimulationInformation"))
    ET.SubElement(info, _q("oms", "FixedStepMaster"), {"description": "oms-ma", "stepSize": repr(float(step))})


def system_structure(connectors, parameters, stop_time, step, name="swreg_closed_loop"):
    """The ``SystemStructure.ssd`` document as an ElementTree element.

    Parameters
    ----------
    connectors : dict
        Component name (``switching``, ``plant``, ``regulator``) -> ``[(variable, kind, type), ...]``.
    parameters : dict
        Component name -> ``[(parameter, value), ...]``.
    """
    root = ET.Element(_q("ssd", "SystemStructureDescription"), {"version": "1.0", "name": name})
    system = ET.SubElement(root, _q("ssd", "System"), {"name": "closed_loop"})
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for comp in ("switching", "plant", "regulator"):
        _component(elements, comp, f"resources/{comp}.fmu", connectors[comp], parameters.get(comp, []))
    connections = ET.SubElement(system, _q("ssd", "Connections"))

    def connect(a, ac, b, bc):
        ET.SubElement(connections, _q("ssd", "Connection"),
                      {"startElement": a, "startConnector": ac, "endElement": b, "endConnector": bc})

    groups = {comp: groups_of(n for n, _, _ in conns) for comp, conns in connectors.items()}
    connect("switching", "sigma", "plant", "sigma")
    connect("switching", "sigma", "regulator", "sigma")
    for out_comp, in_comp, group in (("plant", "regulator", "e"), ("regulator", "plant", "u")):
        for var in groups[out_comp][group]:
            connect(out_comp, var, in_comp, var)
    _openmodelica_annotation(system, step)
    exp = ET.SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0.0", "stopTime": repr(float(stop_time))})
    annotations = ET.SubElement(exp, _q("ssd", "Annotations"))
    ann = ET.SubElement(annotations, _q("ssc", "Annotation"), {"type": "com.opensimulationplatform"})
    algo = ET.SubElement(ann, _q("osp", "Algorithm"))
    ET.SubElement(algo, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": repr(float(step))})
    return root


def write_ssp(dest, plant_fmu, regulator_fmu, switching_fmu, x0, xg0, xr0, stop_time, step, overwrite=False):
    """Write ``system.ssp`` with the three FMUs and the wiring of the closed loop.

    The connectors come from the FMUs' own modelDescriptions (their declared
    interfaces), so the SSP always matches the FMUs it packs.

    Parameters
    ----------
    dest : path
        The ``.ssp`` file; an existing one is kept unless ``overwrite``.  It is
        written atomically, mode ``0666 & ~umask`` like every file swreg writes.
    plant_fmu, regulator_fmu, switching_fmu : path
        The FMUs to pack (as ``resources/plant.fmu`` etc.).
    x0, xg0, xr0 : sequence of float
        Initial states, written as parameter values.
    stop_time, step : float
        Default experiment.
    """
    dest = check_target(dest, overwrite, suffix=".ssp")
    fmus = {"plant": plant_fmu, "regulator": regulator_fmu, "switching": switching_fmu}
    for path in fmus.values():
        if not Path(path).is_file():
            raise FMUError(f"FMU file {path} does not exist")
    connectors = {comp: _connectors(path) for comp, path in fmus.items()}
    values = {"x0": list(x0), "xg0": list(xg0), "xr0": list(xr0)}
    parameters = {}
    for comp in ("switching", "plant", "regulator"):
        groups = groups_of(n for n, _, _ in connectors[comp])
        parameters[comp] = [(var, float(v)) for g in ("x0", "xg0", "xr0") if g in groups
                            for var, v in zip(groups[g], values[g], strict=True)]
        if STEPS_BETWEEN_SAMPLES in groups:
            parameters[comp].append((STEPS_BETWEEN_SAMPLES, 1))
    root = system_structure(connectors, parameters, stop_time, step)
    ET.indent(root)
    ssd = ET.tostring(root, encoding="UTF-8", xml_declaration=True)

    def write(tmp):
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", ssd)
            for name, path in fmus.items():
                z.write(path, f"resources/{name}.fmu")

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
