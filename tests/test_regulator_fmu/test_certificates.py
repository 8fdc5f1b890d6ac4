"""Tolerance policy, both certificate kinds, coordinate-robust search, JSR search and engine hooks."""

import itertools

import cvxpy as cp
import numpy as np
import pytest

from helpers.systems import different_steady_states, fewer_inputs_than_outputs, near_boundary_spec
from plant_fmu import NotSolvableError, SpecError
from plant_fmu.errors import LMISizeError
from regulator_fmu import (DecayRateWarning, Design, SynthesisOptions, check_solvability, find_common_lyapunov,
                           find_switched_lyapunov, jsr_lower_bound, sdp, synthesize, verify)
from regulator_fmu.certificates import (COND_MAX, RATE_MARGIN, check_certificate, check_switched_certificate,
                                        switched_lyapunov_rate)
from regulator_fmu.closed_loop import closed_loop_matrices
from regulator_fmu.jsr import _is_lyndon, search_words
from regulator_fmu.numerics import balancing as _balance

# a pair stable under arbitrary switching with no common quadratic Lyapunov function
# (found by search; Clarabel confirms the common LMI infeasible even at rate 1 below)
SW1 = np.array([[0.959, -1.2], [0.196, -0.267]])
SW2 = np.array([[-0.213, -0.101], [-0.949, -0.109]])


def _triangular(c):
    """Upper-triangular pair: JSR = largest diagonal entry = 0.9; a common P exists, cond ~ 1e9 at c = 30."""
    return [np.array([[0.9, c, 0], [0, 0.5, c], [0, 0, 0.8]]), np.array([[0.5, 0, c], [0, 0.9, 0], [0, 0, 0.7]])]


# --- the tolerance policy -------------------------------------------------------------------------------------

def test_policy_rate_margin_analytic():
    P = np.eye(2)
    ok = check_certificate(P, [np.diag([0.5, 0.9])])
    assert ok.ok and ok.rate == pytest.approx(0.9, rel=1e-12) and ok.reason == ""
    near = check_certificate(P, [np.diag([0.5, 1.0 - RATE_MARGIN / 10])])
    assert not near.ok and "within the margin of 1" in near.reason
    assert near.rate == pytest.approx(1.0 - RATE_MARGIN / 10, abs=1e-12)
    unstable = check_certificate(P, [np.diag([0.5, 1.2])])
    assert not unstable.ok and "above 1: no contraction is certified" in unstable.reason


def test_policy_condition_number():
    P = np.diag([1.0, 10 * COND_MAX])
    chk = check_certificate(P, [0.5 * np.eye(2)])
    assert chk.rate == pytest.approx(0.5, rel=1e-12)  # the rate is fine, the matrix is not trusted
    assert not chk.ok and "condition number" in chk.reason
    assert chk.condition == pytest.approx(10 * COND_MAX, rel=1e-9)


@pytest.mark.parametrize("lam", [0.99, 0.99999])
def test_synthesis_and_verify_agree_near_the_boundary(lam):
    """Best reachable rate = lam (a decoupled state): synthesis certifies, and verify certifies it too."""
    spec = near_boundary_spec(lam)
    with pytest.warns(DecayRateWarning):
        design = synthesize(spec)
    assert lam <= design.certificates["rate_loop"] <= 1 - RATE_MARGIN
    v = verify(spec, design)
    assert v.certified, v.text()
    assert v.jsr_upper <= 1 - RATE_MARGIN and v.jsr_lower == pytest.approx(lam, abs=1e-9)


def test_rate_within_margin_of_one_is_not_certified():
    spec = near_boundary_spec(1.0 - RATE_MARGIN / 10)
    with pytest.raises(NotSolvableError) as info:
        synthesize(spec)
    failed = info.value.report.failed
    assert [c.key for c in failed] == ["stabilizability", "detectability"]
    assert f"rates within {RATE_MARGIN:g} of 1 are not certified" in failed[0].detail


# --- common quadratic: coordinate-robust search ----------------------------------------------------------------

