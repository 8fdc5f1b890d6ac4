"""FMI 3.0 specifics: the modelDescription.xml of an :class:`Interface` (Co-Simulation with Event Mode).

The counterpart of :mod:`plant_fmu.fmi.fmi2` for the native backend's FMI 3.0
glue (``c/fmi3_glue.c``).  Differences from FMI 2.0 that show here:

- types are ``Float64`` / ``Int32`` elements with the attributes on the element;
- exactly one ``independent`` variable, ``time``, first in ``ModelVariables``;
- value references are the variables' 1-based positions in ``ModelVariables``
  (``time`` is 1, the interface's variable ``vr`` is ``vr + 2``), so the
  ``dependencies`` of ``<Output>`` and ``<InitialUnknown>`` (value references)
  read the same as FMI 2.0's 1-based indices, as some importers read them;
- sample-held ``Float64`` outputs declared ``discrete`` in the interface are
  written ``continuous``: FMI 3.0.2 (common schema, ``variability``) says of a
  discrete variable "If Event Mode is used, the value of the variable may only
  change in Event Mode", and they change at every ``fmi3DoStep``; ``Int32``
  outputs stay discrete and change in Event Mode only (the glue holds them and
  answers ``eventHandlingNeeded``);
- the source files are described by ``sources/buildDescription.xml`` only;
- ``<CoSimulation hasEventMode="true">`` with every capability declared as it is:
  no early return, no intermediate update, no Clocks, no derivatives.

σ's sample instants are *not* modelled as an FMI 3.0 Clock: see the README
("FMI 3.0") for the reasons.
"""

from xml.etree import ElementTree as ET

__all__ = ["model_description_xml", "model_structure", "LOG_CATEGORIES", "BINARY_DIR", "HEADERS", "GLUE",
           "FMI_VERSION", "TYPE_NAMES", "time_value_reference", "value_reference", "variability"]

FMI_VERSION = "3.0"
LOG_CATEGORIES = ("logStatusWarning", "logStatusDiscard", "logStatusError")
BINARY_DIR = "x86_64-linux"
HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
GLUE = "fmi3_glue.c"
TYPE_NAMES = {"Real": "Float64", "Integer": "Int32"}

#: capability flags of ``<CoSimulation>``, all as the glue implements them
CAPABILITIES = {
    "needsExecutionTool": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
    "canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
    "providesDirectionalDerivatives": "false", "providesAdjointDerivatives": "false",
    "providesPerElementDependencies": "false",
    "canHandleVariableCommunicationStepSize": "true", "maxOutputDerivativeOrder": "0",
    "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
    "canReturnEarlyAfterIntermediateUpdate": "false", "hasEventMode": "true",
    "providesEvaluateDiscreteStates": "false",
}


def _num(value):
    return repr(float(value)) if isinstance(value, float) else str(value)


#: the value reference of ``time`` and the offset of the interface's value references (positions, 1-based)
TIME_VR = 1
VR_OFFSET = 2


def time_value_reference(interface):
    """The value reference of the independent variable ``time``: 1, its position in ``ModelVariables``."""
    del interface
    return TIME_VR


def value_reference(variable):
    """The FMI 3.0 value reference of an interface variable: its 1-based position in ``ModelVariables``."""
    return variable.vr + VR_OFFSET


def variability(variable):
    """The FMI 3.0 variability: sample-held ``Float64`` outputs are ``continuous`` (see the module docstring)."""
    if variable.causality == "output" and variable.type == "Real" and variable.variability == "discrete":
        return "continuous"
    return variable.variability


def model_structure(interface, parent=None):
    """The ``ModelStructure`` element: ``<Output>`` then ``<InitialUnknown>``, by value reference."""
    ms = ET.Element("ModelStructure") if parent is None else ET.SubElement(parent, "ModelStructure")
    for tag, table in (("Output", interface.outputs), ("InitialUnknown", interface.initial_unknowns)):
        for name in sorted(table, key=lambda n: interface[n].vr):
            deps = sorted(value_reference(interface[d]) for d in table[name])
            ET.SubElement(ms, tag, {"valueReference": str(value_reference(interface[name])),
                                    "dependencies": " ".join(map(str, deps))})
    return ms


def model_description_xml(interface, guid, model_identifier, source_files, generation_tool):
    """The FMI 3.0 Co-Simulation ``modelDescription.xml`` (bytes) of a native FMU.

    Parameters
    ----------
    interface : Interface
    guid : str
        The ``instantiationToken``.
    model_identifier : str
    source_files : sequence of str
        Unused (FMI 3.0 lists them in ``sources/buildDescription.xml``); kept for the
        signature shared with :func:`plant_fmu.fmi.fmi2.model_description_xml`.
    generation_tool : str
    """
    del source_files
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": FMI_VERSION, "modelName": interface.model_name, "instantiationToken": guid,
        "description": interface.description, "generationTool": generation_tool,
        "variableNamingConvention": "structured"})
    ET.SubElement(root, "CoSimulation", {"modelIdentifier": model_identifier, **CAPABILITIES,
                                         "fixedInternalStepSize": _num(float(interface.default_experiment[2]))})
    cats = ET.SubElement(root, "LogCategories")
    for name in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", {"name": name})
    start, stop, step = interface.default_experiment
    ET.SubElement(root, "DefaultExperiment", {"startTime": _num(start), "stopTime": _num(stop),
                                              "stepSize": _num(step)})
    mv = ET.SubElement(root, "ModelVariables")
    ET.SubElement(mv, "Float64", {"name": "time", "valueReference": str(time_value_reference(interface)),
                                  "causality": "independent", "variability": "continuous",
                                  "description": "simulation time"})
    for v in interface.variables:
        attrib = {"name": v.name, "valueReference": str(value_reference(v)), "description": v.description,
                  "causality": v.causality, "variability": variability(v)}
        if v.initial is not None:
            attrib["initial"] = v.initial
        if v.start is not None and v.initial != "calculated" and v.causality not in ("output", "calculatedParameter"):
            attrib["start"] = _num(v.start)
        attrib.update({k: _num(getattr(v, k)) for k in ("min", "max") if getattr(v, k) is not None})
        ET.SubElement(mv, TYPE_NAMES[v.type], attrib)
    model_structure(interface, root)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
