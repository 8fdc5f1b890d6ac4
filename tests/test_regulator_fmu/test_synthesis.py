import dataclasses
import json
import warnings

import numpy as np
import pytest

from helpers.systems import (_plain_spec, different_steady_states, fewer_inputs_than_outputs,
                             random_solvable_spec, undetectable_exosystem, unstabilizable_plant)
from cosim import simulate_closed_loop
from plant_fmu import DesignError, NotSolvableError, SpecError
from regulator_fmu import (DecayRateWarning, LMIOptions, SynthesisOptions, design_from_dict, load_design, synthesize,
                           verify)

CASES = [(4, 2, 1, 2, "ramp"), (6, 3, 2, 3, "osc"), (8, 3, 2, 4, "ramp"), (5, 2, 2, 2, "osc")]


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("n,m,p,modes,exo", CASES)
def test_random_solvable_systems(n, m, p, modes, exo, seed):
    spec = random_solvable_spec(n, m, p, modes, exo=exo, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DecayRateWarning)
        design = synthesize(spec)
    v = verify(spec, design)
    assert v.certified, v.text()
    rng = np.random.default_rng(seed)
    sigma = rng.integers(1, modes + 1, size=400)
    res = simulate_closed_loop(spec, design, sigma, rng.standard_normal(n), rng.standard_normal(2 * p),
                               rng.standard_normal(design.nr))
    assert np.linalg.norm(res.e[-1]) < 1e-6 * max(np.linalg.norm(res.e[0]), 1e-3)
    # a nonzero disturbance D is rejected: the loop regulates e, not x
    assert any(np.any(mo.D) for mo in spec.modes)


@pytest.mark.parametrize("make,key", [
    (fewer_inputs_than_outputs, "i"),
    (different_steady_states, "regulator_equations"),
    (unstabilizable_plant, "stabilizability"),
])
@pytest.mark.parametrize("seed", [0, 1])
def test_unsolvable_systems_name_the_condition(make, key, seed):
    spec = make(seed)
    with pytest.raises(NotSolvableError) as info:
        synthesize(spec)
    report = info.value.report
    assert not report.solvable
    assert report.failed[0].key == key
    assert report.failed[0].title in str(info.value)


@pytest.mark.parametrize("seed", [0, 1])
def test_exosystem_state_seen_nowhere_is_removed_and_the_spec_solved(seed):
    # a constant exosystem state that drives nothing and is seen nowhere: not a reason to refuse
    spec = undetectable_exosystem(seed)
    design = synthesize(spec)
    assert design.nr == spec.n + spec.ng - 1 and any("minimal exosystem" in note for note in design.notes)
    assert design.Pi.shape == (spec.n, spec.ng)
    v = verify(spec, design)
    assert v.certified, v.text()


def test_only_a_sufficient_assumption_failing_is_not_called_unsolvable():
    spec = unstabilizable_plant(0)
    with pytest.raises(NotSolvableError) as info:
        synthesize(spec)
    msg = str(info.value)
    assert "sufficient assumption fails" in msg and "not solvable" not in msg
    assert info.value.report.verdict == "construction fails"
    # and the diagnosis names the unreachable eigenvalue
    assert "not reachable by u" in msg and "1.5" in msg


def test_regulator_equations_failure_has_numbers():
    with pytest.raises(NotSolvableError, match=r"no common Π: least-squares residual \d"):
        synthesize(different_steady_states(0))


def test_unreachable_decay_rate_falls_back(example_spec):
    with pytest.warns(DecayRateWarning, match="not reachable"):
        design = synthesize(example_spec, SynthesisOptions(observer_alpha=0.2))
    assert any("not reachable" in note for note in design.notes)
    assert 0.2 < design.certificates["alpha_observer"] < 1
    assert verify(example_spec, design).certified


def test_bad_options_are_reported(example_spec):
    with pytest.raises(SpecError, match="feedback option: decay rate alpha must lie in"):
        synthesize(example_spec, SynthesisOptions(feedback_alpha=1.5))
    with pytest.raises(SpecError, match="gain_objective must be"):
        LMIOptions(gain_objective="fast")
    with pytest.raises(SpecError, match="eps must be positive"):
        LMIOptions(eps=0.0)
    assert issubclass(SpecError, ValueError)


def test_design_file_round_trip(tmp_path, example_spec, example_design):
    path = example_design.save(tmp_path / "design.json")
    again = load_design(path)
    for k in ("N", "M", "L", "K", "F_e", "G_e"):
        for a, b in zip(getattr(example_design, k), getattr(again, k)):
            np.testing.assert_array_equal(a, b)
    assert again.spec is not None and again.spec.n == 6
    with pytest.raises(DesignError, match="exists already"):
        example_design.save(path)
    assert path.read_text() == json.dumps(example_design.to_dict(), indent=1)  # untouched


