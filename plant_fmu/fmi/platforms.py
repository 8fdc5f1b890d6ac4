"""The platforms a native FMU carries binaries for, their folder names and how each is compiled.

Every platform is named by its FMI 3.0 platform tuple (FMI 3.0 §2.5.1.4). FMI 2.0 uses the
classic folder names ``linux64``, ``win64``, ``darwin64`` where they exist, and the FMI 3.0
tuple for every other platform, as FMI 2.0.5 (§2.3) prescribes (``aarch64-darwin``,
``aarch64-linux``).

With the cross C toolchain (PyPI's ``ziglang``: ``python -m ziglang cc``) every platform is
built on any machine; without it only the platform of this machine, with the host C compiler.
"""

import os
import platform as _platform
import sys
from dataclasses import dataclass

from ..errors import FMUError

__all__ = ["Platform", "PLATFORMS", "ALL", "HOST", "host_platform", "parse_platforms", "ENV_PLATFORMS",
           "PlatformWarning"]

#: environment variable with the default of ``platforms=`` (``all``, ``host`` or a comma list)
ENV_PLATFORMS = "SWREG_PLATFORMS"
ALL = "all"
HOST = "host"


class PlatformWarning(UserWarning):
    """Fewer platforms are built than were asked for (no cross C toolchain)."""


@dataclass(frozen=True)
class Platform:
    """One binary platform of an FMU.

    Attributes
    ----------
    tuple : str
        The FMI 3.0 platform tuple (the FMI 3.0 folder name), e.g. ``"x86_64-windows"``.
    fmi2_dir : str
        The FMI 2.0 folder name (classic name, else the FMI 3.0 tuple).
    extension : str
        The shared library's file extension.
    zig_target : str
        The target of ``zig cc -target`` (Linux: glibc 2.17; macOS: 11.0, the first with arm64).
    """

    tuple: str
    fmi2_dir: str
    extension: str
    zig_target: str

    @property
    def os(self):
        """``"linux"``, ``"windows"`` or ``"darwin"``."""
        return self.tuple.split("-", 1)[1]

    def binary_dir(self, fmi_version):
        """The folder under ``binaries/`` for FMI version 2 or 3."""
        return self.fmi2_dir if int(fmi_version) == 2 else self.tuple

    def binary_path(self, fmi_version, model_identifier):
        """``binaries/<folder>/<modelIdentifier><extension>`` inside the FMU."""
        return f"binaries/{self.binary_dir(fmi_version)}/{model_identifier}{self.extension}"

    def text(self):
        return f"{self.tuple} (FMI 2.0: {self.fmi2_dir})"

    def to_dict(self):
        return {"tuple": self.tuple, "fmi2_dir": self.fmi2_dir, "extension": self.extension,
                "zig_target": self.zig_target}


#: the five mainstream platforms, in the order they are listed and built
PLATFORMS = {p.tuple: p for p in (
    Platform("x86_64-linux", "linux64", ".so", "x86_64-linux-gnu.2.17"),
    Platform("x86_64-windows", "win64", ".dll", "x86_64-windows-gnu"),
    Platform("x86_64-darwin", "darwin64", ".dylib", "x86_64-macos.11.0"),
    Platform("aarch64-darwin", "aarch64-darwin", ".dylib", "aarch64-macos.11.0"),
    Platform("aarch64-linux", "aarch64-linux", ".so", "aarch64-linux-gnu.2.17"),
)}
_ALIASES = {p.fmi2_dir: p.tuple for p in PLATFORMS.values()}


def host_platform():
    """The :class:`Platform` of this machine (a platform of its own when it is none of the five)."""
    machine = _platform.machine().lower()
    arch = {"amd64": "x86_64", "x64": "x86_64", "arm64": "aarch64"}.get(machine, machine)
    system = {"win32": "windows", "cygwin": "windows"}.get(sys.platform, sys.platform)
    system = "linux" if system.startswith("linux") else system
    name = f"{arch}-{system}"
    if name in PLATFORMS:
        return PLATFORMS[name]
    extension = {"windows": ".dll", "darwin": ".dylib"}.get(system, ".so")
    return Platform(name, name, extension, "native")


def parse_platforms(platforms=None):
    """The platforms asked for, as a tuple of :class:`Platform` (host first when it is one of them).

    Parameters
    ----------
    platforms : None, str or sequence of str
        ``"all"`` (the five of :data:`PLATFORMS`), ``"host"`` (this machine's), a comma list or
        a sequence of FMI 3.0 tuples (FMI 2.0 folder names are accepted too), or None: the
        environment variable ``SWREG_PLATFORMS``, else ``"all"``.

    Raises
    ------
    FMUError
        For an unknown platform, with the known ones.
    """
    if platforms is None:
        platforms = os.environ.get(ENV_PLATFORMS, "").strip() or ALL
    if isinstance(platforms, str):
        names = [n.strip() for n in platforms.split(",") if n.strip()]
    else:
        names = [str(n).strip() for n in platforms]
    host = host_platform()
    chosen = []
    for name in names or [""]:
        key = name.lower()
        if key == ALL:
            found = list(PLATFORMS.values())
        elif key == HOST:
            found = [host]
        elif _ALIASES.get(key, key) in PLATFORMS:
            found = [PLATFORMS[_ALIASES.get(key, key)]]
        elif key == host.tuple:
            found = [host]
        else:
            raise FMUError(f"unknown platform {name!r}; expected all, host or a comma list of "
                           f"{', '.join(PLATFORMS)}")
        chosen += [p for p in found if p not in chosen]
    if host in chosen:
        chosen.remove(host)
        chosen.insert(0, host)
    return tuple(chosen)