def test_badly_conditioned_common_certificate_found_by_balancing():
    As = _triangular(30.0)
    P, rate = find_common_lyapunov(As)
    assert 0.9 <= rate <= 0.91  # JSR = 0.9 (triangular), so no rate below 0.9 can be certified
    w = np.linalg.eigvalsh(P)
    assert w[0] > 0 and w[-1] / w[0] > 1e8  # the certificate is badly conditioned in these coordinates
    # the check was made in balanced coordinates D^-1 A D (D powers of 2): P~ = D P D is well conditioned
    # and certifies the balanced pair with the same rate
    D = _balance(As)
    assert set(np.log2(D)) <= set(range(-20, 21))
    Pt = P * D[:, None] * D[None, :]
    chk = check_certificate(Pt, [A / D[:, None] * D[None, :] for A in As])
    assert chk.ok and chk.condition < 1e8 and chk.rate == pytest.approx(rate, rel=1e-9)


def test_verify_reports_the_certificate_kinds(example_spec):
    """A 'regulator' not connected to the plant, whose own dynamics is (SW1, SW2) or a common-P pair."""
    def design(N):
        nr = N[0].shape[0]
        return Design(N=N, M=tuple(np.zeros((nr, 2)) for _ in N), L=tuple(np.zeros((3, nr)) for _ in N),
                      K=tuple(np.zeros((3, 2)) for _ in N), sampling_time=0.1)

    v = verify(example_spec, design((SW1, SW2)))
    assert v.stable_certified and v.certificate_kind == "switched quadratic"
    assert len(v.lyapunov_matrices) == 2 and v.lyapunov is None
    assert v.jsr_lower <= v.jsr_upper < 1
    assert not v.certified and not v.regulates  # u = 0 does not regulate
    loops = [np.block([[mo.A, np.zeros((6, 2))], [np.zeros((2, 6)), N]]) for mo, N in zip(example_spec.modes,
                                                                                           (SW1, SW2))]
    assert check_switched_certificate(v.lyapunov_matrices, loops).ok
    v = verify(example_spec, design((0.5 * np.eye(2), np.diag([0.3, 0.6]))))
    assert v.stable_certified and v.certificate_kind == "common quadratic" and len(v.lyapunov_matrices) == 1


# --- switched quadratic ----------------------------------------------------------------------------------------

def test_switched_certificate_where_no_common_one_exists():
    As = [SW1, SW2]
    assert find_common_lyapunov(As) is None
    # a second solver agrees: no P >= I with P - A_i^T P A_i >= 0 (rate 1, non-strict)
    P = cp.Variable((2, 2), symmetric=True)
    prob = cp.Problem(cp.Minimize(0), [P >> np.eye(2)] + [P - A.T @ P @ A >> 0 for A in As])
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == cp.INFEASIBLE
    Ps, rate = find_switched_lyapunov(As)
    assert rate == pytest.approx(switched_lyapunov_rate(Ps, As), rel=1e-12)
    lower = jsr_lower_bound(As, depth=10)[0]
    assert lower <= rate < 1  # the rate bounds the JSR from above
    for i, A in enumerate(As):
        for Pj in Ps:
            assert np.linalg.eigvalsh(A.T @ Pj @ A - rate ** 2 * Ps[i])[-1] <= 1e-9 * np.linalg.norm(Ps[i])


def test_switched_rate_analytic():
    # P_i = I: rate = largest spectral norm
    As = [np.diag([0.5, 0.2]), np.array([[0.0, 0.7], [0.0, 0.0]])]
    assert switched_lyapunov_rate([np.eye(2), np.eye(2)], As) == pytest.approx(0.7, rel=1e-12)
    assert switched_lyapunov_rate([np.eye(2), -np.eye(2)], As) == float("inf")


# --- the JSR search ---------------------------------------------------------------------------------------------

def test_lyndon_words():
    assert _is_lyndon((1,)) and _is_lyndon((1, 2)) and _is_lyndon((1, 1, 2))
    assert not _is_lyndon((1, 2, 1, 2)) and not _is_lyndon((2, 1)) and not _is_lyndon((1, 1))