def test_minimal_design_is_verified(example_spec, example_design):
    d = {"sampling_time_s": 0.1, "modes": {str(i + 1): {k: getattr(example_design, k)[i].tolist()
                                                        for k in ("N", "M", "L", "K")} for i in range(2)}}
    minimal = design_from_dict(d)
    assert minimal.F_e is None and minimal.spec is None
    v = verify(example_spec, minimal)
    assert v.certified and v.certificate_source == "lmi"


def test_design_validation_messages(example_design):
    d = example_design.to_dict()
    d["modes"]["2"]["M"] = d["modes"]["2"]["M"][:9]
    with pytest.raises(DesignError, match="matrix M of mode 2 has 9 rows; expected 10"):
        design_from_dict(d)
    d = example_design.to_dict()
    del d["modes"]["1"]["K"]
    with pytest.raises(DesignError, match="mode 1 of the design is missing matrix K"):
        design_from_dict(d)
    d = example_design.to_dict()
    d["modes"]["1"]["L"][0][0] = float("nan")
    with pytest.raises(DesignError, match="matrix L of mode 1 has a non-finite entry"):
        design_from_dict(d)


def test_design_must_fit_spec(example_spec, example_design):
    other = random_solvable_spec(4, 2, 1, 2, seed=0)
    # same number of modes (2), but p = 1 instead of 2: M_1 has the wrong number of columns
    with pytest.raises(DesignError, match=r"^matrix M of mode 1 has 2 columns; expected 1 \(error components"):
        verify(other, example_design)
    three = random_solvable_spec(6, 3, 2, 3, seed=0)
    with pytest.raises(DesignError, match="the design has 2 modes"):
        verify(three, example_design)
    wrong_ts = dataclasses.replace(example_design, sampling_time=0.2)
    with pytest.raises(DesignError, match="sampling time"):
        verify(example_spec, wrong_ts)


def test_rate_lines_say_requested_used_certified(example_spec):
    from regulator_fmu import check_solvability

    with pytest.warns(DecayRateWarning):
        report = check_solvability(example_spec, LMIOptions(alpha=0.9), LMIOptions(alpha=0.2))
    line = report.condition("detectability").detail
    # one statement per rate, in one order: requested, used, certified (and why the used one differs)
    assert line.startswith("requested 0.2, used ") and line.count("requested") == 1
    used = float(line.split("used ")[1].split(",")[0])
    certified = float(line.split("certified ")[1].split(" ")[0])
    assert 0.2 < certified <= used + 1e-4 and "not reachable" in line
    assert report.condition("stabilizability").detail.startswith("requested 0.9, used 0.9000, certified 0.9")


def test_no_common_lyapunov_function_is_named_as_the_cause():
    # each mode stable (so stabilizable and detectable on its own), but no common quadratic Lyapunov function
    SW = [[[0.959, -1.2], [0.196, -0.267]], [[-0.213, -0.101], [-0.949, -0.109]]]
    modes = [{"A": A, "B": [[0.0], [0.0]], "C": [[0.0, 0.0]], "Ag": [[0.5]], "Eg": [[0.0]], "D": [[0.0], [0.0]]}
             for A in SW]
    spec = _plain_spec(modes)
    with pytest.raises(NotSolvableError) as info:
        synthesize(spec)
    for key, word in (("stabilizability", "stabilizable"), ("detectability", "detectable")):
        detail = info.value.report.condition(key).detail
        assert f"every mode is {word} on its own" in detail and "common quadratic Lyapunov function" in detail
        assert "does not reveal" not in detail


def test_wrong_argument_types_are_named(example_spec):
    from plant_fmu.errors import ParameterTypeError

    with pytest.raises(ParameterTypeError, match=r"^spec must be a SwitchingSystem \(load_spec\(path\) reads a spec "
                                                 r"file\); got str 'spec.json'$"):
        synthesize("spec.json")
    with pytest.raises(TypeError, match=r"^options must be a SynthesisOptions .*; got str 'fast'$"):
        synthesize(example_spec, "fast")


@pytest.mark.parametrize("value", ["abc", "-1", "1.5"])
def test_a_bad_blas_thread_count_is_refused(value, example_spec, monkeypatch):
    from plant_fmu.errors import ConfigError

    monkeypatch.setenv("SWREG_BLAS_THREADS", value)
    with pytest.raises(ConfigError, match=r"^SWREG_BLAS_THREADS must be a number of threads \(0 leaves BLAS "
                                          rf"alone\); got '{value}'$"):
        synthesize(example_spec)
