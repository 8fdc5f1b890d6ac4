"""FMI 2.0 specifics: the modelDescription.xml of an :class:`Interface`, and the ModelStructure rewrite."""

from xml.etree import ElementTree as ET

from .xml_writer import LOG_CATEGORIES, model_description, range_attributes, variable_attributes

__all__ = ["model_description_xml", "model_structure", "range_attributes", "LOG_CATEGORIES", "BINARY_DIR", "HEADERS",
           "GLUE", "FMI_VERSION"]

FMI_VERSION = "2.0"
BINARY_DIR = "linux64"
HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
GLUE = "fmi2_glue.c"

#: the capability flags of ``<CoSimulation>``, all as the glue implements them
CAPABILITIES = {
    "needsExecutionTool": "false", "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
    "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
    "canNotUseMemoryManagementFunctions": "false", "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
    "providesDirectionalDerivative": "false"}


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
    root = {"fmiVersion": FMI_VERSION, "modelName": interface.model_name, "guid": guid,
            "description": interface.description, "generationTool": generation_tool,
            "variableNamingConvention": "structured", "numberOfEventIndicators": "0"}
    return model_description(interface, root, {"modelIdentifier": model_identifier, **CAPABILITIES}, source_files,
                             _variable, model_structure)


def _variable(mv, v):
    """A ``<ScalarVariable>`` with its type element (start, min, max on the type element)."""
    attrib, typed = variable_attributes(v, v.vr, v.variability)
    ET.SubElement(ET.SubElement(mv, "ScalarVariable", attrib), v.type, typed)
