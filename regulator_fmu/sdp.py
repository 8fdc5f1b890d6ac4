"""A structured interior-point solver for the Lyapunov-type LMIs of swreg.

Every LMI swreg solves has the form: symmetric matrix variables
``X_1, ..., X_V`` (orders ``n_v``) and constraints

    F_k(X) = sum_s c_s U_s X_{v(s)} U_s^T  <=  -eps I        (order r_k)
    X_v >= I                                                  (normalisation)

minimising ``sum_v trace(X_v) / n_v``.  ``A_i W A_i^T - alpha^2 W``
(state feedback, Y eliminated), ``A^T P A - alpha^2 P`` (common Lyapunov
matrix) and ``A_i^T P_j A_i - P_i`` (switched Lyapunov functions) are all of
this form.

Every entry of ``F_k`` depends on every entry of ``X``, so a generic solver
sees a dense constraint matrix with ``sum_k r_k^2`` rows: building it costs
cvxpy seconds, and factorising the KKT system costs Clarabel minutes at
``n = 40``.  Here CVXOPT's cone solver is given ``G`` as a function (never
stored) and a KKT solver that forms the Schur complement
``H = sum_k G_k^T (T_k (x) T_k) G_k`` from its Kronecker structure: for a
pair of terms ``(s, s')`` of cone ``k`` with ``M = U_s^T T_k U_s'``,

    H[(i,j), (k,l)] += c_s c_s' M[i,l] M[j,k],

so all pairs of all cones together are one rank-``t`` product of
``n^2``-vectors (one BLAS call), followed by a gather into symmetric
coordinates and one Cholesky factorisation of order ``sum_v n_v (n_v+1)/2``.

Nothing returned here is trusted: the callers re-check every answer by
eigenvalues (:mod:`regulator_fmu.certificates`).
"""

import os
from dataclasses import dataclass

import cvxopt
import numpy as np
from cvxopt import solvers
from scipy.linalg import cho_factor, cho_solve

from plant_fmu.errors import LMISizeError

__all__ = ["Term", "LMIProblem", "SDPResult", "solve_lmi", "memory_estimate", "available_memory",
           "check_size"]


@dataclass(frozen=True, eq=False)
class Term:
    """One term ``coef * U X_var U^T`` of a constraint."""

    var: int
    coef: float
    U: np.ndarray


@dataclass(frozen=True, eq=False)
class LMIProblem:
    """Variables of orders ``dims``; constraints ``sum(terms) <= -eps I`` (lists of :class:`Term`)."""

    dims: tuple
    constraints: tuple
    eps: float = 1e-7


@dataclass(frozen=True, eq=False)
class SDPResult:
    """``X`` (tuple of matrices, or ``None``), the solver status and its iteration count."""

    X: tuple
    status: str
    iterations: int


