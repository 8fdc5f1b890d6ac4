"""Certificates as proofs (issue 15): exact/verified arithmetic, the cases that fooled the float checks."""

import numpy as np
import pytest

from helpers.systems import _complete, _modes, _plain_spec
from plant_fmu import SwregError
from plant_fmu.spec import spec_from_dict
from regulator_fmu import Design, SynthesisOptions, prove_common, prove_switched, synthesize, verify
from regulator_fmu.closed_loop import closed_loop_matrices, error_coordinates, exact_loop_matrices, sub
from regulator_fmu.proof import exact, is_positive_definite_exact

SW1 = np.array([[0.959, -1.2], [0.196, -0.267]])
SW2 = np.array([[-0.213, -0.101], [-0.949, -0.109]])


# --- the primitives --------------------------------------------------------------------------------------------

def test_verified_cholesky_and_exact_ldl_agree():
    rng = np.random.default_rng(0)
    for d in (1, 3, 8, 12):
        X = rng.standard_normal((d, d))
        for shift in (1e-3, -1e-3, 1.0):
            w = np.linalg.eigvalsh(X @ X.T)
            Q = exact(X @ X.T - (w[0] - shift) * np.eye(d))  # smallest eigenvalue ~ shift
            ldl = is_positive_definite_exact(Q, method="ldl")
            assert ldl == (shift > 0)
            assert is_positive_definite_exact(Q, method="cholesky") in (ldl, False)  # never a false "yes"
            assert is_positive_definite_exact(Q) == ldl


def test_tiny_margin_decided_exactly():
    # P = I, A = diag(1 - 2^-40, 0.5): ||A||_P = 1 - 2^-40 exactly; a rate a hair above is proved, one below is not
    A = np.diag([1 - 2.0 ** -40, 0.5])
    ok = prove_common(np.eye(2), [A], 0.9, ceiling=1 - 2.0 ** -41)
    assert ok.ok and ok.rate == 1 - 2.0 ** -41
    assert not prove_common(np.eye(2), [A], 0.9, ceiling=1 - 2.0 ** -40 - 2.0 ** -50).ok
    assert not prove_common(np.eye(2), [np.diag([1.0 + 2.0 ** -40, 0.5])], 1.0, ceiling=1.0).ok


def test_switched_proof():
    from regulator_fmu import find_switched_lyapunov

    Ps, rate = find_switched_lyapunov([SW1, SW2])
    proof = prove_switched(Ps, [SW1, SW2], rate, ceiling=1 - 1e-6)
    assert proof.ok and rate <= proof.rate < 1 and "verified Cholesky" in proof.method


# --- loops built from the issue's descriptions -------------------------------------------------------------

def _one_state_loop(N_modes, S, Ts=0.1):
    """Plant x+ = 0.5 x, B = 0, e = -x (block-triangular loop); regulator N_i, M = 0, L = 0; certificate S."""
    nr = N_modes[0].shape[0]
    modes = [{"A": [[0.5]], "B": [[0.0]], "C": [[1.0]], "Ag": np.eye(nr - 1), "Eg": np.zeros((1, nr - 1)),
              "D": np.zeros((1, nr - 1))} for _ in N_modes]
    spec = _plain_spec(modes, Ts)
    design = Design(N=tuple(N_modes), M=tuple(np.zeros((nr, 1)) for _ in N_modes),
                    L=tuple(np.zeros((1, nr)) for _ in N_modes), K=tuple(np.zeros((1, 1)) for _ in N_modes),
                    sampling_time=Ts, certificates={"P_feedback": [[1.0]], "S_observer": np.asarray(S).tolist()})
    return spec, design


def _true_radius(A):
    """Rigorous spectral radius enclosure of the double matrix A (interval arithmetic, independent of verify)."""
    import flint

    old = flint.ctx.prec
    flint.ctx.prec = 256
    try:
        ev = flint.acb_mat(exact(A)).eig(multiple=True)
        return max(abs(e) for e in ev)
    finally:
        flint.ctx.prec = old


