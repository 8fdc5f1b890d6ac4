"""What a non-Python FMI host needs to run swreg's FMUs.

Native FMUs (the default backend) need nothing: their binary depends only on
libc and libm, so any importer loads them with no environment at all.

pythonfmu FMUs (``--backend pythonfmu``) run Python inside the host: their
binary expects the Python C API to be loaded already and starts an
interpreter that must find its standard library and numpy.
:func:`host_environment` computes, for the Python running swreg, the
environment lines that make a C program or a Modelica/FMI tool able to load
them.
"""

import os
import sys
import sysconfig
from pathlib import Path

__all__ = ["host_environment", "doctor_report"]


def _libpython():
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if name and name.endswith((".so", ".dylib")) or (name and ".so." in name):
            path = Path(libdir) / name
            if path.is_file():
                return path
    return None


def host_environment():
    """The variables a non-Python host needs for *pythonfmu* FMUs, and the problems found.

    Returns
    -------
    env : dict
        ``LD_PRELOAD`` (the shared libpython), ``PYTHONHOME`` (the base
        interpreter prefix) and ``PYTHONPATH`` (where numpy is installed).
    problems : list of str
    """
    problems = []
    env = {}
    lib = _libpython()
    if lib is None:
        problems.append("this Python has no shared libpython (it was built without --enable-shared); a non-Python "
                        "host cannot load pythonfmu FMUs with it: use a Python built with --enable-shared")
    else:
        env["LD_PRELOAD"] = str(lib)
    env["PYTHONHOME"] = sys.base_prefix
    try:
        import numpy

        env["PYTHONPATH"] = str(Path(numpy.__file__).resolve().parents[1])
    except ImportError:
        problems.append("numpy is not installed for this Python; the FMUs need it")
    return env, problems


def _compiler_line():
    """The line about the default backend's compiler, and the problem (``None`` when it can build)."""
    import warnings

    from plant_fmu.errors import FMUError
    from plant_fmu.fmi.native import find_cross_compiler, find_toolchain

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            toolchain = find_toolchain("all")
    except FMUError as exc:
        return f"# native backend (default): {exc}", f"the default backend cannot build FMUs: {exc}"
    compiler = "zig cc (ziglang)" if find_cross_compiler() is not None else f"the C compiler {toolchain[0][1][0]}"
    line = f"# native backend (default): binaries for {', '.join(p.tuple for p, _ in toolchain)} with {compiler}"
    return line + "".join(f"\n# {w.message}" for w in caught), None


def doctor_report():
    """Text for ``swreg doctor``, and whether all is well (false too when the default backend cannot build)."""
    env, problems = host_environment()
    compiler, problem = _compiler_line()
    problems += [problem] if problem else []
    lines = [f"# Python {sys.version.split()[0]} at {sys.executable}",
             compiler,
             "# Native FMUs need nothing from the host: no environment variables, no Python.",
             "# For pythonfmu FMUs (--backend pythonfmu) only: set these in the environment that starts a",
             "# non-Python FMI host (C program, Modelica tool) before it loads the FMUs:"]
    lines += [f"export {k}={v}" for k, v in env.items()]
    lines += [f"# problem: {p}" for p in problems]
    if os.name != "posix":
        lines.append("# note: on Windows put the folder of python3X.dll on PATH instead of LD_PRELOAD")
    return "\n".join(lines), not problems
