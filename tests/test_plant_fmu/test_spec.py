import copy
import json

import numpy as np
import pytest

from plant_fmu import (SpecError, SpecTypeError, default_spec, load_spec, parse_sigma, schedule_to_sigma,
                       spec_from_dict)
from conftest import PACKAGED_EXAMPLE, REFERENCE_EXAMPLE, SHARED_EXAMPLE


def test_shared_reference_loads_as_is():
    """The reference file (the copy shipped with the tests) loads as it is."""
    spec = load_spec(REFERENCE_EXAMPLE)
    assert (spec.n, spec.m, spec.p, spec.ng, spec.n_modes) == (6, 3, 2, 4, 2)
    assert spec.sampling_time == 0.1
    assert spec.experiment.samples == 100
    assert spec.experiment.x0 is None  # the note gives none
    assert np.all(spec.mode(2).D == 0)


def test_packaged_example_is_the_reference_plus_initial_states():
    """The example packaged in plant_fmu/data is the reference file with documented initial states added."""
    ref, packaged = (json.loads(p.read_text()) for p in (REFERENCE_EXAMPLE, PACKAGED_EXAMPLE))
    assert isinstance(ref["experiment"]["initial_state"], str)
    assert set(packaged["experiment"]["initial_state"]) == {"note", "x0", "xg0", "xr0"}
    for d in (ref, packaged):
        d["experiment"].pop("initial_state")
    assert packaged == ref


@pytest.mark.skipif(not SHARED_EXAMPLE.is_file(), reason="shared reference folder not beside the checkout")
def test_shipped_reference_is_the_shared_file():
    assert REFERENCE_EXAMPLE.read_bytes() == SHARED_EXAMPLE.read_bytes()


def test_default_spec_is_the_example(example_json):
    spec = default_spec()
    for i in ("1", "2"):
        for k in ("A", "B", "C", "Ag", "Eg"):
            np.testing.assert_array_equal(getattr(spec.mode(int(i)), k), np.array(example_json["modes"][i][k]))
    np.testing.assert_array_equal(spec.experiment.sigma, example_json["experiment"]["sigma"]["per_sample"])
    sig = spec.experiment.sigma
    assert np.all(sig[:30] == 1) and np.all(sig[30:70] == 2) and np.all(sig[70:] == 1)
    np.testing.assert_array_equal(spec.experiment.xg0, [1.0, 0.1, -0.5, 0.05])


