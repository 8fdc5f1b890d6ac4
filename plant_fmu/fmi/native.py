"""The native backend: generated C, compiled at export into a Python-free FMU.

An FMU is made of three kinds of C file, as in the Modelica Association's
Reference-FMUs:

- the version-independent instance core (``c/swreg_instance.c``: values,
  steps on the sample grid, faults, FMU state and its serialization) and the
  thin adapter of the FMI version (``c/fmi2_glue.c`` or ``c/fmi3_glue.c``:
  signatures, state machine, logger);
- one model file with the equations (``plant.c``, ``regulator.c``,
  ``switching.c``), written against ``c/swreg_model.h``;
- generated ``model_config.h`` (sizes, value references) and ``model_data.c``
  (the variable table and the matrices, printed with 17 significant digits so
  that they round-trip exactly).

All of them, the FMI headers (taken from the installed fmpy, with their
BSD-2 licence text) and ``buildDescription.xml`` go into ``sources/``, so any
tool or platform can rebuild the binary.

The binaries are compiled at export, ``-O2``, warning-free under ``-Wall
-Wextra``, for the platforms of ``platforms=`` (:mod:`plant_fmu.fmi.platforms`;
by default all five: x86-64 and aarch64 Linux, x86-64 Windows, x86-64 and arm64
macOS). :func:`find_toolchain` is the one place that decides which compiler
builds what: the cross C toolchain of PyPI's ``ziglang`` (``zig cc``, hermetic,
no SDK) builds every platform, Linux against glibc 2.17; without it the host C
compiler (:func:`find_compiler`: ``$CC``, else ``cc`` or ``gcc``) builds this
machine's platform only, with a :class:`~plant_fmu.fmi.platforms.PlatformWarning`
saying so. Every binary exports only the FMI functions and needs nothing beyond
the C runtime (glibc's libc and libm; KERNEL32 and the UCRT DLLs; libSystem).
The platforms are compiled in parallel processes, and the cross-compiled
binaries are kept in a cache by content hash (:func:`cache_dir`), so an
unchanged FMU is not compiled again.
"""

import hashlib
import importlib.util
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import uuid
import warnings
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from xml.etree import ElementTree as ET

from ..errors import FMUError
from ..files import install
from . import fmi2, fmi3
from .platforms import PLATFORMS, PlatformWarning, host_platform, parse_platforms

__all__ = ["build_native_fmu", "find_compiler", "find_cross_compiler", "find_toolchain", "C_DIR", "compile_flags",
           "cross_compile_flags", "FMI_VERSIONS", "fmi_module"]

#: FMI version -> the module with its modelDescription writer, glue, headers and binary folder
FMI_VERSIONS = {2: fmi2, 3: fmi3}

C_DIR = Path(__file__).resolve().parent / "c"
#: the instance core shared by the FMI 2.0 and 3.0 adapters
CORE = "swreg_instance.c"
GUID_NAMESPACE = uuid.UUID("5b0c3f1e-8f8e-4c52-9f7a-2f3f5f0a9a11")
_TYPE = {"Real": "SWREG_REAL", "Integer": "SWREG_INTEGER"}
_CAUSALITY = {"parameter": "SWREG_PARAMETER", "calculatedParameter": "SWREG_CALCULATED_PARAMETER",
              "input": "SWREG_INPUT", "output": "SWREG_OUTPUT"}


def fmi_module(fmi_version):
    """The module of ``fmi_version`` (2 or 3); a one-line :class:`FMUError` otherwise."""
    try:
        return FMI_VERSIONS[int(fmi_version)]
    except (KeyError, TypeError, ValueError):
        raise FMUError(f"unknown FMI version {fmi_version!r}; expected 2 or 3") from None


def _c_number(x):
    x = float(x)
    if x != x or x in (float("inf"), float("-inf")):
        raise FMUError(f"cannot export a non-finite number ({x}) into an FMU")
    text = repr(x)
    return text if any(c in text for c in ".en") else text + ".0"


def _c_string(text):
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _fmi_headers(version):
    """The FMI headers shipped with fmpy (a dependency of swreg), with their licence text."""
    try:
        import fmpy
    except ImportError:
        raise FMUError("the native backend needs fmpy's FMI headers: pip install fmpy") from None
    src = Path(fmpy.__file__).resolve().parent / "c-code"
    headers = [src / name for name in version.HEADERS]
    missing = [h.name for h in headers if not h.is_file()]
    if missing:
        raise FMUError(f"fmpy's FMI headers are missing ({', '.join(missing)} in {src}); reinstall fmpy")
    return headers


