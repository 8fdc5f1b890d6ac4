"""The FMU toolkit shared by every swreg FMU: interfaces as data, and interchangeable backends.

:func:`export_fmu` is the one export function: it takes an :class:`FMUModel`
(interface + equations) and writes it with the chosen backend:

- ``"native"`` (default): generated C compiled at export; the FMU needs
  nothing from the host beyond libc and libm (:mod:`plant_fmu.fmi.native`);
- ``"pythonfmu"``: Python slaves run by pythonfmu inside the host, which must
  provide Python and numpy (:mod:`plant_fmu.fmi.pythonfmu_backend`).

``fmi_version`` selects FMI 2.0 (default) or FMI 3.0 Co-Simulation with Event
Mode; only the native backend writes FMI 3.0 (one module per FMI version:
:mod:`plant_fmu.fmi.fmi2`, :mod:`plant_fmu.fmi.fmi3`).
"""

from ..errors import FMUError
from .interface import (PLANT_ROLE, REGULATOR_ROLE, SWITCHING_ROLE, Interface, InterfaceBuilder, Role, Variable,
                        groups_of, indexed)
from .model import FMUModel

__all__ = ["export_fmu", "check_destination", "check_fmi_version", "BACKENDS", "DEFAULT_BACKEND", "FMI_VERSIONS",
           "DEFAULT_FMI_VERSION", "FMUModel", "Interface",
           "InterfaceBuilder", "Variable", "Role", "indexed", "groups_of", "PLANT_ROLE", "REGULATOR_ROLE",
           "SWITCHING_ROLE"]

BACKENDS = ("native", "pythonfmu")
DEFAULT_BACKEND = "native"
FMI_VERSIONS = (2, 3)
DEFAULT_FMI_VERSION = 2


def check_destination(dest, overwrite):
    """Return ``dest`` as a Path ending in ``.fmu``; refuse an existing file unless ``overwrite``."""
    from ..files import check_target

    return check_target(dest, overwrite, suffix=".fmu", error=FMUError)


def check_backend(backend):
    """Return ``backend`` when it is one of :data:`BACKENDS`; a one-line error otherwise."""
    if backend not in BACKENDS:
        raise FMUError(f"unknown FMU backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    return backend


def check_fmi_version(fmi_version, backend=DEFAULT_BACKEND):
    """Return ``fmi_version`` as an int when ``backend`` can write it; a one-line error otherwise."""
    if fmi_version not in FMI_VERSIONS:  # 3 == 3.0, so 3.0 is accepted too
        raise FMUError(f"unknown FMI version {fmi_version!r}; expected 2 or 3")
    if int(fmi_version) == 3 and backend != "native":
        raise FMUError("FMI 3.0 FMUs are written by the native backend only; use --backend native")
    return int(fmi_version)


def export_fmu(model, dest, backend=DEFAULT_BACKEND, overwrite=False, fmi_version=DEFAULT_FMI_VERSION,
               platforms=None):
    """Write ``model`` as an FMI 2.0 or 3.0 Co-Simulation FMU with the chosen backend.

    Parameters
    ----------
    model : FMUModel
    dest : path
        The ``.fmu`` file; an existing one is kept unless ``overwrite``.
    backend : {"native", "pythonfmu"}
    fmi_version : {2, 3}
        FMI 3.0 (Co-Simulation with Event Mode) needs the native backend.
    platforms : None, str or sequence of str
        Native backend: the platforms of the binaries, ``"all"`` (default: x86_64-linux,
        x86_64-windows, x86_64-darwin, aarch64-darwin, aarch64-linux), ``"host"`` or FMI 3.0
        platform tuples (see :func:`plant_fmu.fmi.native.find_toolchain`). The pythonfmu
        backend's FMUs carry pythonfmu's own binaries; the value is only checked.

    Returns
    -------
    pathlib.Path
    """
    check_backend(backend)
    fmi_version = check_fmi_version(fmi_version, backend)
    dest = check_destination(dest, overwrite)
    if backend == "native":
        from .native import build_native_fmu

        return build_native_fmu(model, dest, fmi_version=fmi_version, platforms=platforms)
    from .platforms import parse_platforms
    from .pythonfmu_backend import build_pythonfmu_fmu

    parse_platforms(platforms)
    return build_pythonfmu_fmu(model, dest)
