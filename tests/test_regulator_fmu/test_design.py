"""regulator_fmu.design: design files are refused with one DesignError line, before any verification."""

import copy
import json

import numpy as np
import pytest

from plant_fmu.errors import DesignError
from regulator_fmu import design_from_dict, load_design, verify
from regulator_fmu.design import MAX_ENTRY


@pytest.fixture(scope="module")
def design_dict(example_design):
    return example_design.to_dict()


def _with(d, edit):
    d = copy.deepcopy(d)
    edit(d)
    return d


@pytest.mark.parametrize("edit,expected", [
    (lambda d: d["modes"]["1"]["K"][0].__setitem__(0, 1e300),
     "matrix K of mode 1 has the entry 1e+300 at row 1, column 1; entries beyond 1e+15 in magnitude are refused"),
    (lambda d: d["modes"]["2"]["N"][1].__setitem__(0, -1e60), "matrix N of mode 2 has the entry -1e+60 at row 2"),
    (lambda d: d["certificates"].__setitem__("rate_loop", float("nan")),
     "rate_loop of the certificates has a non-finite entry nan"),
    (lambda d: d["certificates"]["P_feedback"][0].__setitem__(0, float("inf")),
     "matrix P_feedback of the certificates has a non-finite entry inf at row 1, column 1"),
    (lambda d: d.__setitem__("version", 99), "has version 99; this swreg reads version 1 design files"),
    (lambda d: d.__setitem__("sampling_time_s", 10 ** 400), "got a number too large for a float"),
    (lambda d: d["modes"]["1"].__setitem__("Q", [[1]]), "unknown field 'Q' in mode 1 of the design; allowed: F_e,"),
])
def test_bad_designs_are_refused_at_load(design_dict, edit, expected):
    with pytest.raises(DesignError) as info:
        design_from_dict(_with(design_dict, edit))
    assert expected in str(info.value)


def test_the_largest_accepted_gain_can_still_be_verified(design_dict, example_spec):
    """The bound is where verification stops working: a gain at MAX_ENTRY verifies (not certified), no LinAlgError."""
    d = _with(design_dict, lambda d: d["modes"]["1"]["K"][0].__setitem__(0, MAX_ENTRY))
    result = verify(example_spec, design_from_dict(d), depth=12)
    assert not result.certified and np.isfinite(result.jsr_lower)


def test_design_files_are_read_strictly(tmp_path, design_dict):
    text = json.dumps(design_dict)
    (tmp_path / "dup.json").write_text(text.replace('"version": 1', '"version": 1, "version": 1', 1))
    with pytest.raises(DesignError, match=r"design file .*dup.json: the key 'version' appears twice"):
        load_design(tmp_path / "dup.json")
    (tmp_path / "nan.json").write_text(text.replace('"rate_loop": ', '"rate_loop": NaN, "x": ', 1))
    with pytest.raises(DesignError, match=r"NaN is not a JSON number"):
        load_design(tmp_path / "nan.json")
