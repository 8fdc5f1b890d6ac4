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

from .xml_writer import LOG_CATEGORIES, model_description, num, variable_attributes

__all__ = ["model_description_xml", "model_structure", "LOG_CATEGORIES", "BINARY_DIR", "HEADERS", "GLUE",
           "FMI_VERSION", "TYPE_NAMES", "time_value_reference", "value_reference", "variability"]

FMI_VERSION = "3.0"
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

    The parameters of :func:`plant_fmu.fmi.fmi2.model_description_xml`: ``guid`` is written as the
    ``instantiationToken``; ``source_files`` is unused (FMI 3.0 lists them in ``sources/buildDescription.xml``).
    """
    del source_files
    root = {"fmiVersion": FMI_VERSION, "modelName": interface.model_name, "instantiationToken": guid,
            "description": interface.description, "generationTool": generation_tool,
            "variableNamingConvention": "structured"}
    co_simulation = {"modelIdentifier": model_identifier, **CAPABILITIES,
                     "fixedInternalStepSize": num(float(interface.default_experiment[2]))}
    time = {"name": "time", "valueReference": str(time_value_reference(interface)), "causality": "independent",
            "variability": "continuous", "description": "simulation time"}
    return model_description(interface, root, co_simulation, None, _variable, model_structure,
                             leading=[("Float64", time)])


def _variable(mv, v):
    """A ``<Float64>`` or ``<Int32>`` element with every attribute on it."""
    attrib, typed = variable_attributes(v, value_reference(v), variability(v))
    ET.SubElement(mv, TYPE_NAMES[v.type], {**attrib, **typed})