def memory_estimate(dims, cone_orders):
    """Bytes the solver needs for an LMI with variables of orders ``dims`` and cones of orders ``cone_orders``.

    The Schur complement (twice, for the factorisation), the largest
    Kronecker product ``n_u n_v x n_u n_v``, the gather indices (counted as
    8 bytes each) with three gathered temporaries, and a few copies of the
    cone vectors.  For n = 60 with 8 modes it gives 0.45 GB for the
    output-injection LMI; the measured peak of the whole synthesis was 0.44 GB.
    """
    nsym = sum(d * (d + 1) // 2 for d in dims)
    dmax = max(dims) if dims else 0
    kron = (dmax * dmax) ** 2
    block = (dmax * (dmax + 1) // 2) ** 2
    cones = sum(r * r for r in cone_orders) + sum(d * d for d in dims)
    return int(8 * (2 * nsym * nsym + kron) + 8 * (4 + 3) * block + 8 * 40 * cones)


def available_memory():
    """Bytes of memory available to this process (:func:`plant_fmu.signals.available_memory`: the tightest of
    free memory, ``ulimit -v`` and the cgroup limit; 2**62 when unknown)."""
    from plant_fmu.signals import available_memory as measured

    have = measured()
    return 1 << 62 if have is None else int(have)


def _binding_limit():
    """Which limit :func:`available_memory` is (``"free memory"``, ``"ulimit -v"``, ``"cgroup limit"``)."""
    from plant_fmu.signals import memory_limits

    return next(iter(memory_limits()), "memory")


def _fmt_bytes(b):
    for unit, size in (("GiB", 2 ** 30), ("MiB", 2 ** 20), ("KiB", 2 ** 10)):
        if b >= size:
            return f"{b / size:.1f} {unit}"
    return f"{b} B"


def check_size(what, dims, cone_orders, force=False, fraction=0.8):
    """Raise :class:`LMISizeError` when the LMI would need more than ``fraction`` of the memory available.

    The memory available is the tightest of free memory, ``ulimit -v`` and the
    cgroup limit; the message names the LMI's sizes, the estimate and the limit.
    """
    need = memory_estimate(dims, cone_orders)
    have = available_memory()
    if not force and need > fraction * have:
        nsym = sum(d * (d + 1) // 2 for d in dims)
        orders = sorted(set(int(d) for d in dims))
        variables = f"{len(dims)} matrix variable{'s' if len(dims) != 1 else ''} of order " + \
            ", ".join(map(str, orders))
        blocks = (f"{len(cone_orders)} blocks up to order {max(cone_orders)}" if cone_orders
                  else "no constraint block")
        raise LMISizeError(
            f"{what}: the LMI has {nsym} unknowns ({variables}) and {blocks}; it needs about {_fmt_bytes(need)} "
            f"(its Schur complement is {nsym} x {nsym}), more than {fraction:.0%} of the {_fmt_bytes(have)} "
            f"available ({_binding_limit()}; force=True / --force-size tries anyway)")
    return need


class _Structured:
    """CVXOPT data and callbacks for one :class:`LMIProblem` (cones ``X_v >= I`` first, then the constraints)."""

    def __init__(self, problem):
        self.dims = tuple(int(d) for d in problem.dims)
        self.offsets = np.concatenate([[0], np.cumsum([d * (d + 1) // 2 for d in self.dims])]).astype(int)
        self.nx = int(self.offsets[-1])
        # cones: the normalisations X_v >= I first, then the constraints
        cones = [[Term(v, -1.0, np.eye(d))] for v, d in enumerate(self.dims)]
        cones += [list(c) for c in problem.constraints]
        self.cones = [[Term(t.var, float(t.coef), np.ascontiguousarray(t.U, dtype=float)) for t in c]
                      for c in cones]
        self.orders = [c[0].U.shape[0] for c in self.cones]
        self.h = np.concatenate([(-np.eye(r)).ravel() for r in self.orders[:len(self.dims)]]
                                + [(-problem.eps * np.eye(r)).ravel() for r in self.orders[len(self.dims):]])
        self.c = np.zeros(self.nx)
        for v, d in enumerate(self.dims):
            rows, cols = np.tril_indices(d)
            self.c[self.offsets[v]:self.offsets[v + 1]] = (rows == cols) / d
        self.tril = {d: np.tril_indices(d) for d in set(self.dims)}
        self._gather = {}
        self._lower = {}

    # --- coordinates: x holds the lower triangles (unscaled) of the X_v -------------------------------------
    def mats(self, x):
        out = []
        for v, d in enumerate(self.dims):
            X = np.zeros((d, d))
            X[self.tril[d]] = x[self.offsets[v]:self.offsets[v + 1]]
            out.append(X + np.tril(X, -1).T)
        return out

    def adjoint_coords(self, Ys):
        """``<E_a, Y_v>`` for the basis ``E_a`` of the coordinates (off-diagonal entries count twice)."""
        out = np.empty(self.nx)
        for v, (d, Y) in enumerate(zip(self.dims, Ys)):
            r, c = self.tril[d]
            out[self.offsets[v]:self.offsets[v + 1]] = np.where(r == c, 1.0, 2.0) * Y[r, c]
        return out

    def split(self, z):
        out, k = [], 0
        for r in self.orders:
            out.append(z[k:k + r * r].reshape((r, r), order="F"))
            k += r * r
        return out

    def sym_lower(self, Z):
        """The symmetric matrix of CVXOPT's unpacked 'L' storage (only the lower triangle counts)."""
        r = Z.shape[0]
        mask = self._lower.get(r)
        if mask is None:
            mask = self._lower[r] = np.tri(r, dtype=bool)
        return np.where(mask, Z, Z.T)

    def apply(self, Xs):
        """``F_k(X)`` for every cone, as a list of symmetric matrices."""
        out = []
        for cone in self.cones:
            F = sum(t.coef * (t.U @ Xs[t.var] @ t.U.T) for t in cone)
            out.append(0.5 * (F + F.T))
        return out

    def apply_T(self, Zs):
        """The adjoint: ``sum_k F_k^*(Z_k)`` per variable (symmetric ``Z_k``)."""
        acc = [np.zeros((d, d)) for d in self.dims]
        for cone, Z in zip(self.cones, Zs):
            for t in cone:
                acc[t.var] += t.coef * (t.U.T @ Z @ t.U)
        return [0.5 * (A + A.T) for A in acc]

    def G(self, u, v, alpha=1.0, beta=0.0, trans="N"):
        uu, vv = np.frombuffer(u, dtype=float), np.frombuffer(v, dtype=float)
        if trans == "N":
            res = np.concatenate([F.ravel(order="F") for F in self.apply(self.mats(uu))])
        else:
            res = self.adjoint_coords(self.apply_T([self.sym_lower(Z) for Z in self.split(uu)]))
        vv *= beta
        vv += alpha * res

    # --- the Schur complement ------------------------------------------------------------------------------
    def gather_index(self, du, dv):
        key = (du, dv)
        if key not in self._gather:
            ru, cu = np.tril_indices(du)
            rv, cv = np.tril_indices(dv)
            nn = du * dv
            idx = np.int64 if nn * nn >= 2 ** 31 else np.int32

            def flat(p, q, r, s):  # R4[p, s, q, r] of R reshaped (du, dv, du, dv)
                return ((p[:, None] * dv + s[None, :]) * nn + (q[:, None] * dv + r[None, :])).astype(idx)

            self._gather[key] = (flat(ru, cu, rv, cv), flat(ru, cu, cv, rv), flat(cu, ru, rv, cv),
                                 flat(cu, ru, cv, rv), np.where(ru == cu, 0.5, 1.0), np.where(rv == cv, 0.5, 1.0))
        return self._gather[key]

    def schur(self, Ts):
        V = len(self.dims)
        pairs = {}
        for cone, T in zip(self.cones, Ts):
            TU = [T @ t.U for t in cone]
            for a, ta in enumerate(cone):
                for b, tb in enumerate(cone):
                    M = ta.U.T @ TU[b]
                    pairs.setdefault((ta.var, tb.var), []).append((ta.coef * tb.coef, M.ravel()))
        H = np.zeros((self.nx, self.nx))
        for u in range(V):
            for w in range(u, V):
                lst = pairs.get((u, w))
                if not lst:
                    continue
                X = np.stack([m for _, m in lst], axis=1)
                R = (X * np.array([c for c, _ in lst])) @ X.T
                Rf = R.ravel()
                i1, i2, i3, i4, wu, wv = self.gather_index(self.dims[u], self.dims[w])
                blk = Rf.take(i1) + Rf.take(i2) + Rf.take(i3) + Rf.take(i4)
                blk *= wu[:, None]
                blk *= wv[None, :]
                su = slice(self.offsets[u], self.offsets[u + 1])
                sw = slice(self.offsets[w], self.offsets[w + 1])
                H[su, sw] = blk
                if u != w:
                    H[sw, su] = blk.T
                del R, Rf
        return H

    def kktsolver(self, W):
        rtis = [np.array(r) for r in W["rti"]]
        Ts = [r @ r.T for r in rtis]
        H = self.schur(Ts)
        H = 0.5 * (H + H.T)
        factor = cho_factor(H, lower=True, check_finite=False)

        def f(x, y, z):
            xx, zz = np.frombuffer(x, dtype=float), np.frombuffer(z, dtype=float)
            bz = [self.sym_lower(Z) for Z in self.split(zz)]
            rhs = xx + self.adjoint_coords(self.apply_T([T @ Z @ T for T, Z in zip(Ts, bz)]))
            ux = cho_solve(factor, rhs, check_finite=False)
            Gu = self.apply(self.mats(ux))
            out = [r.T @ (g - b) @ r for r, g, b in zip(rtis, Gu, bz)]
            xx[:] = ux
            zz[:] = np.concatenate([o.ravel(order="F") for o in out])

        return f


def solve_lmi(problem, max_iter=60, reltol=1e-6, feastol=1e-7):
    """Solve ``problem`` with CVXOPT and the structured KKT solver.

    When CVXOPT stops on a singular KKT system (it happens close to the
    optimum of badly conditioned problems, after the iterates stopped
    improving), the solve is repeated with fewer iterations and the last
    iterate returned: the caller's eigenvalue check decides whether it is good.

    Returns
    -------
    SDPResult
        ``X`` is ``None`` when CVXOPT proves infeasibility or fails; otherwise
        the last iterate (to be checked by eigenvalues by the caller).
    """
    s = _Structured(problem)
    dims = {"l": 0, "q": [], "s": list(s.orders)}
    calls = [0]

    def kkt(W):
        calls[0] += 1
        return s.kktsolver(W)

    iters = int(max_iter)
    for attempt in range(2):
        opts = {"show_progress": bool(os.environ.get("SWREG_SDP_DEBUG")), "maxiters": iters, "reltol": reltol,
                "abstol": 1e-7, "feastol": feastol}
        calls[0] = 0
        try:
            sol = solvers.conelp(cvxopt.matrix(s.c), s.G, cvxopt.matrix(s.h), dims, kktsolver=kkt, options=opts)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            # calls[0] - 1 iterations completed before the failing one
            iters = calls[0] - 3
            if attempt == 1 or iters < 1:
                return SDPResult(X=None, status=f"failed: {exc}", iterations=calls[0])
            continue
        status = sol["status"]
        if sol["x"] is None or status in ("primal infeasible", "dual infeasible"):
            return SDPResult(X=None, status=status, iterations=int(sol.get("iterations", 0)))
        X = tuple(s.mats(np.array(sol["x"]).ravel()))
        return SDPResult(X=X, status=status, iterations=int(sol.get("iterations", 0)))
    return SDPResult(X=None, status="failed", iterations=calls[0])
