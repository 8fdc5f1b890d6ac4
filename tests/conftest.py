import json
import os
import shutil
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


def libcosim_available():
    try:
        import libcosimpy.CosimExecution  # noqa: F401
    except ImportError:
        return False
    return True


def pytest_collection_modifyitems(config, items):
    """Skip (not fail) every test with ``libcosim`` in its name when libcosimpy cannot be imported."""
    if any("libcosim" in item.name for item in items) and not libcosim_available():
        skip = pytest.mark.skip(reason="needs libcosimpy (pip install '.[interop]')")
        for item in items:
            if "libcosim" in item.name:
                item.add_marker(skip)


@pytest.fixture(scope="session")
def example_path():
    """The reference file of the worked example, as published in the shared reference folder."""
    return REFERENCE_EXAMPLE


@pytest.fixture(scope="session")
def example_json(example_path):
    return json.loads(example_path.read_text())


@pytest.fixture(scope="session")
def example_spec():
    from plant_fmu import default_spec

    return default_spec()


@pytest.fixture(scope="session")
def example_design(example_spec):
    from regulator_fmu import synthesize

    return synthesize(example_spec)


@pytest.fixture(scope="module", params=["native", "pythonfmu"])
def backend(request):
    """Each FMU backend in turn: the same FMU suite runs on every backend (native skipped without a C compiler)."""
    if request.param == "native":
        from plant_fmu import FMUError
        from plant_fmu.fmi.native import find_compiler

        try:
            find_compiler()
        except FMUError:
            pytest.skip("the native backend needs a C compiler")
    return request.param
