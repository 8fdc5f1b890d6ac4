"""The worked example of Zattoni, Perdon and Conte (2013): the published numbers."""

import numpy as np
import pytest
from scipy.linalg import subspace_angles

from cosim import simulate_closed_loop
from regulator_fmu import check_solvability, find_common_lyapunov, solve_regulator_equations, verify
from regulator_fmu import subspaces as sp


@pytest.fixture(scope="module")
def report(example_spec):
    return check_solvability(example_spec)


def _published(example_json, key):
    return np.array(example_json["published"][key]["value"], dtype=float)


def test_V_R_star(report, example_json, example_spec):
    V = report.V_R_star
    assert V.shape == (10, 8)
    Ae, Be, Ee = example_spec.extended()
    K = sp.intersection(*[sp.kernel(E) for E in Ee])
    assert sp.equal(V, K)  # V*_R = ker E_e
    angles = np.degrees(subspace_angles(V, _published(example_json, "V_R_star")))
    assert angles.max() < 0.01  # published with 4 decimals
    for A, B in zip(Ae, Be):  # robust controlled invariance, checked directly
        W = A @ V
        R = np.hstack([V, B])
        coeff = np.linalg.lstsq(R, W, rcond=None)[0]
        assert np.linalg.norm(R @ coeff - W) < 1e-12


def test_condition_i_and_intersection(report, example_spec):
    assert report.condition("i").holds
    P = sp.plant_subspace(6, 4)
    assert sp.dim(sp.subspace_sum(report.V_R_star, P)) == 10
    assert sp.dim(sp.intersection(report.V_R_star, P)) == 4


def test_regulator_equations(example_spec, example_json):
    eqs = solve_regulator_equations(example_spec)
    assert (eqs.unknowns, eqs.rank) == (48, 48) and eqs.unique
    assert eqs.residual < 1e-10
    for i, mo in enumerate(example_spec.modes):  # residuals computed here, not by the solver
        r1 = mo.A @ eqs.Pi + mo.B @ eqs.Gammas[i] + mo.D - eqs.Pi @ mo.Ag
        r2 = mo.C @ eqs.Pi - mo.Eg
        assert np.abs(r1).max() < 1e-10 and np.abs(r2).max() < 1e-10
    V = np.vstack([eqs.Pi, np.eye(4)])
    assert np.degrees(subspace_angles(V, _published(example_json, "V"))).max() < 0.01


def test_assumption_1_published_Q(example_spec, example_json):
    Q = _published(example_json, "Q_assumption1")
    assert np.linalg.eigvalsh(Q)[0] > 0
    for mo in example_spec.modes:
        assert np.linalg.eigvalsh(mo.A.T @ Q @ mo.A - Q)[-1] < 0


def test_published_observer_gains_are_quadratically_stable(example_spec, example_json):
    Ae, _, Ee = example_spec.extended()
    closed = [Ae[i] + np.array(example_json["published"]["G_e"][str(i + 1)]) @ Ee[i] for i in range(2)]
    found = find_common_lyapunov(closed)
    assert found is not None
    P, rate = found
    assert rate < 1
    assert np.linalg.eigvalsh(P)[0] > 0
    for A in closed:  # the certificate, re-checked here by eigenvalues
        assert np.linalg.eigvalsh(A.T @ P @ A - P)[-1] < 0


def test_synthesized_regulator_is_certified(example_spec, example_design):
    v = verify(example_spec, example_design)
    assert v.certified and v.stable_certified and v.regulates
    assert v.structural_residual < 1e-10
    assert v.jsr_lower <= v.jsr_upper < 1
    from regulator_fmu import closed_loop_matrices
    # proved block by block, from well-conditioned feedback and observer matrices
    assert v.certificate_kind == "block-triangular" and v.condition_number <= 1e6
    P1, S = v.lyapunov_matrices
    n, nr = example_spec.n, example_design.nr
    T = np.eye(n + nr)
    T[n:2 * n, :n] = -np.eye(n)  # (z, eps) = (x, x_r - [x; 0])
    for A_cl, *_ in closed_loop_matrices(example_spec, example_design):
        Mz = T @ A_cl @ np.linalg.inv(T)
        F, H = Mz[:n, :n], Mz[n:, n:]
        assert np.abs(Mz[n:, :n]).max() < 1e-12  # block-triangular up to rounding
        assert np.linalg.eigvalsh(F.T @ P1 @ F - P1)[-1] < 0 and np.linalg.eigvalsh(H.T @ S @ H - S)[-1] < 0
    # the regulator has the paper's structure
    Ae, Be, Ee = example_spec.extended()
    for i in range(2):
        np.testing.assert_allclose(example_design.N[i], Ae[i] + Be[i] @ example_design.F_e[i]
                                   + example_design.G_e[i] @ Ee[i], atol=1e-14)
        np.testing.assert_array_equal(example_design.M[i], -example_design.G_e[i])
        assert not np.any(example_design.K[i])


def test_error_vanishes_under_the_papers_sigma(example_spec, example_design):
    res = simulate_closed_loop(example_spec, example_design)
    e0 = np.linalg.norm(res.e[0])
    assert e0 > 0.5
    assert np.linalg.norm(res.e[-1]) < 1e-6 * e0
    # visible through the first switch, small by the second
    assert np.abs(res.e[:30]).max() > 0.1 and np.abs(res.e[70:]).max() < 1e-3 * e0


def test_error_vanishes_under_random_switching(example_spec, example_design):
    rng = np.random.default_rng(2013)
    worst = 0.0
    for _ in range(200):
        n = 200
        if rng.random() < 0.5:
            sigma = rng.integers(1, 3, size=n)  # i.i.d. modes
        else:  # random dwell times
            sigma = np.repeat(rng.integers(1, 3, size=n), rng.integers(1, 15, size=n))[:n]
        x0, xg0, xr0 = rng.standard_normal(6), rng.standard_normal(4), rng.standard_normal(10)
        res = simulate_closed_loop(example_spec, example_design, sigma, x0, xg0, xr0)
        e0 = max(np.linalg.norm(res.e[0]), 1e-3)
        worst = max(worst, np.linalg.norm(res.e[-1]) / e0)
    assert worst < 1e-6
