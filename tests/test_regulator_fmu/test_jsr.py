"""Rigorous JSR bounds (regulator_fmu.jsr): known sets, exact similarities, ill-conditioned coordinates."""

import itertools

import numpy as np
import pytest

from regulator_fmu import jsr_bounds, jsr_lower, ranked_words
from regulator_fmu.jsr import _is_lyndon, search_words


def _rot(t):
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


def _known_sets():
    """(name, matrices, JSR) with the JSR known analytically."""
    rng = np.random.default_rng(7)
    out = [("golden-ratio pair", [np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([[1.0, 0.0], [1.0, 1.0]])],
            (1 + 5 ** 0.5) / 2)]
    # {A, A^T}: rho(A A^T)^(1/2) = ||A||_2 is attained and the Euclidean norm bounds it
    for k, d in enumerate((2, 3, 4)):
        A = rng.standard_normal((d, d)) / d
        out.append((f"A and A^T, d={d}", [A, A.T], float(np.linalg.norm(A, 2))))
    A = rng.standard_normal((3, 3)) / 3
    out.append(("A, A^T, A/2", [A, A.T, A / 2], float(np.linalg.norm(A, 2))))
    # the same in exactly scaled coordinates (powers of two): the similarity changes nothing
    Dg = np.diag([1.0, 2.0 ** 10, 2.0 ** -8])
    Di = np.diag(1 / np.diag(Dg))
    out.append(("A, A^T in scaled coordinates", [Di @ A @ Dg, Di @ A.T @ Dg], float(np.linalg.norm(A, 2))))
    # symmetric matrices: the Euclidean norm is extremal, JSR = max spectral radius
    Ss = [(X + X.T) / 6 for X in rng.standard_normal((3, 4, 4))]
    out.append(("three symmetric", Ss, max(float(np.max(np.abs(np.linalg.eigvalsh(S)))) for S in Ss)))
    # scaled rotations: normal, JSR = largest scale
    out.append(("scaled rotations", [0.8 * _rot(0.3), 0.95 * _rot(1.1)], 0.95))
    # upper triangular: JSR = largest diagonal entry in modulus
    out.append(("upper triangular", [np.array([[0.5, 1.0], [0.0, 0.7]]), np.array([[0.6, -1.0], [0.0, 0.3]])], 0.7))
    # one non-normal matrix: JSR = spectral radius
    out.append(("single non-normal", [np.array([[0.9, 5.0], [0.0, 0.8]])], 0.9))
    # commuting, simultaneously diagonalizable by an exact integer T
    T = np.array([[1.0, 2.0], [0.0, 1.0]])
    Ti = np.array([[1.0, -2.0], [0.0, 1.0]])
    out.append(("commuting", [T @ np.diag([0.5, -0.75]) @ Ti, T @ np.diag([0.625, 0.25]) @ Ti], 0.75))
    return out


@pytest.mark.parametrize("name,As,truth", _known_sets(), ids=[s[0] for s in _known_sets()])
def test_bracket_within_1e_3_of_known_jsr(name, As, truth):
    b = jsr_bounds(As, depth=10, max_seconds=2.0)
    assert b.lower <= truth * (1 + 1e-12), name  # never above the truth
    assert b.upper >= truth * (1 - 1e-12), name
    assert truth - b.lower <= 1e-3 and b.upper - truth <= 1e-3, (name, b)
    assert b.gap == pytest.approx(b.upper - b.lower)


def test_search_enumerates_exactly_the_lyndon_words():
    rng = np.random.default_rng(0)
    As = [rng.standard_normal((3, 3)) for _ in range(3)]
    got = {w for w, _ in search_words(As, depth=5, keep=10 ** 6).words}
    expected = {w for k in range(1, 6) for w in itertools.product(range(3), repeat=k) if _is_lyndon(w)}
    assert got == expected


