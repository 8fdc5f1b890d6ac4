"""FMU instances for the master: one neutral base, one sibling class per FMI version (same verbs).

:class:`Instance` does what does not depend on the FMI version: it reads the
FMU's description (:func:`plant_fmu.fmi.describe.describe_fmu`), extracts the
FMU, keeps the value references by name and the FMU's log, checks an
interface, and frees everything in :meth:`Instance.close` (also as a context
manager, on error too).  :class:`FMI2Instance` and :class:`FMI3Instance` add
instantiation and the version's names of the same verbs (``get_real`` is
``fmi2GetReal`` or ``fmi3GetFloat64``), so that callers never test the FMI
version: they pick the class from :data:`INSTANCES` (:func:`instance_class`).
``fmu`` is fmpy's ``FMU2Slave`` / ``FMU3Slave`` for the calls a caller wants
to make directly.
"""

import os
import shutil
from pathlib import Path

from plant_fmu.errors import FMUError, SimulationError
from plant_fmu.fmi.describe import describe_fmu

__all__ = ["Instance", "FMI2Instance", "FMI3Instance", "INSTANCES", "instance_class", "FMUInstance"]

_LABELS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


def _label(status):
    return _LABELS[status] if 0 <= status < len(_LABELS) else str(status)


class Instance:
    """One co-simulation FMU instance: the version-independent part (use a sibling class).

    Parameters
    ----------
    path : path
        The ``.fmu`` file.
    name : str
        The instance name (also the FMU's name in messages).
    call_logger : callable, optional
        fmpy's ``fmiCallLogger``: called with a line for every FMI call made through ``fmu``.
    description : FMUDescription, optional
        The FMU's description when the caller has read it already.

    Attributes
    ----------
    fmu : fmpy.fmi2.FMU2Slave or fmpy.fmi3.FMU3Slave
        After :meth:`open`.
    description : FMUDescription
    vr, causality, types : dict
        Value reference, causality and declared type by variable name.
    log : list of (str, str)
        The FMU's log messages as ``(status, message)``.
    event_mode : bool
        Instantiated with Event Mode (FMI 3.0 ``eventModeUsed``).

    Examples
    --------
    >>> with FMI2Instance("plant.fmu", "plant").open() as inst:  # doctest: +SKIP
    ...     inst.initialize(0.0, {"x0[1]": 1.0})
    ...     e = inst.get_real(inst.groups["e"])
    """

    #: the ``fmiVersion`` this class runs (set by the siblings)
    fmi_version = None

    def __init__(self, path, name, call_logger=None, description=None):
        self.path = Path(path)
        self.name = name
        self.call_logger = call_logger
        self.description = description
        self.fmu = None
        self.unzipdir = None
        self.vr, self.causality, self.types = {}, {}, {}
        self.log = []
        self.event_mode = False
        self._callbacks = None
        self._instantiated = False
        self._initialized = False

    def __repr__(self):
        return f"{type(self).__name__}({str(self.path)!r}, {self.name!r})"

    # -- life cycle ---------------------------------------------------------------------------------------------

    def open(self, event_mode=False):
        """Read the description, extract and instantiate (logging on); returns ``self``.

        ``event_mode``: instantiate for Event Mode (FMI 3.0 ``eventModeUsed``; FMI 2.0 has none).
        On any error the extracted folder is removed before the error propagates.
        """
        from fmpy import extract

        d = self.description = self.description if self.description is not None else describe_fmu(self.path)
        if d.fmi_version != self.fmi_version or not d.co_simulation:
            raise FMUError(f"{self.path} is not an FMI {self.fmi_version} co-simulation FMU")
        if event_mode and not d.has_event_mode:
            raise SimulationError(f"{self.path.name} has no Event Mode (hasEventMode is false); "
                                  "use coupling='jacobi'")
        self.vr = dict(d.value_references)
        self.causality = {n: v.causality for n, v in d.variables.items()}
        self.types = {n: v.type for n, v in d.variables.items()}
        cwd = os.getcwd()
        try:
            self.unzipdir = extract(str(self.path))
            self._instantiate(bool(event_mode))
        except BaseException as exc:
            os.chdir(cwd)  # fmpy stays in the library's folder when the library does not load
            self.close()
            if not isinstance(exc, Exception):
                raise
            log = f" ({self.messages()})" if self.messages() else ""
            raise FMUError(f"{self.path.name} cannot be instantiated: {' '.join(str(exc).split())}{log}") from None
        self.event_mode = bool(event_mode)
        self._instantiated = True
        return self

    def enter_initialization(self, start_time=0.0, parameters=None):
        """Enter Initialization Mode at ``start_time`` and set Real ``parameters`` (name -> value)."""
        self._enter_initialization(float(start_time))
        self._initialized = True
        if parameters:
            names = list(parameters)
            self.set_real(names, [float(parameters[n]) for n in names])
        return self

    def exit_initialization(self):
        """Leave Initialization Mode (FMI 3.0: into Event Mode or Step Mode, per ``event_mode``)."""
        self.fmu.exitInitializationMode()
        return self

    def initialize(self, start_time=0.0, parameters=None):
        """:meth:`enter_initialization` with ``parameters``, then :meth:`exit_initialization`."""
        return self.enter_initialization(start_time, parameters).exit_initialization()

    def close(self):
        """Terminate, free the instance and remove the extracted folder (each only when it was done; never raises)."""
        try:
            if self._initialized:
                self.fmu.terminate()
        except Exception:  # noqa: BLE001 - freeing must go on
            pass
        try:
            if self._instantiated:
                self.fmu.freeInstance()
        except Exception:  # noqa: BLE001
            pass
        self._instantiated = self._initialized = False
        if self.unzipdir:
            shutil.rmtree(self.unzipdir, ignore_errors=True)
            self.unzipdir = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # -- the version's calls under one name (the siblings define them) -------------------------------------------

    def _instantiate(self, event_mode):
        raise NotImplementedError

    def _enter_initialization(self, start_time):
        raise NotImplementedError

    def get_real(self, names):
        """The Real (FMI 3.0: Float64) values of the variables ``names``, as a list."""
        raise NotImplementedError

    def set_real(self, names, values):
        """Set Real (FMI 3.0: Float64) variables."""
        raise NotImplementedError

    def get_int(self, names):
        """The Integer (FMI 3.0: Int32) values of the variables ``names``, as a list."""
        raise NotImplementedError

    def set_int(self, names, values):
        """Set Integer (FMI 3.0: Int32) variables."""
        raise NotImplementedError

    def do_step(self, t, h):
        """One communication step from ``t`` by ``h`` (FMI 3.0: in Step Mode)."""
        raise NotImplementedError

    # -- variables and interface ---------------------------------------------------------------------------------

    def refs(self, names):
        """The value references of ``names``; a one-line error naming the missing ones."""
        missing = [n for n in names if n not in self.vr]
        if missing:
            raise SimulationError(f"{self.path.name} has no variable {', '.join(missing)}")
        return [self.vr[n] for n in names]

    def expect(self, role, names, causality):
        """Raise unless every variable exists with the given causality."""
        for name in names:
            got = self.causality.get(name)
            if got != causality:
                found = "is missing" if got is None else f"has causality {got}"
                raise SimulationError(f"{self.path.name} does not have the {role} interface: {name} {found}; "
                                      f"expected causality {causality}")

    @property
    def groups(self):
        """The FMU's variable groups (``{"e": ["e[1]", "e[2]"], ...}``), from its modelDescription."""
        return {g: list(v) for g, v in self.description.groups.items()}

    def count(self, prefix):
        """How many of ``prefix[1]``, ``prefix[2]``, ... the FMU has."""
        return self.description.count(prefix)

    def messages(self):
        """The FMU's log messages other than OK, in one line."""
        return "; ".join(f"[{s}] {m}" for s, m in self.log if s != "OK")

    def _record(self, status, message):
        self.log.append((_label(status), message.decode("utf-8", "replace")))