def test_issue_unstable_loop_with_a_certificate_is_not_certified():
    # N = T^-1 diag(1 + 3e-8, a) T, cond(T) ~ 7e4, rounded to double; the design carries P = T^T T (cond ~ 5e9)
    rng = np.random.default_rng(15)
    U, _, Vt = np.linalg.svd(rng.standard_normal((2, 2)))
    T = U @ np.diag([1.0, 1.0 / 7e4]) @ Vt
    N = np.linalg.solve(T, np.diag([1 + 3e-8, 0.6]) @ T)
    assert _true_radius(N) > 1  # the rounded loop is unstable
    spec, design = _one_state_loop([N, N], T.T @ T)
    v = verify(spec, design)
    assert not v.certified and not v.stable_certified and v.jsr_upper is None
    assert v.jsr_lower >= 1 and "unstable" in v.reason and "cannot be valid" in v.reason


@pytest.mark.parametrize("log_cond", [0, 2, 4, 6, 8, 10, 12])
def test_rho_1_plus_1e_8_never_certified_in_any_coordinates(log_cond):
    lam = 1 + 1e-8
    if log_cond <= 6:  # dense coordinates: rounding moves the eigenvalue by far less than 1e-8
        rng = np.random.default_rng(log_cond)
        U, _, Vt = np.linalg.svd(rng.standard_normal((2, 2)))
        T = U @ np.diag([1.0, 10.0 ** -log_cond]) @ Vt
        N = np.linalg.solve(T, np.diag([lam, 0.5]) @ T)
    else:  # exact: triangular with a coupling 10^log_cond (eigenvector condition ~ 2 * 10^log_cond)
        T = np.array([[1.0, 0.0], [0.0, 10.0 ** -log_cond]])
        N = np.array([[lam, 10.0 ** log_cond], [0.0, 0.5]])
    assert _true_radius(N) > 1 + 5e-9
    # also with a certificate that a float check in bad coordinates might accept
    spec, design = _one_state_loop([N, N.copy()], T.T @ T)
    v = verify(spec, design, depth=4)
    assert not v.certified and not v.stable_certified and v.jsr_lower >= 1


def test_example_certificate_is_well_conditioned_and_proved(example_spec, example_design):
    v = verify(example_spec, example_design)
    assert v.certified and v.certificate_kind == "block-triangular" and v.condition_number <= 1e6
    assert "verified Cholesky" in v.proof
    # same rates as requested (0.9 each), and an independent exact LDL^T of each block inequality
    rate = example_design.certificates["rate_loop"]
    assert 0.9 <= rate <= 0.9001 and v.jsr_upper == rate
    P1, S = (exact(X) for X in v.lyapunov_matrices)
    n, nr = example_spec.n, example_design.nr
    T, Ti = error_coordinates(n, nr)
    r2 = exact(np.array([[rate]]))[0, 0] ** 2
    for Aq in exact_loop_matrices(example_spec, example_design):
        M = T * Aq * Ti
        F, H = sub(M, range(n), range(n)), sub(M, range(n, n + nr), range(n, n + nr))
        assert is_positive_definite_exact(r2 * P1 - F.transpose() * P1 * F, method="ldl")
        assert is_positive_definite_exact(r2 * S - H.transpose() * S * H, method="ldl")


