"""Shared fixtures, and the one place that decides which optional tools a test needs.

A test that needs an optional tool says so with a registered marker (``pyproject.toml`` lists them;
``--strict-markers`` refuses any other): ``@pytest.mark.libcosim``, ``@pytest.mark.compiler``, ... .
When the tool is missing, every test with its marker is skipped (never failed) with a reason naming
what to install. :data:`TOOLS` maps each marker to its check; a check runs once a session, and only when a
collected test carries its marker.
"""

import functools
import importlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

# FMUs built by the tests carry this machine's binary only (five times faster to build); the tests of the platforms
# ask for all five explicitly (tests/test_plant_fmu/test_platform_binaries.py, tests/test_cosim/test_platform_runs.py)
os.environ.setdefault("SWREG_PLATFORMS", "host")
_CACHE = tempfile.mkdtemp(prefix="swreg_test_cache_")  # the export cache of cross-compiled binaries, not ~/.cache
os.environ.setdefault("SWREG_CACHE_DIR", _CACHE)


def pytest_unconfigure(config):
    shutil.rmtree(_CACHE, ignore_errors=True)

ROOT = Path(__file__).resolve().parents[1]
SHARED_EXAMPLE = ROOT.parent / "shared" / "reference" / "zpc2013_example.json"
# a verbatim copy of the shared reference file, shipped with the tests so that they never depend on ../shared
REFERENCE_EXAMPLE = Path(__file__).resolve().parent / "data" / "zpc2013_reference.json"
PACKAGED_EXAMPLE = ROOT / "plant_fmu" / "data" / "zpc2013_example.json"
#: the σ of :func:`short_fmus`: 20 samples, not the example's signal
SHORT_SIGMA = [2] * 12 + [1] * 8


# --- optional tools: marker -> check ----------------------------------------------------------------------------

def _importable(module, install):
    def check():
        try:
            importlib.import_module(module)
        except ImportError:
            return f"needs {module} ({install})"
        return None

    return check


def _program(names, install):
    def check():
        if any(shutil.which(n) for n in names):
            return None
        return f"needs {' or '.join(names)} on PATH ({install})"

    return check


def _any_of(*checks):
    def check():
        reasons = [c() for c in checks]
        return None if None in reasons else " or ".join(reasons)

    return check


def _compiler():
    from plant_fmu import FMUError
    from plant_fmu.fmi.native import find_compiler

    try:
        find_compiler()
    except FMUError:
        return "needs a C compiler (the native backend; apt-get install gcc, or set CC)"
    return None


def _sanitizers():
    """A C compiler that builds and runs a program with -fsanitize=address,undefined."""
    import tempfile

    missing = _compiler()
    if missing:
        return missing
    from plant_fmu.fmi.native import find_compiler

    with tempfile.TemporaryDirectory(prefix="swreg-sanitizers-") as d:
        src, exe = Path(d) / "t.c", Path(d) / "t"
        src.write_text("int main(void) { return 0; }\n")
        try:
            built = subprocess.run(find_compiler() + ["-fsanitize=address,undefined", "-o", str(exe), str(src)],
                                   capture_output=True, timeout=120, check=False)
            ran = built.returncode == 0 and subprocess.run([str(exe)], capture_output=True, timeout=60,
                                                           check=False).returncode == 0
        except (OSError, subprocess.TimeoutExpired):
            ran = False
    return None if ran else "needs a C compiler with AddressSanitizer and UBSan (e.g. gcc with libasan, libubsan)"


#: marker name -> a function returning None when the tool is there, else the reason to skip
TOOLS = {
    "libcosim": _importable("libcosimpy.CosimExecution", "pip install '.[interop]'"),
    "dask": _importable("dask.distributed", "pip install '.[campaign]'"),
    "pythonfmu": _importable("pythonfmu", "pip install pythonfmu"),
    "lief": _importable("lief", "pip install lief"),
    "compiler": _compiler,
    "sanitizers": _sanitizers,
    "valgrind": _program(["valgrind"], "apt-get install valgrind"),
    "omsimulator": _any_of(_importable("OMSimulator", "pip install OMSimulator"),
                           _program(["OMSimulator"], "OpenModelica's OMSimulator")),
    "wine": _program(["wine", "wine64"], "apt-get install wine"),
    "qemu": _program(["qemu-aarch64", "qemu-aarch64-static"], "apt-get install qemu-user"),
    "fmusim": _program(["fmusim"], "Reference-FMUs' fmusim, v0.0.39 or earlier"),
}