class FMI2Instance(Instance):
    """An FMI 2.0 co-simulation FMU instance (fmpy's ``FMU2Slave``)."""

    fmi_version = "2.0"

    def _instantiate(self, event_mode):
        from fmpy import calloc, free
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        def logger(component, instance_name, status, category, message):
            self._record(status, message)

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(cb)
        except Exception:  # noqa: BLE001 - the proxy only formats variadic messages
            pass
        self._callbacks = (cb, logger)  # keep the ctypes callbacks alive
        d = self.description
        self.fmu = FMU2Slave(guid=d.guid, unzipDirectory=self.unzipdir, modelIdentifier=d.model_identifier,
                             instanceName=self.name, fmiCallLogger=self.call_logger)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)

    def _enter_initialization(self, start_time):
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()

    def get_real(self, names):
        return self.fmu.getReal(self.refs(names))

    def set_real(self, names, values):
        self.fmu.setReal(self.refs(names), [float(v) for v in values])

    def get_int(self, names):
        return self.fmu.getInteger(self.refs(names))

    def set_int(self, names, values):
        self.fmu.setInteger(self.refs(names), [int(v) for v in values])

    def do_step(self, t, h):
        self.fmu.doStep(t, h)


class FMI3Instance(Instance):
    """An FMI 3.0 co-simulation FMU instance (fmpy's ``FMU3Slave``; no early return)."""

    fmi_version = "3.0"

    def _instantiate(self, event_mode):
        from fmpy.fmi3 import FMU3Slave

        def logger(env, status, category, message):
            self._record(status, message)

        self._callbacks = logger
        d = self.description
        self.fmu = FMU3Slave(guid=d.guid, unzipDirectory=self.unzipdir, modelIdentifier=d.model_identifier,
                             instanceName=self.name, fmiCallLogger=self.call_logger)
        self.fmu.instantiate(loggingOn=True, eventModeUsed=event_mode, earlyReturnAllowed=False, logMessage=logger)

    def _enter_initialization(self, start_time):
        self.fmu.enterInitializationMode(startTime=start_time)

    def get_real(self, names):
        return self.fmu.getFloat64(self.refs(names))

    def set_real(self, names, values):
        self.fmu.setFloat64(self.refs(names), [float(v) for v in values])

    def get_int(self, names):
        return self.fmu.getInt32(self.refs(names))

    def set_int(self, names, values):
        self.fmu.setInt32(self.refs(names), [int(v) for v in values])

    def do_step(self, t, h):
        self.fmu.doStep(t, h)


#: the instance class of each ``fmiVersion`` the master runs
INSTANCES = {cls.fmi_version: cls for cls in (FMI2Instance, FMI3Instance)}

#: the name of the FMI 2.0 instance class in swreg 0.2 (kept for existing code)
FMUInstance = FMI2Instance


def instance_class(description):
    """The sibling class for the FMU described by ``description``; a one-line error for other versions."""
    try:
        return INSTANCES[description.fmi_version]
    except KeyError:
        raise FMUError(f"{description.path} is an FMI {description.fmi_version} FMU; the master runs FMI "
                       f"{' and '.join(INSTANCES)} co-simulation FMUs") from None
