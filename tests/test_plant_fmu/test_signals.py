"""σ in every form, through one function, and bounded work: plant_fmu.signals."""

import numpy as np
import pytest

from cosim import simulate_closed_loop
from helpers.cli import run_cli
from plant_fmu.errors import SpecError
from plant_fmu.signals import as_sigma, check_samples, parse_sigma_text, result_bytes


def test_samples_are_checked_against_memory_up_front():
    with pytest.raises(SpecError, match="samples need about .* GB of memory .* use fewer samples"):
        check_samples(10 ** 12)
    with pytest.raises(SpecError, match="this machine has"):
        check_samples(1000, result_bytes(1, 2, 3), memory=10_000)
    assert check_samples(1000, memory=10 ** 9) == 1000
    with pytest.raises(SpecError, match="samples need about"):  # refused before the schedule is expanded
        parse_sigma_text("schedule:0=1", samples=10 ** 12)
    with pytest.raises(SpecError, match="samples need about"):
        parse_sigma_text("1x1000000000000")


def test_precise_schedule_error_is_kept(capsys):
    with pytest.raises(SpecError, match="starts at sample 200, past the last sample 99"):
        parse_sigma_text("schedule:0=1,200=2", samples=100)
    code, _, err = run_cli("reproduce", "-o", "unused", "--sigma", "schedule:0=1,200=2", "--samples", 100,
                           capsys=capsys)
    assert code == 2
    assert err.strip() == "swreg: error: sigma schedule entry 2 starts at sample 200, past the last sample 99"
    with pytest.raises(SpecError, match="mode 'two' is not an integer"):
        parse_sigma_text("1,two")
    with pytest.raises(SpecError, match="--samples must be a positive integer; got 0"):
        parse_sigma_text("schedule:0=1", samples=0)


def test_one_function_for_every_form_of_sigma(example_spec, example_design):
    expected = [1, 1, 2]
    forms = [[1, 1, 2], (1, 1, 2), np.array([1, 1, 2]), {"per_sample": [1, 1, 2]},
             {"per_sample": [1, 1, 2], "samples": 3}, {"schedule": [[0, 1], [2, 2]], "samples": 3},
             "1,1,2", "1x2,2x1"]
    for form in forms:
        assert as_sigma(form, 2).tolist() == expected, form
    assert as_sigma("schedule:0=1,2=2", 2, samples=3).tolist() == expected
    assert as_sigma({"schedule": [[0, 1], [2, 2]]}, 2, samples=3).tolist() == expected
    with pytest.raises(SpecError, match="has 'samples' 4; samples is 3"):
        as_sigma({"per_sample": [1, 1, 2], "samples": 4}, samples=3)
    with pytest.raises(SpecError, match="'schedule' needs samples"):
        as_sigma({"schedule": [[0, 1]]})
    # the numpy simulation takes every form too (the master will, through the same function)
    res = simulate_closed_loop(example_spec, example_design, {"per_sample": [1, 1, 2], "samples": 3})
    assert res.sigma.tolist() == expected