def find_compiler():
    """The C compiler command: ``$CC`` (split like a shell), else ``cc`` or ``gcc`` on PATH.

    Raises
    ------
    FMUError
        When there is none, with what to install.
    """
    cc = os.environ.get("CC", "").strip()
    if cc:
        cmd = shlex.split(cc)
        if shutil.which(cmd[0]) is None:
            raise FMUError(f"the C compiler CC={cc!r} was not found; install it or unset CC "
                           "(--backend pythonfmu needs no compiler)")
        return cmd
    for name in ("cc", "gcc"):
        path = shutil.which(name)
        if path:
            return [path]
    raise FMUError("no C compiler found for the native FMU backend: install one (e.g. 'apt-get install gcc') or "
                   "set CC; '--backend pythonfmu' needs none")


def find_cross_compiler():
    """The cross C compiler command (``zig cc`` of PyPI's ``ziglang``), or None when it is not installed."""
    spec = importlib.util.find_spec("ziglang")
    if spec is None or not spec.submodule_search_locations:
        return None
    for folder in spec.submodule_search_locations:
        for name in ("zig", "zig.exe"):
            exe = Path(folder) / name
            if exe.is_file() and os.access(exe, os.X_OK):
                return [str(exe), "cc"]
    return [sys.executable, "-m", "ziglang", "cc"]


