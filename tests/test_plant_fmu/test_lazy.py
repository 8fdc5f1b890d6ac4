"""plant_fmu.lazy: the one loader of the packages' lazily exported names."""

import subprocess
import sys
import types

import pytest

from plant_fmu.lazy import lazy_exports


def _package(exports):
    module = types.ModuleType("plant_fmu")  # a stand-in package named like the real one, never installed
    module.__all__ = list(exports)
    module.__getattr__, module.__dir__ = lazy_exports(vars(module), exports)
    return module


def test_names_load_on_first_use_relative_absolute_and_submodule():
    pkg = _package({"as_matrix": "validate", "SpecError": "plant_fmu.errors", "files": None})
    assert "as_matrix" not in vars(pkg)
    from plant_fmu.errors import SpecError
    from plant_fmu.validate import as_matrix
    import plant_fmu.files

    assert pkg.__getattr__("as_matrix") is as_matrix
    assert vars(pkg)["as_matrix"] is as_matrix  # stored: the next use is a plain lookup
    assert pkg.__getattr__("SpecError") is SpecError
    assert pkg.__getattr__("files") is plant_fmu.files
    assert {"as_matrix", "SpecError", "files"} <= set(pkg.__dir__())


def test_an_unknown_name_is_an_attribute_error():
    pkg = _package({})
    with pytest.raises(AttributeError, match="module 'plant_fmu' has no attribute 'nope'"):
        pkg.__getattr__("nope")


def test_importing_the_packages_imports_no_numpy():
    code = ("import sys, plant_fmu, regulator_fmu, cosim, cosim.campaign; "
            "print(sorted(m for m in ('numpy', 'cvxpy', 'fmpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
