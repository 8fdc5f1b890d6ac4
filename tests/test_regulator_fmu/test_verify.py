import dataclasses

import numpy as np
import pytest

from regulator_fmu import Design, jsr_lower_bound, lyapunov_rate, verify


def test_jsr_lower_bound_known_pair():
    # each matrix has spectral radius 0.7, but the JSR is 0.7 * golden ratio > 1
    a = 0.7
    A1, A2 = a * np.array([[1.0, 1.0], [0.0, 1.0]]), a * np.array([[1.0, 0.0], [1.0, 1.0]])
    bound, word, depth = jsr_lower_bound([A1, A2], depth=6)
    assert bound == pytest.approx(a * (1 + np.sqrt(5)) / 2, rel=1e-12)
    assert sorted(word) == [1, 2] and bound > 1


def test_lyapunov_rate_analytic():
    A = np.diag([0.5, -0.8])
    assert lyapunov_rate(np.eye(2), [A]) == pytest.approx(0.8, rel=1e-12)
    assert lyapunov_rate(-np.eye(2), [A]) == float("inf")


def _design_like(example_design, **kw):
    return dataclasses.replace(example_design, F_e=None, G_e=None, F_x=None, Gamma=None, Pi=None,
                               certificates=None, **kw)


def test_unstable_regulator_is_rejected_with_witness(example_spec, example_design):
    nr = example_design.nr
    N = tuple(1.1 * np.eye(nr) for _ in range(2))
    M = tuple(np.zeros((nr, 2)) for _ in range(2))
    L = tuple(np.zeros((3, nr)) for _ in range(2))
    K = tuple(np.zeros((3, 2)) for _ in range(2))
    bad = Design(N=N, M=M, L=L, K=K, sampling_time=0.1)
    v = verify(example_spec, bad)
    assert not v.certified and not v.stable_certified and v.jsr_upper is None
    assert v.jsr_lower == pytest.approx(1.1, rel=1e-12) and v.jsr_lower >= 1
    # every word has rho^(1/k) = 1.1 (the regulator block is 1.1 I): the first, shortest word is the witness
    assert v.witness == (1,)
    assert "JSR lower bound 1.100000" in v.reason and v.certificate_kind == "none"


def test_switching_instability_is_found(example_spec, example_design):
    """Modes stable one by one, unstable under switching: the witness word alternates."""
    a = 0.7
    A1, A2 = a * np.array([[1.0, 1.0], [0.0, 1.0]]), a * np.array([[1.0, 0.0], [1.0, 1.0]])
    # a 'regulator' whose own dynamics is that pair, not connected to the plant
    zeros = dict(M=tuple(np.zeros((2, 2)) for _ in range(2)), L=tuple(np.zeros((3, 2)) for _ in range(2)),
                 K=tuple(np.zeros((3, 2)) for _ in range(2)))
    v = verify(example_spec, Design(N=(A1, A2), sampling_time=0.1, **zeros))
    assert not v.certified
    assert v.jsr_lower > 1 and sorted(set(v.witness)) == [1, 2]


def test_non_regulating_regulator(example_spec, example_design):
    """u = 0: the plant is stable, so the loop is, but the error does not vanish."""
    nr = 1
    zero = Design(N=tuple(np.zeros((nr, nr)) for _ in range(2)), M=tuple(np.zeros((nr, 2)) for _ in range(2)),
                  L=tuple(np.zeros((3, nr)) for _ in range(2)), K=tuple(np.zeros((3, 2)) for _ in range(2)),
                  sampling_time=0.1)
    v = verify(example_spec, zero)
    assert v.stable_certified and not v.regulates and not v.certified
    assert v.structural_residual > 1e-3


def test_published_observer_inside_a_regulator(example_spec, example_json, example_design):
    """The regulator built with the paper's own G_e is certified too (by the LMI route)."""
    Ae, Be, Ee = example_spec.extended()
    G = [np.array(example_json["published"]["G_e"][str(i + 1)]) for i in range(2)]
    N = tuple(Ae[i] + Be[i] @ example_design.F_e[i] + G[i] @ Ee[i] for i in range(2))
    design = _design_like(example_design, N=N, M=tuple(-g for g in G))
    v = verify(example_spec, design)
    assert v.certified and v.certificate_source == "lmi"
    # the published G_e are rounded to 4 decimals: the structure still holds exactly,
    # since e -> 0 relies on Π and F_e, not on G_e
    assert v.structural_residual < 1e-10


@pytest.mark.parametrize("args,expected", [
    (("spec.json", "DESIGN"), "spec must be a SwitchingSystem (load_spec(path) reads a spec file); got str"),
    (("SPEC", None), "design must be a Design (load_design(path) reads a design file); got NoneType None"),
])
def test_wrong_argument_types_are_named(args, expected, example_spec, example_design):
    from plant_fmu.errors import ParameterTypeError

    real = {"SPEC": example_spec, "DESIGN": example_design}
    with pytest.raises(ParameterTypeError) as info:
        verify(*(real.get(a, a) if isinstance(a, str) else a for a in args))
    assert str(info.value).startswith(expected) and isinstance(info.value, TypeError)


@pytest.mark.parametrize("seconds", [-1, float("nan"), float("inf"), 0])
def test_the_jsr_time_budget_must_be_positive_and_finite(seconds, example_spec, example_design):
    from plant_fmu.errors import SpecError

    with pytest.raises(SpecError, match=r"^max_seconds must be a positive finite number of seconds"):
        verify(example_spec, example_design, max_seconds=seconds)