def test_default_depth_follows_the_time_budget(monkeypatch):
    import regulator_fmu.jsr as jsr

    rng = np.random.default_rng(1)
    As = [rng.standard_normal((2, 2)) for _ in range(5)]
    # a generous budget: the depth is the cap, beyond the old fixed depth for 5 modes (5), and complete
    monkeypatch.setattr(jsr, "JSR_SEARCH_SECONDS", 600.0)
    monkeypatch.setattr(jsr, "MAX_DEPTH", 7)
    low = jsr_lower(As)
    assert low.depth == 7 and low.depth_requested is None and low.complete
    # no budget: only what was examined before the first check of the clock
    monkeypatch.setattr(jsr, "JSR_SEARCH_SECONDS", 0.0)
    assert jsr_lower(As).depth <= 1


def test_stable_loop_in_exactly_similar_coordinates_is_not_called_unstable():
    # a dyadic pair and its exact similarity by a unit upper triangular T with entries 2^12 (cond ~ 1e14)
    A1 = np.array([[0.5, 0.25, 0.0], [0.0, 0.25, 0.5], [0.125, 0.0, 0.375]])
    A2 = np.array([[0.25, 0.0, 0.125], [0.5, 0.375, 0.0], [0.0, 0.25, 0.5]])
    t = 2.0 ** 12
    T = np.array([[1.0, t, t], [0.0, 1.0, t], [0.0, 0.0, 1.0]])
    Ti = np.array([[1.0, -t, t * t - t], [0.0, 1.0, -t], [0.0, 0.0, 1.0]])
    assert np.array_equal(T @ Ti, np.eye(3))
    Bs = [Ti @ A @ T for A in (A1, A2)]
    import flint

    from regulator_fmu.proof import exact
    for A, B in zip((A1, A2), Bs):  # the similarity is exact in double precision
        assert exact(B) == exact(Ti) * exact(A) * exact(T)
    truth = jsr_bounds([A1, A2])
    assert truth.upper < 1
    low = jsr_lower(Bs)
    assert low.bound <= truth.upper and low.bound < 1
    assert low.bound >= truth.lower - 1e-3
    del flint


def _fib(k):
    a, b = 0, 1
    for _ in range(k):
        a, b = b, a + b
    return a


@pytest.mark.parametrize("k", [15, 17, 19, 20])
def test_lower_bound_never_above_the_truth_in_dense_ill_conditioned_coordinates(k):
    # dyadic matrices (10 fractional bits) and a dense unimodular T = [[F(k+1), F(k)], [F(k), F(k-1)]]:
    # cond(T) = 1.9e6, 1.3e7, 8.8e7, 2.3e8; T^-1 A T is exact in double precision, so the JSR is that of (A1, A2)
    A1 = np.round(0.97 * _rot(0.4) * 1024) / 1024
    A2 = np.round(np.array([[0.9, 0.3], [-0.2, 0.8]]) * 1024) / 1024
    T = np.array([[_fib(k + 1), _fib(k)], [_fib(k), _fib(k - 1)]], dtype=float)
    Ti = np.array([[_fib(k - 1), -_fib(k)], [-_fib(k), _fib(k + 1)]], dtype=float) * (-1) ** k
    assert np.array_equal(T @ Ti, np.eye(2)) and np.linalg.cond(T) > 10 ** (0.4 * k - 0.2)
    from regulator_fmu.proof import exact

    Bs = [Ti @ A @ T for A in (A1, A2)]
    for A, B in zip((A1, A2), Bs):
        assert exact(B) == exact(Ti) * exact(A) * exact(T)
    truth = jsr_bounds([A1, A2])
    assert truth.upper < 1 and truth.gap < 1e-3
    low = jsr_lower(Bs)
    assert low.bound <= truth.upper  # never above the truth, so never "unstable"
    assert low.bound >= truth.lower - 0.01  # and still informative


def test_ranked_words_start_with_the_witness_and_campaign_uses_them():
    from cosim.campaign.scenarios import witness_words

    A1 = np.array([[1.0, 1.0], [0.0, 1.0]]) * 0.5
    A2 = np.array([[1.0, 0.0], [1.0, 1.0]]) * 0.5
    words = ranked_words([A1, A2], max_depth=6, count=4)
    low = jsr_lower([A1, A2], depth=6)
    assert words[0][0] == low.word == (1, 2) and len(words) == 4
    assert [w for w, _ in witness_words([A1, A2], 6, 4)] == [w for w, _ in words]
    assert all(not (len(w) > 1 and len(set(w)) == 1) for w, _ in words)  # primitive