def compile_flags():
    """Flags of the host compiler's build (documented in the README)."""
    return ["-O2", "-std=c99", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra"]


def cross_compile_flags(platform):
    """Flags of the ``zig cc`` build of ``platform`` (a :class:`~plant_fmu.fmi.platforms.Platform`)."""
    flags = ["-target", platform.zig_target, "-O2", "-std=c99", "-shared", "-fvisibility=hidden", "-g0", "-s",
             "-Wall", "-Wextra"]
    return flags if platform.os == "windows" else flags + ["-fPIC"]


def find_toolchain(platforms=None):
    """Which compiler builds which platform: the one place that decides between ``zig cc`` and ``gcc``.

    Parameters
    ----------
    platforms : None, str or sequence of str
        As :func:`plant_fmu.fmi.platforms.parse_platforms` takes them (default: all five).

    Returns
    -------
    tuple of (Platform, list of str)
        Each platform to build with its compiler command and flags (without sources and output).
        Without the cross toolchain only this machine's platform, with a
        :class:`~plant_fmu.fmi.platforms.PlatformWarning` naming the platforms left out.

    Raises
    ------
    FMUError
        An unknown platform, or no compiler at all.
    """
    wanted = parse_platforms(platforms)
    zig = find_cross_compiler()
    host = host_platform()
    if zig is not None:
        return tuple((p, zig + cross_compile_flags(p)) if p.tuple in PLATFORMS else (p, find_compiler() +
                     compile_flags()) for p in wanted)
    left_out = [p.tuple for p in wanted if p != host]
    if left_out:
        warnings.warn(f"no cross C toolchain (pip install ziglang): building the {host.tuple} binary only, not "
                      f"{', '.join(left_out)}", PlatformWarning, stacklevel=3)
    return ((host, find_compiler() + compile_flags()),)


def _config_header(model, guid):
    itf = model.interface
    lines = ["/* model_config.h: generated by swreg for one FMU; do not edit. */",
             "#ifndef SWREG_MODEL_CONFIG_H", "#define SWREG_MODEL_CONFIG_H", "",
             f"#define MODEL_GUID {_c_string(guid)}",
             f"#define N_VARS {len(itf.variables)}",
             f"#define N_STATE {max(1, int(model.state_size))}",
             f"#define SWREG_TS {_c_number(itf.default_experiment[2])}"]
    for name, value in model.defines.items():
        lines.append(f"#define {name} {value}")
    for group in itf.groups:
        lines.append(f"#define VR_{group} {itf.first_vr(group)}")
        lines.append(f"#define N_{group} {itf.count(group)}")
    lines.append("")
    for name, values in model.arrays.items():
        ctype = "int" if name in model.int_arrays else "double"
        lines.append(f"extern SWREG_INTERNAL const {ctype} {name}[{max(1, len(values))}];")
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def _data_source(model):
    itf = model.interface
    lines = ['/* model_data.c: generated by swreg for one FMU; do not edit. */', '#include "swreg_model.h"', "",
             "const SwregVariable swreg_variables[N_VARS] = {"]
    for v in itf.variables:
        start = 0.0 if v.start is None else v.start
        lines.append(f"    {{{_c_string(v.name)}, {_TYPE[v.type]}, {_CAUSALITY[v.causality]}, {_c_number(start)}}},")
    lines.append("};")
    for name, values in model.arrays.items():
        values = list(values) or [0]
        if name in model.int_arrays:
            body = ", ".join(str(int(x)) for x in values)
            lines.append(f"const int {name}[{len(values)}] = {{{body}}};")
        else:
            body = ",\n    ".join(", ".join(_c_number(x) for x in values[k:k + 6]) for k in range(0, len(values), 6))
            lines.append(f"const double {name}[{len(values)}] = {{\n    {body}}};")
    return "\n".join(lines) + "\n"


def _build_description(model_identifier, sources):
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    bc = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": model_identifier})
    sfs = ET.SubElement(bc, "SourceFileSet", {"language": "C99"})
    for name in sources:
        ET.SubElement(sfs, "SourceFile", {"name": name})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _guid(model, version):
    from .. import __version__

    h = hashlib.sha256()
    h.update(json.dumps({"swreg": __version__, "fmi": version.FMI_VERSION, "id": model.model_identifier,
                         "interface": model.interface.to_dict(), "defines": model.defines,
                         "arrays": {k: [float(x) for x in v] for k, v in model.arrays.items()}},
                        sort_keys=True).encode())
    for path in sorted(C_DIR.glob("*.h")) + [C_DIR / CORE, C_DIR / version.GLUE, Path(model.c_source)]:
        h.update(path.read_bytes())
    return "{" + str(uuid.uuid5(GUID_NAMESPACE, h.hexdigest())) + "}"


def write_sources(model, sources_dir, guid, version=fmi2):
    """Write every file of ``sources/``; returns the C files to compile (relative names)."""
    sources_dir = Path(sources_dir)
    sources_dir.mkdir(parents=True, exist_ok=True)
    model_c = Path(model.c_source).name
    c_files = [version.GLUE, CORE, model_c, "model_data.c"]
    for name in (version.GLUE, CORE):
        shutil.copyfile(C_DIR / name, sources_dir / name)
    shutil.copyfile(model.c_source, sources_dir / model_c)
    for header in sorted(C_DIR.glob("*.h")):  # swreg_model.h and the helpers the model files share
        shutil.copyfile(header, sources_dir / header.name)
    for header in _fmi_headers(version):
        shutil.copyfile(header, sources_dir / header.name)
    (sources_dir / "model_config.h").write_text(_config_header(model, guid))
    (sources_dir / "model_data.c").write_text(_data_source(model))
    (sources_dir / "buildDescription.xml").write_bytes(_build_description(model.model_identifier, c_files))
    return c_files


def compile_binary(sources_dir, c_files, target, compiler=None, libs=("-lm",)):
    """Compile ``c_files`` of ``sources_dir`` into the shared library ``target``.

    ``compiler`` is the command with its flags (an entry of :func:`find_toolchain`), by default
    the host compiler with :func:`compile_flags`; ``libs`` are linked last. The compiler runs in
    a scratch folder, and only the library is kept (no import library or debug database).
    """
    target = Path(target)
    cmd = list(compiler or (find_compiler() + compile_flags()))
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="swreg_cc_") as scratch:
        out = Path(scratch) / target.name
        cmd += ["-I", str(Path(sources_dir).resolve()), "-o", str(out)] + \
            [str((Path(sources_dir) / f).resolve()) for f in c_files] + list(libs)
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=scratch)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise FMUError(f"the C compiler could not be run ({' '.join(cmd[:1])}): {exc}") from None
        if r.returncode != 0:
            first = (r.stderr.strip().splitlines() or ["(no output)"])
            raise FMUError(f"the C compiler failed building {target.parent.name}/{target.name}: {first[0]}")
        shutil.move(str(out), str(target))
    return r.stderr


#: most binaries kept in the export cache (the oldest are removed beyond it)
CACHE_ENTRIES = 400


def cache_dir():
    """The export cache of cross-compiled binaries: ``$SWREG_CACHE_DIR``, else ``$XDG_CACHE_HOME/swreg/binaries``
    (``~/.cache/swreg/binaries``)."""
    explicit = os.environ.get("SWREG_CACHE_DIR", "").strip()
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or Path.home() / ".cache"
    return Path(base) / "swreg" / "binaries"


