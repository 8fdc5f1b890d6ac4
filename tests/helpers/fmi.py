"""Driving one FMU instance in tests: the status of an fmpy call, the instance's log, a managed instance."""

from contextlib import contextmanager
from pathlib import Path


def fmi_status(call, *args, **kwargs):
    """The FMI status of an fmpy call: 0 (OK), or the status of the ``FMICallException`` it raised."""
    from fmpy.fmi1 import FMICallException

    try:
        call(*args, **kwargs)
    except FMICallException as exc:
        return exc.status
    return 0


def logged(inst, status, text):
    """True when the instance logged a message with ``status`` (``"ERROR"``, ``"DISCARD"``, ...) containing ``text``."""
    return any(s == status and text in m for s, m in inst.log)


@contextmanager
def open_instance(path, name="x", initialize=True, parameters=None, **open_options):
    """An instance of the FMU at ``path`` (FMI 2.0 or 3.0, by its modelDescription), closed at the end.

    Parameters
    ----------
    path : path-like
    name : str
        The instance name.
    initialize : bool
        Leave initialization mode before handing the instance over (else it is only instantiated).
    parameters : dict, optional
        Real (Float64) start values by name, set in initialization mode.
    **open_options
        For FMI 3.0: ``event_mode`` (default True).
    """
    from cosim.master.instance import instance_class
    from plant_fmu.fmi.describe import describe_fmu

    path = Path(path)
    description = describe_fmu(path)
    if description.fmi_version.startswith("3"):
        open_options.setdefault("event_mode", True)
    inst = instance_class(description)(path, name).open(**open_options)
    try:
        if initialize:
            inst.initialize(0.0, parameters)
        yield inst
    finally:
        inst.close()
