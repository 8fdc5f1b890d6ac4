"""One reader of an FMU's ``modelDescription.xml``: :func:`describe_fmu` (base layer, no ``cosim`` import).

Every module that has only an FMU file (the master, the CLI, σ parsing, the
SSP writer, the libcosim engine, the C host) reads it here.  The XML is parsed
and validated against the FMI schema by fmpy's ``read_model_description``
(FMI 1.0, 2.0 and 3.0); :func:`describe_fmu` turns the result into a frozen
:class:`FMUDescription` with what swreg needs: the FMI version, the
co-simulation model identifier, the instantiation token, who wrote it, the
variables by name, their indexed groups, the default experiment, the
sampling time ``Ts``, the number of modes and the platforms it has binaries
for.
"""

import os
import zipfile
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path
from types import MappingProxyType

from ..errors import FMUError
from .interface import groups_of

__all__ = ["describe_fmu", "FMUDescription", "FMUVariable", "DefaultExperiment", "written_by_swreg"]

#: the declared types of integer variables (FMI 2.0 ``Integer``, FMI 3.0 ``Int*``/``UInt*``)
INTEGER_TYPES = frozenset(("Integer", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"))


def written_by_swreg(generation_tool, author):
    """True for the ``generationTool`` and ``author`` that swreg writes.

    The native backend writes ``generationTool="swreg <version>"``; the
    pythonfmu backend writes ``generationTool="PythonFMU ..."`` with
    ``author="swreg"``.
    """
    tool = (generation_tool or "").strip()
    return tool.startswith("swreg ") or tool == "swreg" or (tool.startswith("PythonFMU") and
                                                            (author or "").strip() == "swreg")


@dataclass(frozen=True)
class FMUVariable:
    """One variable of an FMU, as its modelDescription declares it.

    Attributes
    ----------
    name : str
    value_reference : int
    type : str
        As declared: ``Real``, ``Integer``, ... (FMI 2.0), ``Float64``, ``Int32``, ... (FMI 3.0).
    causality, variability, initial : str or None
    start, min, max : str or None
        The declared attributes, unparsed.
    """

    name: str
    value_reference: int
    type: str
    causality: str = None
    variability: str = None
    initial: str = None
    start: str = None
    min: str = None
    max: str = None

    @property
    def is_integer(self):
        """True for an integer type of either FMI version."""
        return self.type in INTEGER_TYPES


@dataclass(frozen=True)
class DefaultExperiment:
    """The ``DefaultExperiment`` element (each entry None when not declared)."""

    start_time: float = None
    stop_time: float = None
    tolerance: float = None
    step_size: float = None


@dataclass(frozen=True)
class FMUDescription:
    """What an FMU's modelDescription says, for swreg's readers (see :func:`describe_fmu`).

    Attributes
    ----------
    path : str
        The file it was read from (``"<memory>"`` for a file object).
    fmi_version : str
        ``"1.0"``, ``"2.0"`` or ``"3.0"``.
    model_name, guid, generation_tool, author : str or None
        ``guid`` is FMI 3.0's ``instantiationToken``.
    model_identifier : str or None
        Of the Co-Simulation interface; None when the FMU has none.
    has_event_mode : bool
        FMI 3.0 Co-Simulation ``hasEventMode``.
    variables : Mapping[str, FMUVariable]
        In declaration order.
    default_experiment : DefaultExperiment or None
    platforms : tuple of str
        The ``binaries/<platform>`` folders that hold files.
    has_sources : bool
        The FMU ships a ``sources/`` folder.
    """

    path: str
    fmi_version: str
    model_name: str
    model_identifier: str
    guid: str
    generation_tool: str
    author: str
    has_event_mode: bool
    variables: MappingProxyType
    default_experiment: DefaultExperiment
    platforms: tuple
    has_sources: bool

    @property
    def co_simulation(self):
        """True when the FMU implements Co-Simulation."""
        return self.model_identifier is not None

    @property
    def swreg(self):
        """True when swreg wrote the FMU (either backend): :func:`written_by_swreg`."""
        return written_by_swreg(self.generation_tool, self.author)

    @cached_property
    def value_references(self):
        """``{name: value reference}``."""
        return MappingProxyType({n: v.value_reference for n, v in self.variables.items()})

    @cached_property
    def groups(self):
        """The indexed groups (``{"e": ["e[1]", "e[2]"], "sigma": ["sigma"], ...}``): :func:`groups_of`."""
        return MappingProxyType({k: tuple(v) for k, v in groups_of(self.variables).items()})

    def count(self, prefix):
        """How many of ``prefix[1]``, ``prefix[2]``, ... the FMU has (counting stops at the first gap)."""
        return len(self.groups.get(prefix, ()))

    @property
    def ts(self):
        """The sampling time as the modelDescription states it, or None.

        The start value of the variable ``Ts`` when it declares one; else
        ``DefaultExperiment/stepSize`` (swreg's FMUs compute ``Ts``, a
        calculated parameter without a start value, and write it there).
        """
        var = self.variables.get("Ts")
        ts = _float(var.start) if var is not None else None
        return ts if ts is not None else self.step_size

    @property
    def step_size(self):
        """``DefaultExperiment/stepSize`` as a float, or None."""
        return self.default_experiment.step_size if self.default_experiment is not None else None

    @property
    def n_modes(self):
        """The number of modes ``N``: the declared ``max`` of the integer input ``sigma`` (``1..N``), or None."""
        var = self.variables.get("sigma")
        if var is None or not var.is_integer or var.max is None:
            return None
        try:
            return int(var.max)
        except ValueError:
            return None

    def to_dict(self):
        """A JSON-ready dict (variables as a list in declaration order)."""
        return {"path": self.path, "fmi_version": self.fmi_version, "model_name": self.model_name,
                "model_identifier": self.model_identifier, "guid": self.guid, "generation_tool": self.generation_tool,
                "author": self.author, "swreg": self.swreg, "has_event_mode": self.has_event_mode,
                "variables": [asdict(v) for v in self.variables.values()],
                "default_experiment": None if self.default_experiment is None else asdict(self.default_experiment),
                "ts": self.ts, "n_modes": self.n_modes, "platforms": list(self.platforms),
                "has_sources": self.has_sources}

    def text(self):
        """A few lines for a terminal."""
        groups = ", ".join(f"{g}[{len(v)}]" if v and v[0] != g else g for g, v in self.groups.items())
        lines = [f"{self.path}: FMI {self.fmi_version} {'Co-Simulation' if self.co_simulation else 'FMU'} "
                 f"{self.model_identifier or self.model_name}" + (" (written by swreg)" if self.swreg else ""),
                 f"  generation tool: {self.generation_tool or '-'}; author: {self.author or '-'}",
                 f"  variables: {groups}",
                 f"  Ts: {self.ts if self.ts is not None else '-'}; step size: "
                 f"{self.step_size if self.step_size is not None else '-'}; modes: "
                 f"{self.n_modes if self.n_modes is not None else '-'}",
                 f"  binaries: {', '.join(self.platforms) or 'none'}; sources: {'yes' if self.has_sources else 'no'}"]
        return "\n".join(lines)


def _float(text):
    if text is None:
        return None
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _contents(names):
    """``(platforms, has_sources)`` from the names in the FMU's zip archive."""
    platforms = set()
    for name in names:
        parts = name.split("/")
        if len(parts) >= 3 and parts[0] == "binaries" and parts[1] and parts[-1]:
            platforms.add(parts[1])
    return tuple(sorted(platforms)), any(n.startswith("sources/") and not n.endswith("/") for n in names)


def describe_fmu(fmu):
    """Read an FMU's modelDescription (validated against the FMI schema) without extracting the FMU.

    Parameters
    ----------
    fmu : path or binary file object
        An ``.fmu`` file (or an FMU read into memory, such as one inside an SSP file).

    Returns
    -------
    FMUDescription

    Raises
    ------
    FMUError
        When the file does not exist or is not a readable FMU (one line, with fmpy's reason).
    """
    from fmpy import read_model_description

    is_path = isinstance(fmu, (str, os.PathLike))
    where = str(fmu) if is_path else "<memory>"
    if is_path and not Path(fmu).is_file():
        raise FMUError(f"FMU file {fmu} does not exist")
    try:
        with zipfile.ZipFile(fmu) as z:
            platforms, sources = _contents(z.namelist())
        if not is_path:
            fmu.seek(0)
        md = read_model_description(str(fmu) if is_path else fmu)
    except Exception as exc:  # noqa: BLE001 - zipfile, lxml and fmpy raise many kinds for a bad file
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise FMUError(f"{where} is not a readable FMU: {reason}") from None
    variables = {v.name: FMUVariable(name=v.name, value_reference=int(v.valueReference), type=v.type,
                                     causality=v.causality, variability=v.variability, initial=v.initial,
                                     start=v.start, min=getattr(v, "min", None), max=getattr(v, "max", None))
                 for v in md.modelVariables}
    d = md.defaultExperiment
    experiment = None if d is None else DefaultExperiment(*(_float(x) for x in (d.startTime, d.stopTime,
                                                                                d.tolerance, d.stepSize)))
    cs = md.coSimulation
    return FMUDescription(path=where, fmi_version=md.fmiVersion, model_name=md.modelName,
                          model_identifier=None if cs is None else cs.modelIdentifier, guid=md.guid,
                          generation_tool=md.generationTool, author=md.author,
                          has_event_mode=bool(cs is not None and getattr(cs, "hasEventMode", False)),
                          variables=MappingProxyType(variables), default_experiment=experiment,
                          platforms=platforms, has_sources=sources)
