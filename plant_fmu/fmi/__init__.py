"""The FMU toolkit shared by every swreg FMU: interfaces as data, and interchangeable backends.

:func:`export_fmu` is the one export function: it takes an :class:`FMUModel`
(interface + equations) and writes it with the chosen backend:

- ``"native"`` (default): generated C compiled at export; the FMU needs
  nothing from the host beyond libc and libm (:mod:`plant_fmu.fmi.native`);
- ``"pythonfmu"``: Python slaves run by pythonfmu inside the host, which must
  provide Python and numpy (:mod:`plant_fmu.fmi.pythonfmu_backend`).
"""

from ..exceptions import FMUError
from .interface import (PLANT_ROLE, REGULATOR_ROLE, SWITCHING_ROLE, Interface, InterfaceBuilder, Role, Variable,
                        groups_of, indexed)
from .model import FMUModel

__all__ = ["export_fmu", "check_destination", "BACKENDS", "DEFAULT_BACKEND", "FMUModel", "Interface",
           "InterfaceBuilder", "Variable", "Role", "indexed", "groups_of", "PLANT_ROLE", "REGULATOR_ROLE",
           "SWITCHING_ROLE"]

BACKENDS = ("native", "pythonfmu")
DEFAULT_BACKEND = "native"


def check_destination(dest, overwrite):
    """Return ``dest`` as a Path ending in ``.fmu``; refuse an existing file unless ``overwrite``."""
    from ..files import check_target

    return check_target(dest, overwrite, suffix=".fmu", error=FMUError)


def check_backend(backend):
    """Return ``backend`` when it is one of :data:`BACKENDS`; a one-line error otherwise."""
    if backend not in BACKENDS:
        raise FMUError(f"unknown FMU backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    return backend


def export_fmu(model, dest, backend=DEFAULT_BACKEND, overwrite=False):
    """Write ``model`` as an FMI 2.0 Co-Simulation FMU with the chosen backend.

    Parameters
    ----------
    model : FMUModel
    dest : path
        The ``.fmu`` file; an existing one is kept unless ``overwrite``.
    backend : {"native", "pythonfmu"}

    Returns
    -------
    pathlib.Path
    """
    check_backend(backend)
    dest = check_destination(dest, overwrite)
    if backend == "native":
        from .native import build_native_fmu

        return build_native_fmu(model, dest)
    from .pythonfmu_backend import build_pythonfmu_fmu

    return build_pythonfmu_fmu(model, dest)
