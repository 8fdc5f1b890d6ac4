"""The skeleton shared by the FMI 2.0 and FMI 3.0 ``modelDescription.xml`` writers.

:func:`model_description` writes what both versions have in the same place (the root, ``<CoSimulation>``,
``<LogCategories>``, ``<DefaultExperiment>``, ``<ModelVariables>``, ``<ModelStructure>``);
:mod:`plant_fmu.fmi.fmi2` and :mod:`plant_fmu.fmi.fmi3` give what differs as data (attributes) and as
the two functions that differ in form (one variable's element, the ``ModelStructure``).
"""

from xml.etree import ElementTree as ET

__all__ = ["model_description", "variable_attributes", "range_attributes", "num", "LOG_CATEGORIES"]

LOG_CATEGORIES = ("logStatusWarning", "logStatusDiscard", "logStatusError")


def num(value):
    """An attribute value: ``repr`` of a float (round-trips), ``str`` of anything else."""
    return repr(float(value)) if isinstance(value, float) else str(value)


def range_attributes(variable):
    """``{"min": ..., "max": ...}`` of a variable's declared range (what is declared)."""
    return {k: num(getattr(variable, k)) for k in ("min", "max") if getattr(variable, k) is not None}


def variable_attributes(variable, value_reference, variability):
    """``(attributes, typed)`` of one interface variable, in both versions' order.

    ``attributes``: name, value reference, description, causality, variability, initial (when declared);
    ``typed``: start (not for outputs, calculated parameters or ``initial="calculated"``), min, max.
    """
    v = variable
    attrib = {"name": v.name, "valueReference": str(value_reference), "description": v.description,
              "causality": v.causality, "variability": variability}
    if v.initial is not None:
        attrib["initial"] = v.initial
    typed = {}
    if v.start is not None and v.initial != "calculated" and v.causality not in ("output", "calculatedParameter"):
        typed["start"] = num(v.start)
    typed.update(range_attributes(v))
    return attrib, typed


def model_description(interface, root_attributes, co_simulation, source_files, variable, structure, leading=()):
    """The ``modelDescription.xml`` (bytes) of a native Co-Simulation FMU.

    Parameters
    ----------
    interface : Interface
    root_attributes : dict
        The attributes of ``<fmiModelDescription>``.
    co_simulation : dict
        The attributes of ``<CoSimulation>``.
    source_files : sequence of str or None
        Listed in ``<CoSimulation><SourceFiles>``; None: no ``<SourceFiles>``.
    variable : callable
        ``variable(model_variables, v)`` adds the element(s) of interface variable ``v``.
    structure : callable
        ``structure(interface, root)`` adds the ``<ModelStructure>``.
    leading : sequence of (str, dict)
        Elements (tag, attributes) of ``<ModelVariables>`` before the interface's variables.
    """
    root = ET.Element("fmiModelDescription", root_attributes)
    cs = ET.SubElement(root, "CoSimulation", co_simulation)
    if source_files is not None:
        files = ET.SubElement(cs, "SourceFiles")
        for name in source_files:
            ET.SubElement(files, "File", {"name": name})
    cats = ET.SubElement(root, "LogCategories")
    for name in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", {"name": name})
    start, stop, step = interface.default_experiment
    ET.SubElement(root, "DefaultExperiment", {"startTime": num(start), "stopTime": num(stop), "stepSize": num(step)})
    mv = ET.SubElement(root, "ModelVariables")
    for tag, attrib in leading:
        ET.SubElement(mv, tag, attrib)
    for v in interface.variables:
        variable(mv, v)
    structure(interface, root)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