@functools.cache
def missing_tool(marker):
    """Why the tool of ``marker`` is missing (a sentence), or None when it is there."""
    return TOOLS[marker]()


#: fixtures that need a tool: a test using one gets the tool's marker
FIXTURE_TOOLS = {"short_fmus": "compiler"}


def pytest_collection_modifyitems(config, items):
    """Skip (not fail) each test whose tool markers name a missing tool."""
    for item in items:
        for fixture, marker in FIXTURE_TOOLS.items():
            if fixture in getattr(item, "fixturenames", ()):
                item.add_marker(getattr(pytest.mark, marker))
        for name in sorted({m.name for m in item.iter_markers()} & TOOLS.keys()):
            reason = missing_tool(name)
            if reason:
                item.add_marker(pytest.mark.skip(reason=reason))
                break


# --- the worked example ------------------------------------------------------------------------------------------

@pytest.fixture(scope="session")
def example_path():
    """The reference file of the worked example, as published in the shared reference folder."""
    return REFERENCE_EXAMPLE


@pytest.fixture(scope="session")
def example_json(example_path):
    return json.loads(example_path.read_text())


@pytest.fixture()
def raw(example_json):
    """The reference file as a fresh dict, without its ``published`` numbers (a valid spec to break)."""
    import copy

    d = copy.deepcopy(example_json)
    d.pop("published")
    return d


@pytest.fixture(scope="session")
def example_spec():
    from plant_fmu import default_spec

    return default_spec()


@pytest.fixture(scope="session")
def example_design(example_spec):
    from regulator_fmu import synthesize

    return synthesize(example_spec)


@pytest.fixture(scope="session")
def other_spec():
    """A second system, unlike the example (n=4, m=2, p=1, three modes; solvable by construction)."""
    from helpers.systems import random_solvable_spec

    return random_solvable_spec(4, 2, 1, 3, seed=3)


@pytest.fixture(scope="session")
def other_design(other_spec):
    from regulator_fmu import synthesize

    return synthesize(other_spec)


@pytest.fixture(scope="session")
def c_compiler():
    """The C compiler command swreg uses (:func:`plant_fmu.fmi.native.find_compiler`); skips without one."""
    from plant_fmu import FMUError
    from plant_fmu.fmi.native import find_compiler

    try:
        return find_compiler()
    except FMUError:
        pytest.skip("needs a C compiler")


@pytest.fixture(scope="session")
def design_file(tmp_path_factory, example_design):
    """The example's design saved as ``design.json`` (read it; do not change it)."""
    return example_design.save(tmp_path_factory.mktemp("design") / "design.json")


# --- FMUs --------------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module", params=[pytest.param("native", marks=pytest.mark.compiler),
                                        pytest.param("pythonfmu", marks=pytest.mark.pythonfmu)])
def backend(request):
    """Each FMU backend in turn: the same FMU suite runs on every backend (skipped where its tool is missing)."""
    return request.param


@pytest.fixture(scope="session")
def example_fmus(tmp_path_factory, example_spec, example_design):
    """``example_fmus(backend="native", fmi_version=2, sigma=None)``: the example exported by ``export_fmus``.

    Returns ``{"plant.fmu": path, "regulator.fmu": ..., "switching.fmu": ..., "system.ssp": ...}``, built
    once a session for each argument set (σ default: the spec's experiment). Read the files; do not
    change them.
    """
    from cosim.workflows import export_fmus

    built = {}

    def get(backend="native", fmi_version=2, sigma=None):
        key = (backend, fmi_version, None if sigma is None else tuple(sigma))
        if key not in built:
            folder = tmp_path_factory.mktemp(f"fmus_{backend}_fmi{fmi_version}") / "out"
            built[key] = export_fmus(example_design, example_spec, folder, sigma=sigma, backend=backend,
                                     fmi_version=fmi_version)
        return built[key]

    return get


@pytest.fixture(scope="session")
def short_fmus(example_fmus):
    """plant.fmu, regulator.fmu, switching.fmu and system.ssp (native, FMI 2.0) exported with :data:`SHORT_SIGMA`."""
    return example_fmus(sigma=SHORT_SIGMA)