def _mode_dependent_spec(seed=0, spread=0.3, n=15, m=3, p=3, N=3):
    """n = 15, 3 modes, 3 outputs, ramps whose slope depends on the mode; D_i completed for a common Π."""
    rng = np.random.default_rng(seed)
    As, Bs, C = _modes(n, m, p, N, rng, spread=spread)
    ng = 2 * p
    d = _complete(As, Bs, C, np.eye(ng), np.zeros((p, ng)), rng).to_dict()
    Pi = (np.linalg.pinv(C) @ np.kron(np.eye(p), [[1.0, 0.0]])
          + 0.5 * np.linalg.svd(C)[2][p:].T @ rng.standard_normal((n - p, ng)))
    G0 = rng.standard_normal((m, ng))
    for i, (A, B) in enumerate(zip(As, Bs), start=1):
        Ag = np.kron(np.eye(p), [[1.0, 1.0 + 0.5 * (i - 1)], [0.0, 1.0]])
        G = G0 + 0.02 * rng.standard_normal(G0.shape)
        d["modes"][str(i)].update(Ag=Ag.tolist(), Eg=(C @ Pi).tolist(), D=(Pi @ Ag - A @ Pi - B @ G).tolist())
    return spec_from_dict(d)


def test_block_triangular_loop_certified_block_by_block():
    # before: check_solvability passes, synthesize raised SolverError (diag(P1, kS) had cond 2.2e16)
    import warnings

    from cosim.reference.loop import simulate_closed_loop

    spec = _mode_dependent_spec()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        design = synthesize(spec, SynthesisOptions(feedback_alpha=0.3, observer_alpha=0.3))
    c = design.certificates
    assert c["rate_loop"] < 1 and c["rate_loop"] >= max(c["rate_feedback"], c["rate_observer"]) - 1e-9
    v = verify(spec, design, depth=3)
    assert v.certified and v.certificate_kind == "block-triangular", v.text()
    rng = np.random.default_rng(0)
    sigma = rng.integers(1, 4, size=400)
    res = simulate_closed_loop(spec, design, sigma, rng.standard_normal(spec.n), rng.standard_normal(spec.ng),
                               np.zeros(design.nr))
    assert np.linalg.norm(res.e[-1]) < 1e-8 * np.linalg.norm(res.e[0])


# --- no numerical failure escapes ------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", ["singular", "nan", "indefinite"])
def test_broken_certificates_never_crash_verify(example_spec, example_design, bad):
    cert = dict(example_design.certificates)
    S = np.array(cert["S_observer"])
    if bad == "singular":
        w, V = np.linalg.eigh(S)
        w[0] = 1e-300
        S = V @ np.diag(w) @ V.T
    elif bad == "nan":
        S[0, 0] = np.nan
    else:
        S = -S
    cert["S_observer"] = S.tolist()
    d = Design(N=example_design.N, M=example_design.M, L=example_design.L, K=example_design.K,
               sampling_time=example_design.sampling_time, F_e=example_design.F_e, G_e=example_design.G_e,
               Pi=example_design.Pi, certificates=cert)
    v = verify(example_spec, d, depth=3)  # the block proof fails with its reason; the LMI certifies the loop
    assert v.certified and v.certificate_source.startswith("lmi")
    assert "structured certificate" in v.reason or v.reason == ""


def test_huge_or_nan_gains_never_crash_verify(example_spec, example_design):
    huge = Design(N=tuple(N * 1e300 for N in example_design.N), M=example_design.M, L=example_design.L,
                  K=example_design.K, sampling_time=example_design.sampling_time)
    v = verify(example_spec, huge, depth=3)
    assert not v.certified
    nan = Design(N=tuple(np.full_like(N, np.nan) for N in example_design.N), M=example_design.M,
                 L=example_design.L, K=example_design.K, sampling_time=example_design.sampling_time)
    with pytest.raises(SwregError, match="non-finite"):
        verify(example_spec, nan, depth=3)


def test_closed_loop_matrices_one_home(example_spec, example_design):
    from cosim.reference.batch import ClosedLoop

    loop = ClosedLoop.from_design(example_spec, example_design)
    n, ng = example_spec.n, example_spec.ng
    keep = np.r_[0:n, n + ng:loop.Phi.shape[1]]
    for i, (A_cl, *_rest) in enumerate(closed_loop_matrices(example_spec, example_design)):
        np.testing.assert_allclose(loop.Phi[i][np.ix_(keep, keep)], A_cl, atol=1e-15)