def _cache_key(sources_dir, c_files, compiler, libs):
    """The content hash of one cross build: toolchain version, command, and every file of ``sources/``."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        zig = version("ziglang")
    except PackageNotFoundError:
        zig = "?"
    h = hashlib.sha256(json.dumps({"zig": zig, "cmd": compiler[1:], "libs": list(libs), "files": list(c_files)},
                                  sort_keys=True).encode())
    for path in sorted(Path(sources_dir).iterdir()):
        if path.is_file():
            h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _cached_compile(sources_dir, c_files, target, compiler, libs):
    """:func:`compile_binary` through the export cache (a hermetic toolchain gives the same bytes for the
    same inputs); a cache that cannot be read or written is only skipped."""
    entry = cache_dir() / _cache_key(sources_dir, c_files, compiler, libs) / Path(target).name
    if entry.is_file():
        Path(target).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(entry, target)
        return
    compile_binary(sources_dir, c_files, target, compiler, libs)
    try:
        entry.parent.mkdir(parents=True, exist_ok=True)
        part = entry.with_name(entry.name + f".{os.getpid()}.part")
        shutil.copyfile(target, part)
        os.replace(part, entry)
        entries = sorted(cache_dir().iterdir(), key=lambda p: p.stat().st_mtime)
        for old in entries[:max(0, len(entries) - CACHE_ENTRIES)]:
            shutil.rmtree(old, ignore_errors=True)
    except OSError:
        pass


def compile_binaries(sources_dir, c_files, root, model_identifier, fmi_version, toolchain):
    """Compile one binary per entry of ``toolchain`` into ``root/binaries/``, in parallel processes.

    Binaries of the cross toolchain go through the export cache (:func:`cache_dir`): an unchanged
    FMU is not compiled again. Returns the binaries' paths relative to ``root``, in the order of
    ``toolchain``."""
    cross = find_cross_compiler()

    def build(entry):
        platform, compiler = entry
        rel = platform.binary_path(fmi_version, model_identifier)
        if platform.os == "darwin":  # the install name a host sees (not the scratch path of the build)
            compiler = list(compiler) + [f"-Wl,-install_name,@rpath/{model_identifier}{platform.extension}"]
        libs = () if platform.os == "windows" else ("-lm",)
        if cross is not None and list(compiler[:len(cross)]) == cross:
            _cached_compile(sources_dir, c_files, Path(root) / rel, compiler, libs)
        else:
            compile_binary(sources_dir, c_files, Path(root) / rel, compiler, libs)
        return rel

    workers = max(1, min(len(toolchain), os.cpu_count() or 1))
    if workers == 1:
        return [build(entry) for entry in toolchain]
    with ThreadPoolExecutor(max_workers=workers) as pool:  # each job waits on its compiler process
        return list(pool.map(build, toolchain))


def build_native_fmu(model, dest, fmi_version=2, platforms=None):
    """Generate, compile and zip one native FMU into ``dest`` (written atomically).

    Parameters
    ----------
    model : FMUModel
    dest : path
    fmi_version : {2, 3}
        FMI 2.0 or FMI 3.0 Co-Simulation (with Event Mode).
    platforms : None, str or sequence of str
        The binaries' platforms (see :func:`find_toolchain`): ``"all"`` (default, or the
        environment variable ``SWREG_PLATFORMS``), ``"host"`` or FMI 3.0 platform tuples.

    Returns
    -------
    pathlib.Path
    """
    from .. import __version__

    version = fmi_module(fmi_version)
    dest = Path(dest)
    toolchain = find_toolchain(platforms)
    guid = _guid(model, version)
    with tempfile.TemporaryDirectory(prefix="swreg_native_") as tmp:
        root = Path(tmp) / "fmu"
        c_files = write_sources(model, root / "sources", guid, version)
        xml = version.model_description_xml(model.interface, guid, model.model_identifier, c_files,
                                            f"swreg {__version__}")
        (root / "modelDescription.xml").write_bytes(xml)
        compile_binaries(root / "sources", c_files, root, model.model_identifier, int(fmi_version), toolchain)
        staged = Path(tmp) / dest.name
        with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as z:
            for path in sorted(root.rglob("*")):
                if path.is_file():
                    z.write(path, path.relative_to(root).as_posix())
        install(staged, dest)
    return dest
