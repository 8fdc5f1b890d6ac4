"""FMI 2.0 specifics: the modelDescription.xml of an :class:`Interface`, and the ModelStructure rewrite."""

from xml.etree import ElementTree as ET

__all__ = ["model_description_xml", "model_structure", "range_attributes", "LOG_CATEGORIES", "BINARY_DIR", "HEADERS",
           "GLUE", "FMI_VERSION"]

FMI_VERSION = "2.0"
LOG_CATEGORIES = ("logStatusWarning", "logStatusDiscard", "logStatusError")
BINARY_DIR = "linux64"
HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
GLUE = "fmi2_glue.c"


def _num(value):
    return repr(float(value)) if isinstance(value, float) else str(value)


def range_attributes(variable):
    """``{"min": ..., "max": ...}`` of a variable's declared range (what is declared)."""
    return {k: _num(getattr(variable, k)) for k in ("min", "max") if getattr(variable, k) is not None}


def model_structure(interface, parent=None):
    """The ``ModelStructure`` element (Outputs and InitialUnknowns, 1-based indices, sorted)."""
    index = {v.name: k + 1 for k, v in enumerate(interface.variables)}
    ms = ET.Element("ModelStructure") if parent is None else ET.SubElement(parent, "ModelStructure")
    for tag, table in (("Outputs", interface.outputs), ("InitialUnknowns", interface.initial_unknowns)):
        if not table:
            continue
        node = ET.SubElement(ms, tag)
        for name in sorted(table, key=index.get):
            deps = sorted(index[d] for d in table[name])
            ET.SubElement(node, "Unknown", {"index": str(index[name]), "dependencies": " ".join(map(str, deps))})
    return ms


def model_description_xml(interface, guid, model_identifier, source_files, generation_tool):
    """The FMI 2.0 Co-Simulation ``modelDescription.xml`` (bytes) of a native FMU.

    Parameters
    ----------
    interface : Interface
    guid : str
    model_identifier : str
    source_files : sequence of str
        The C files listed in ``<SourceFiles>`` (relative to ``sources/``).
    generation_tool : str
    """
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": interface.model_name, "guid": guid,
        "description": interface.description, "generationTool": generation_tool,
        "variableNamingConvention": "structured", "numberOfEventIndicators": "0"})
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model_identifier, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "false",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "false"})
    files = ET.SubElement(cs, "SourceFiles")
    for name in source_files:
        ET.SubElement(files, "File", {"name": name})
    cats = ET.SubElement(root, "LogCategories")
    for name in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", {"name": name})
    start, stop, step = interface.default_experiment
    ET.SubElement(root, "DefaultExperiment", {"startTime": _num(start), "stopTime": _num(stop),
                                              "stepSize": _num(step)})
    mv = ET.SubElement(root, "ModelVariables")
    for v in interface.variables:
        attrib = {"name": v.name, "valueReference": str(v.vr), "description": v.description,
                  "causality": v.causality, "variability": v.variability}
        if v.initial is not None:
            attrib["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", attrib)
        typ = {}
        if v.start is not None and v.initial != "calculated" and v.causality not in ("output",
                                                                                     "calculatedParameter"):
            typ["start"] = _num(v.start)
        typ.update(range_attributes(v))
        ET.SubElement(sv, v.type, typ)
    model_structure(interface, root)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
