import numpy as np
import pytest

from regulator_fmu import subspaces as sp


def e(n, *idx):
    return np.eye(n)[:, list(idx)]


def test_image_kernel_dimensions():
    M = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0]])
    assert sp.dim(sp.image(M)) == 1
    K = sp.kernel(M)
    assert sp.dim(K) == 2
    np.testing.assert_allclose(M @ K, 0, atol=1e-12)
    np.testing.assert_allclose(K.T @ K, np.eye(2), atol=1e-12)


def test_sum_intersection_complement():
    U, V = e(4, 0, 1), e(4, 1, 2)
    assert sp.dim(sp.subspace_sum(U, V)) == 3
    X = sp.intersection(U, V)
    assert sp.equal(X, e(4, 1))
    assert sp.equal(sp.complement(U), e(4, 2, 3))
    assert sp.dim(sp.intersection(e(4, 0), e(4, 1))) == 0


def test_inverse_image():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])  # shift
    assert sp.equal(sp.inverse_image(A, e(2, 0)), np.eye(2))  # A x always lies in span(e1)
    assert sp.equal(sp.inverse_image(A, np.zeros((2, 0))), e(2, 0))  # ker A


def test_contains_and_angles():
    U = e(3, 0, 1)
    assert sp.contains(U, e(3, 0)) and not sp.contains(U, e(3, 2))
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    v = np.array([[c], [0.0], [s]])
    np.testing.assert_allclose(sp.principal_angles(e(3, 0), v), [30.0], atol=1e-12)


def test_max_controlled_invariant_chain():
    # triple integrator x1+ = x2, x2+ = x3, x3+ = u: V* in ker C has dimension n - relative degree
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    B = np.array([[0.0], [0.0], [1.0]])
    # output x2 (relative degree 2): V* = span(e1)
    V = sp.max_controlled_invariant(A, B, sp.kernel(np.array([[0.0, 1.0, 0.0]])))
    assert sp.equal(V, e(3, 0))
    # output x1 (relative degree 3): V* = 0
    V = sp.max_controlled_invariant(A, B, sp.kernel(np.array([[1.0, 0.0, 0.0]])))
    assert sp.dim(V) == 0


def test_robust_invariant_is_smaller_than_each_mode():
    A1 = np.array([[0.0, 1.0], [0.0, 0.0]])
    A2 = np.array([[0.0, 0.0], [1.0, 0.0]])
    B = np.zeros((2, 1))
    K = np.eye(2)
    V, steps = sp.max_robust_controlled_invariant([A1, A2], [B, B], K, return_steps=True)
    assert sp.dim(V) == 2 and steps == [2, 2]
    K = e(2, 0)  # x2 = 0: A1 keeps span(e1) (A1 e1 = 0); A2 maps e1 to e2, outside: V = 0
    V = sp.max_robust_controlled_invariant([A1, A2], [B, B], K)
    assert sp.dim(V) == 0
    # each mode alone keeps something
    assert sp.dim(sp.max_controlled_invariant(A1, B, K)) == 1


@pytest.mark.parametrize("seed", range(5))
def test_robust_invariance_property_random(seed):
    rng = np.random.default_rng(seed)
    n, m = 6, 2
    As = [rng.standard_normal((n, n)) for _ in range(3)]
    Bs = [rng.standard_normal((n, m)) for _ in range(3)]
    K = sp.kernel(rng.standard_normal((1, n)))
    V = sp.max_robust_controlled_invariant(As, Bs, K)
    assert sp.contains(K, V)
    for A, B in zip(As, Bs):
        assert sp.contains(sp.subspace_sum(V, B), A @ V)
