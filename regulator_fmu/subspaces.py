"""Subspace computations of the geometric approach, on orthonormal bases.

A subspace of R^n is represented by a matrix whose columns are an orthonormal
basis of it (shape ``(n, k)``; ``k = 0`` is the zero subspace).  Every rank
decision is made by an SVD: a singular value counts when it exceeds
``rtol * max(1, s_max)``, with ``rtol = RANK_RTOL = 1e-9`` unless given.
The data of control problems are of order one, so this is in effect an
absolute tolerance of about 1e-9 on well-scaled data.
"""

import numpy as np
from scipy.linalg import subspace_angles

__all__ = [
    "RANK_RTOL",
    "orth",
    "image",
    "kernel",
    "subspace_sum",
    "intersection",
    "complement",
    "inverse_image",
    "contains",
    "equal",
    "principal_angles",
    "dim",
    "max_controlled_invariant",
    "max_robust_controlled_invariant",
    "plant_subspace",
]

RANK_RTOL = 1e-9


def _tol(s, rtol):
    rtol = RANK_RTOL if rtol is None else rtol
    smax = s[0] if s.size else 0.0
    return rtol * max(1.0, smax)


def orth(M, rtol=None):
    """Orthonormal basis of the column space of ``M``."""
    M = np.atleast_2d(np.asarray(M, dtype=float))
    if M.shape[1] == 0:
        return np.zeros((M.shape[0], 0))
    U, s, _ = np.linalg.svd(M, full_matrices=False)
    r = int(np.sum(s > _tol(s, rtol)))
    return U[:, :r]


image = orth


def kernel(M, rtol=None):
    """Orthonormal basis of the null space of ``M``."""
    M = np.atleast_2d(np.asarray(M, dtype=float))
    n = M.shape[1]
    if M.shape[0] == 0:
        return np.eye(n)
    _, s, Vh = np.linalg.svd(M, full_matrices=True)
    r = int(np.sum(s > _tol(s, rtol)))
    return Vh[r:].T.copy()


def dim(V):
    """Dimension of the subspace with basis ``V``."""
    return int(V.shape[1])


def subspace_sum(*bases, rtol=None):
    """Orthonormal basis of the sum of subspaces."""
    return orth(np.hstack(bases), rtol)


def complement(V, rtol=None):
    """Orthogonal complement of the subspace with basis ``V``."""
    return kernel(V.T, rtol) if V.shape[1] else np.eye(V.shape[0])


def intersection(*bases, rtol=None):
    """Orthonormal basis of the intersection of subspaces.

    Computed as the orthogonal complement of the sum of the complements.
    """
    n = bases[0].shape[0]
    perps = [complement(V, rtol) for V in bases]
    return complement(subspace_sum(*perps, rtol=rtol) if perps else np.zeros((n, 0)), rtol)


def inverse_image(A, V, rtol=None):
    """Orthonormal basis of ``A^{-1}(V) = {x : A x in V}``."""
    A = np.asarray(A, dtype=float)
    perp = complement(V, rtol)
    if perp.shape[1] == 0:
        return np.eye(A.shape[1])
    return kernel(perp.T @ A, rtol)


def contains(U, V, rtol=None, atol=1e-8):
    """True when the subspace of ``V`` is contained in that of ``U`` (``V ⊆ U``).

    The residual ``||(I - U U^T) V||_2`` must be at most ``atol``.
    """
    if V.shape[1] == 0:
        return True
    res = V - U @ (U.T @ V)
    return bool(np.linalg.norm(res, 2) <= atol)


def equal(U, V, atol=1e-8):
    """True when the two subspaces coincide (each contains the other)."""
    return U.shape[1] == V.shape[1] and contains(U, V, atol=atol) and contains(V, U, atol=atol)


def principal_angles(U, V):
    """Principal angles in degrees between two subspaces, largest first.

    Bases need not be orthonormal (e.g. a published basis).  An empty array
    is returned when either subspace is zero.
    """
    if U.shape[1] == 0 or V.shape[1] == 0:
        return np.zeros(0)
    return np.degrees(subspace_angles(np.asarray(U, float), np.asarray(V, float)))


def max_controlled_invariant(A, B, K, rtol=None):
    """Maximal (A, B)-controlled invariant subspace contained in ``K``.

    Basile–Marro algorithm ``V_0 = K``, ``V_{k+1} = K ∩ A^{-1}(V_k + Im B)``.
    """
    return max_robust_controlled_invariant([A], [B], K, rtol)


def max_robust_controlled_invariant(As, Bs, K, rtol=None, return_steps=False):
    """Maximal robust controlled invariant subspace contained in ``K``.

    The largest ``V ⊆ K`` with ``A_i V ⊆ V + Im B_i`` for every mode ``i``:
    ``V_0 = K``, ``V_{k+1} = V_k ∩ ⋂_i A_i^{-1}(V_k + Im B_i)``, stopping
    when the dimension stops falling.

    Parameters
    ----------
    As, Bs : sequences of ndarray
        The mode matrices.
    K : ndarray
        Orthonormal basis of the subspace to stay in.
    return_steps : bool
        Also return the list of dimensions ``dim V_k``.
    """
    V = orth(K, rtol)
    steps = [dim(V)]
    imB = [orth(B, rtol) for B in Bs]
    while True:
        pre = [inverse_image(A, subspace_sum(V, Bi, rtol=rtol), rtol) for A, Bi in zip(As, imB)]
        V_new = intersection(V, *pre, rtol=rtol)
        steps.append(dim(V_new))
        if dim(V_new) == dim(V):
            V = V_new
            break
        V = V_new
        if dim(V) == 0:
            break
    return (V, steps) if return_steps else V


def plant_subspace(n, ng):
    """The plant subspace ``P = Im [I_n; 0]`` of the extended space R^(n+ng)."""
    return np.vstack([np.eye(n), np.zeros((ng, n))])
