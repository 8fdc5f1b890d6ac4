import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_EXAMPLE = ROOT.parent / "shared" / "reference" / "zpc2013_example.json"
PACKAGED_EXAMPLE = ROOT / "plant_fmu" / "data" / "zpc2013_example.json"


@pytest.fixture(scope="session")
def example_path():
    """The reference file of the worked example (the shared copy when present)."""
    return SHARED_EXAMPLE if SHARED_EXAMPLE.is_file() else PACKAGED_EXAMPLE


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