def test_witness_word_is_primitive():
    # rho(A1 A2)^(1/2) = 0.7 * golden ratio is the JSR; (1 2 1 2), (1 2 1 2 1 2) give the same value
    a = 0.7
    As = [a * np.array([[1.0, 1.0], [0.0, 1.0]]), a * np.array([[1.0, 0.0], [1.0, 1.0]])]
    bound, word, depth = jsr_lower_bound(As, depth=8)
    assert word == (1, 2) and depth == 8
    assert bound == pytest.approx(a * (1 + np.sqrt(5)) / 2, rel=1e-12)


@pytest.mark.parametrize("depth", [0, -3, 2.5, True])
def test_bad_depth_is_refused(example_spec, example_design, depth):
    with pytest.raises(SpecError, match="the JSR depth must be a positive integer"):
        verify(example_spec, example_design, depth=depth)


def test_jsr_search_is_time_bounded(example_spec, example_design):
    # a clock that ticks once a reading (no wall clock involved): first count the readings of complete searches
    # of each length, then a budget of 200.5 ticks must stop inside the first length that needs more
    As = [c[0] for c in closed_loop_matrices(example_spec, example_design)]
    readings = []
    for k in range(1, 12):
        ticks = itertools.count()
        search_words(As, depth=k, max_seconds=1e9, clock=ticks.__next__)
        readings.append(next(ticks) - 1)  # the one before the search starts does not count
    expected = max(k for k, n in enumerate(readings, 1) if n <= 200)
    assert 1 < expected < 11
    assert jsr_lower_bound(As, depth=40, max_seconds=200.5, clock=itertools.count().__next__)[2] == expected
    v = verify(example_spec, example_design, depth=40, max_seconds=0.2)
    assert not v.jsr_complete and v.depth_requested == 40 and 1 <= v.depth < 40
    assert "time budget ran out" in v.text() and v.certified  # the certificate does not need the JSR search


# --- engine hooks: cheap checks first, size estimate, progress ----------------------------------------------------

@pytest.mark.parametrize("make", [fewer_inputs_than_outputs, different_steady_states])
def test_no_lmi_when_cheap_conditions_fail(make, monkeypatch):
    calls = []
    real = sdp.solve_lmi
    monkeypatch.setattr(sdp, "solve_lmi", lambda *a, **k: calls.append(1) or real(*a, **k))
    report = check_solvability(make(0))
    assert calls == []
    assert report.condition("stabilizability").detail.startswith("not computed")
    # the same counter sees the LMIs of a solvable system
    check_solvability(near_boundary_spec(0.5))
    assert len(calls) >= 2


def test_too_large_lmi_is_refused(example_spec, monkeypatch):
    monkeypatch.setattr(sdp, "available_memory", lambda: 10_000)
    with pytest.raises(LMISizeError, match=r"internal dynamics: the LMI has 10 unknowns \(1 matrix variable of order "
                       r"4\) and 2 blocks up to order 3; it needs about [\d.]+ [KMG]iB \(its Schur complement is "
                       r"10 x 10\), more than 80% of the 9.8 KiB available"):
        synthesize(example_spec)
    design = synthesize(example_spec, SynthesisOptions(force=True))
    assert verify(example_spec, design).certified


def test_progress_callback_and_no_printing(example_spec, capsys):
    seen = []
    design = synthesize(example_spec, progress=lambda phase, t: seen.append((phase, t)))
    verify(example_spec, design, progress=lambda phase, t: seen.append((phase, t)))
    phases = [p for p, _ in seen]
    for p in ("regulator equations", "state-feedback LMI", "output-injection LMI", "loop certificate",
              "JSR lower bound"):
        assert p in phases
    times = [t for _, t in seen[:phases.index("JSR lower bound")]]
    assert times == sorted(times) and all(t >= 0 for t in times)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""


def test_singular_certificate_is_refused_not_a_crash():
    from regulator_fmu.certificates import _rate_pair, check_certificate

    assert _rate_pair(np.diag([1.0, 0.0]), np.eye(2), np.eye(2)) == float("inf")  # eigh's Cholesky fails
    chk = check_certificate(np.array([[1.0, np.nan], [np.nan, 1.0]]), [np.eye(2)])
    assert not chk.ok and "not positive definite" in chk.reason
