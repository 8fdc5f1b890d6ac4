"""The structured LMI solver against explicit formulas and against Clarabel."""

import cvxpy as cp
import numpy as np
import pytest

from regulator_fmu.certificates import lyapunov_rate
from regulator_fmu.sdp import LMIProblem, Term, _Structured, solve_lmi


def test_schur_complement_matches_the_explicit_sum():
    """H[a, b] = sum_k tr(F_k(E_a) T_k F_k(E_b) T_k), computed term by term."""
    rng = np.random.default_rng(1)
    n, r = 4, 3
    prob = LMIProblem(dims=(n, n), constraints=(
        (Term(0, 1.0, rng.standard_normal((r, n))), Term(1, -0.7, rng.standard_normal((r, n)))),
        (Term(1, 1.0, rng.standard_normal((n, n))), Term(0, -1.0, np.eye(n)))))
    s = _Structured(prob)
    Ts = []
    for k in s.orders:
        X = rng.standard_normal((k, k))
        Ts.append(X @ X.T + np.eye(k))
    H = s.schur(Ts)
    basis = [s.apply(s.mats(e)) for e in np.eye(s.nx)]
    explicit = np.array([[sum(np.trace(Fa @ T @ Fb @ T) for Fa, Fb, T in zip(basis[a], basis[b], Ts))
                          for b in range(s.nx)] for a in range(s.nx)])
    np.testing.assert_allclose(H, explicit, rtol=1e-12, atol=1e-12 * np.abs(explicit).max())


def test_common_lyapunov_lmi_agrees_with_clarabel():
    rng = np.random.default_rng(0)
    n, a = 6, 0.999
    As = [rng.standard_normal((n, n)) for _ in range(3)]
    As = [0.6 * A / np.max(np.abs(np.linalg.eigvals(A))) for A in As]
    cons = tuple((Term(0, 1.0, A.T), Term(0, -a * a, np.eye(n))) for A in As)
    res = solve_lmi(LMIProblem(dims=(n,), constraints=cons, eps=1e-7))
    assert res.status == "optimal"
    P = res.X[0]
    assert lyapunov_rate(P, As) < a and np.linalg.eigvalsh(P)[0] >= 1 - 1e-6
    Q = cp.Variable((n, n), symmetric=True)
    ref = cp.Problem(cp.Minimize(cp.trace(Q) / n), [Q >> np.eye(n)]
                     + [a * a * Q - A.T @ Q @ A >> 1e-7 * np.eye(n) for A in As])
    ref.solve(solver=cp.CLARABEL)
    assert ref.status == cp.OPTIMAL
    assert np.trace(P) / n == pytest.approx(ref.value, rel=1e-5)


def test_infeasible_lmi_is_reported():
    # rho(2 I) = 2: no P with 4 P - a^2 P < 0 for a < 2
    cons = ((Term(0, 1.0, 2.0 * np.eye(2)), Term(0, -0.81, np.eye(2))),)
    res = solve_lmi(LMIProblem(dims=(2,), constraints=cons), reltol=1e-8, feastol=1e-9)
    assert res.X is None and res.status == "primal infeasible"


def test_the_memory_refusal_names_the_sizes_and_the_binding_limit(monkeypatch):
    """n = 400 with m = 400 has no constraint block: the message said "0 blocks up to order 0"."""
    from plant_fmu.errors import LMISizeError
    from regulator_fmu import sdp

    monkeypatch.setattr(sdp, "available_memory", lambda: 2 ** 30)
    monkeypatch.setattr(sdp, "_binding_limit", lambda: "ulimit -v")
    with pytest.raises(LMISizeError) as info:
        sdp.check_size("state-feedback LMI", (400,), [])
    need = sdp.memory_estimate((400,), [])
    assert str(info.value) == (
        f"state-feedback LMI: the LMI has 80200 unknowns (1 matrix variable of order 400) and no constraint block; "
        f"it needs about {sdp._fmt_bytes(need)} (its Schur complement is 80200 x 80200), more than 80% of the "
        "1.0 GiB available (ulimit -v; force=True / --force-size tries anyway)")
    assert need > 8 * 2 * 80200 ** 2  # the Schur complement twice, in float64


def test_the_memory_guard_sees_ulimit_v():
    """Under ulimit -v 3 GB an LMI that fits the free memory of a large machine is refused, naming the limit."""
    import subprocess
    import sys

    code = ("import resource; resource.setrlimit(resource.RLIMIT_AS, (3 * 1024 ** 3, resource.RLIM_INFINITY)); "
            "from regulator_fmu import sdp\n"
            "try:\n    sdp.check_size('LMI', (150,), [150] * 4)\nexcept Exception as exc:\n    print(exc)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "(ulimit -v; force=True" in r.stdout and "of the " in r.stdout