def test_round_trip(example_spec):
    again = spec_from_dict(json.loads(json.dumps(example_spec.to_dict())))
    for a, b in zip(example_spec.modes, again.modes):
        for k in ("A", "B", "C", "Ag", "Eg", "D"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    np.testing.assert_array_equal(again.experiment.sigma, example_spec.experiment.sigma)
    np.testing.assert_array_equal(again.experiment.xg0, example_spec.experiment.xg0)


def test_schedule():
    sig = schedule_to_sigma([[0, 1], [30, 2], [70, 1]], 100, 2)
    np.testing.assert_array_equal(sig, default_spec().experiment.sigma)
    with pytest.raises(SpecError, match="start at sample 0"):
        schedule_to_sigma([[1, 1]], 10)
    with pytest.raises(SpecError, match="must increase"):
        schedule_to_sigma([[0, 1], [5, 2], [5, 1]], 10)
    with pytest.raises(SpecError, match="outside the modes 1..2"):
        schedule_to_sigma([[0, 1], [5, 3]], 10, 2)


def _bad(d, exc=SpecError):
    with pytest.raises(exc) as info:
        spec_from_dict(d)
    return str(info.value)


def test_wrong_row_count(raw):
    raw["modes"]["2"]["B"] = raw["modes"]["2"]["B"][:5]
    assert _bad(raw) == "matrix B of mode 2 has 5 rows; expected 6"


def test_wrong_column_count(raw):
    raw["modes"]["1"]["C"] = [row[:5] for row in raw["modes"]["1"]["C"]]
    assert _bad(raw) == "matrix C of mode 1 has 5 columns; expected 6"


def test_non_square_A(raw):
    raw["modes"]["1"]["A"] = [row[:5] for row in raw["modes"]["1"]["A"]]
    assert "matrix A of mode 1 has 5 columns; expected 6" in _bad(raw)


def test_ragged_rows(raw):
    raw["modes"]["1"]["Ag"][2] = [1.0, 1.0]
    assert "matrix Ag of mode 1 has rows of different lengths" in _bad(raw)


def test_inconsistent_modes(raw):
    m2 = raw["modes"]["2"]
    m2["B"] = [row[:2] for row in m2["B"]]
    msg = _bad(raw)
    assert "matrix B of mode 2 has 2 columns; expected 3 as in mode 1" in msg


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite(raw, bad):
    raw["modes"]["2"]["A"][3][4] = bad
    assert "matrix A of mode 2 has a non-finite entry" in _bad(raw)
    assert "row 4, column 5" in _bad(raw)


def test_missing_fields(raw):
    d = copy.deepcopy(raw)
    del d["modes"]["1"]["Eg"]
    assert _bad(d) == "mode 1 is missing matrix Eg"
    d = copy.deepcopy(raw)
    del d["sampling_time_s"]
    assert "missing 'sampling_time_s'" in _bad(d)
    d = copy.deepcopy(raw)
    del d["modes"]
    assert "missing 'modes'" in _bad(d)


def test_unknown_fields(raw):
    d = copy.deepcopy(raw)
    d["modes"]["1"]["Q"] = [[1.0]]
    assert "unknown field 'Q' in mode 1" in _bad(d)
    d = copy.deepcopy(raw)
    d["sampling_time"] = 0.1
    assert "unknown field 'sampling_time'" in _bad(d)
    d = copy.deepcopy(raw)
    d["experiment"]["duration"] = 3
    assert "unknown field 'duration' in experiment" in _bad(d)


def test_sigma_outside_modes(raw):
    raw["experiment"]["sigma"]["per_sample"][42] = 3
    assert _bad(raw) == "sigma at sample 42 is 3, outside the modes 1..2"
    raw["experiment"]["sigma"]["per_sample"][42] = 0
    assert "outside the modes 1..2" in _bad(raw)


def test_sigma_length_mismatch(raw):
    raw["experiment"]["sigma"]["per_sample"] = raw["experiment"]["sigma"]["per_sample"][:99]
    assert "sigma has 99 samples; experiment.samples is 100" in _bad(raw)


def test_bad_types_and_values(raw):
    d = copy.deepcopy(raw)
    d["modes"]["1"]["A"] = "eye(6)"
    assert "matrix A of mode 1 must be a list of rows" in _bad(d, SpecTypeError)
    d = copy.deepcopy(raw)
    d["sampling_time_s"] = -0.1
    assert "sampling_time_s must be a positive" in _bad(d)
    d = copy.deepcopy(raw)
    d["modes"] = {"1": d["modes"]["1"], "3": d["modes"]["2"]}
    assert 'modes must be keyed "1".."2"' in _bad(d)
    d = copy.deepcopy(raw)
    d["modes"]["1"]["D"] = [[0.0] * 3] * 6
    assert "matrix D of mode 1 has 3 columns; expected 4" in _bad(d)
    d = copy.deepcopy(raw)
    d["experiment"]["initial_state"] = {"x0": [0.0] * 5}
    assert "vector x0 has 5 entries; expected 6" in _bad(d)


def test_load_errors(tmp_path):
    with pytest.raises(SpecError, match="does not exist"):
        load_spec(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(SpecError, match="is not valid JSON"):
        load_spec(bad)


def test_errors_are_value_and_type_errors():
    assert issubclass(SpecError, ValueError) and issubclass(SpecTypeError, TypeError)


def test_parse_sigma_forms():
    np.testing.assert_array_equal(parse_sigma([1, 2, 2], 2), [1, 2, 2])
    np.testing.assert_array_equal(parse_sigma({"schedule": [[0, 2], [2, 1]]}, 2, samples=4), [2, 2, 1, 1])
    with pytest.raises(SpecError, match="integer mode number"):
        parse_sigma([1, 1.5], 2)


@pytest.mark.parametrize("value, message", [
    ("0.6", "has a non-number entry at row 1, column 2: the string '0.6' (numbers must not be quoted)"),
    (True, "has a non-number entry at row 1, column 2: the boolean true"),
    (None, "has a non-number entry at row 1, column 2: null"),
])
def test_spec_numbers_are_strict(raw, value, message):
    raw["modes"]["1"]["A"][0][1] = value
    with pytest.raises(SpecTypeError) as info:
        spec_from_dict(raw)
    assert str(info.value) == "matrix A of mode 1 " + message


def test_spec_vectors_are_strict(raw):
    raw["experiment"]["initial_state"] = {"x0": [0, 0, None, 0, 0, 0]}
    with pytest.raises(SpecTypeError, match="vector x0 has a non-number entry at position 3: null"):
        spec_from_dict(raw)
    raw["experiment"]["initial_state"] = {"x0": [0, 0, 0, 0, 0, "1"]}
    with pytest.raises(SpecTypeError, match="the string '1'"):
        spec_from_dict(raw)


def test_wrong_rows_of_C_in_mode_2_blame_C(raw):
    raw["modes"]["2"]["C"] = raw["modes"]["2"]["C"][:1]
    with pytest.raises(SpecError) as info:
        spec_from_dict(raw)
    assert str(info.value).startswith("matrix C of mode 2 has 1 rows; expected 2 as in mode 1")


# --- issue 16: bad input is a SpecError (exit 2), never an internal error ----------------------------------------

def _spec_dict(**changes):
    d = default_spec().to_dict()
    d.update(changes)
    return d


@pytest.mark.parametrize("change,expected", [
    ({"sampling_time_s": 10 ** 400}, "sampling_time_s must be a positive finite number of seconds; got a number too "
                                     "large for a float"),
    ({"sampling_time_s": float("nan")}, "sampling_time_s must be a positive finite number of seconds; got nan"),
    ({"sampling_time_s": 1e307}, "100 samples of sampling_time_s 1e+307 last longer than a float can hold"),
])
def test_absurd_numbers_are_spec_errors(change, expected):
    with pytest.raises(SpecError) as info:
        spec_from_dict(_spec_dict(**change))
    assert expected in str(info.value)


def test_an_integer_too_large_for_a_float_in_a_matrix_is_a_spec_error():
    d = _spec_dict()
    d["modes"]["1"]["A"][0][0] = 10 ** 400  # OverflowError in numpy before
    with pytest.raises(SpecError, match=r"matrix A of mode 1 has an entry too large for a float"):
        spec_from_dict(d)
    d["experiment"]["initial_state"]["x0"] = [10 ** 400] + [0] * 5
    d["modes"]["1"]["A"][0][0] = 0.5
    with pytest.raises(SpecError, match=r"vector x0 has an entry too large for a float"):
        spec_from_dict(d)
    d = _spec_dict()
    d["experiment"]["time_span_s"] = [0, 10 ** 400]
    with pytest.raises(SpecError, match=r"time_span_s must have t_end > t0, both finite"):
        spec_from_dict(d)


def test_spec_files_are_read_strictly(tmp_path):
    text = json.dumps(default_spec().to_dict())
    (tmp_path / "dup.json").write_text(text.replace('{"name"', '{"name": "a", "name"', 1))
    with pytest.raises(SpecError, match=r"the key 'name' appears twice in one object"):
        load_spec(tmp_path / "dup.json")
    (tmp_path / "nan.json").write_text(text[:-1] + ', "published": {"x": NaN}}')
    with pytest.raises(SpecError, match=r"NaN is not a JSON number"):
        load_spec(tmp_path / "nan.json")
    (tmp_path / "dir.json").mkdir()
    with pytest.raises(SpecError, match=r"spec file .*dir.json is a folder, not a file"):
        load_spec(tmp_path / "dir.json")


def test_one_home_for_unknown_fields_and_positive_numbers():
    from plant_fmu.validate import check_fields, positive_int, positive_number

    with pytest.raises(SpecError, match=r"^unknown fields 'x', 'y' in mode 1; allowed: A, B$"):
        check_fields({"A": 1, "x": 2, "y": 3}, {"A", "B"}, "mode 1")
    for bad in (True, "1", -1.0, 0.0, float("inf"), float("nan"), None):
        with pytest.raises(SpecError, match=r"^T must be a positive finite number of seconds; got "):
            positive_number(bad, "T", unit="seconds")
    assert positive_number(0.0, "T", allow_zero=True) == 0.0 and positive_number(3, "T") == 3.0
    for bad in (0, -2, 2.5, True):
        with pytest.raises(SpecError, match=r"^N must be a positive integer; got "):
            positive_int(bad, "N")
    # the spec reader uses them
    d = _spec_dict()
    d["modes"]["1"]["X"] = [[1]]
    with pytest.raises(SpecError, match=r"^unknown field 'X' in mode 1; allowed: A, Ag, B, C, D, Eg$"):
        spec_from_dict(d)


def test_spec_entries_beyond_the_bound_are_refused():
    """B = 1e300 loaded, then the loop's products overflowed inside verification (ValueError: infs or NaNs)."""
    from plant_fmu.validate import MAX_ENTRY

    d = _spec_dict()
    d["modes"]["2"]["B"][0][1] = 1e300
    with pytest.raises(SpecError, match=r"^matrix B of mode 2 has the entry 1e\+300 at row 1, column 2; entries "
                                        r"beyond 1e\+15 in magnitude are refused"):
        spec_from_dict(d)
    d["modes"]["2"]["B"][0][1] = -MAX_ENTRY  # the bound itself is accepted
    assert spec_from_dict(d).mode(2).B[0, 1] == -MAX_ENTRY


@pytest.mark.parametrize("key,value,expected", [
    ("V", None, r"^matrix published.V.value has a non-number entry at row 1, column 2: null$"),
    ("V", 1e300, r"^matrix published.V.value has the entry 1e\+300 at row 1, column 2; entries beyond 1e\+15"),
    ("V_R_star", 10 ** 400, r"^published.V_R_star.value\[0\]\[1\] is an integer beyond a float; "),
    ("P", float("nan"), r"^published.P.value\[0\]\[1\] is nan; the reference data must hold finite numbers$"),
])
def test_published_reference_data_is_checked(key, value, expected):
    """NaN, null or 1e300 in the published subspaces ended in an internal error of the solvability comparison."""
    d = _spec_dict()
    d["published"][key]["value"][0][1] = value
    with pytest.raises((SpecError, SpecTypeError), match=expected):
        spec_from_dict(d)
