"""The batched closed-loop recurrence: many runs at once, the mode chosen per run and sample.

The loop plant + exosystem + regulator has the state ``z = [x; xg; xr]``
(``d = n + ng + nr``).  Per mode ``i`` it is one linear map

    z(k+1) = Φ_i z(k),    e(k) = E_i z(k),    E_i = [-C_i, Eg_i, 0],

with ``u = L_i xr + K_i e`` substituted (see :meth:`ClosedLoop.from_design`).
At each sample the runs of each mode ``i`` are gathered in run order and
advanced by one matrix product with ``[Φ_i^T | E_i^T]`` (``d x (d + p)``),
which gives ``z(k+1)`` and ``e(k)`` together, and written back over their rows.

Determinism.  A run's numbers must not depend on the batch it is simulated
in (the campaign's last block is shorter than the others, and a shorter
campaign must give the same runs as a longer one with the same seed).  BLAS
does not promise that: OpenBLAS computes the last row of a product with an
odd number of rows by a different kernel, so a run's last bits changed with
the batch's size.  Here every product is a stack of calls of exactly
``PRODUCT_ROWS`` rows (the last tile of a group padded), each from a buffer
aligned to 64 bytes, so a run is always computed by the same call shape at
the same position: its rank among the runs of its mode, which depends only
on the runs before it.  What is left to BLAS is only that one call of fixed
shape computes each row by the same operations whatever the other rows hold.

:func:`run_batch` is the only numpy engine for many runs; it computes the
campaign metrics on the fly and, through ``observe``, lets a caller see
``e(k)`` of every run (to record it, or to reduce it otherwise).  The per-run
reference :func:`cosim.reference.loop.simulate_closed_loop` stays independent of it.
"""

from dataclasses import dataclass

import numpy as np

from plant_fmu.errors import SimulationError

__all__ = ["ClosedLoop", "BatchMetrics", "run_batch", "simulate_batch", "ENVELOPE_BINS", "envelope_bin_edges"]

# log histogram of |e| for the envelope: 2**-ENV_MANTISSA_BITS sub-bins per octave between 2**ENV_EMIN and
# 2**ENV_EMAX; values below (and 0) fall in bin 0, values above (and inf/nan) in the last bin
ENV_MANTISSA_BITS = 4
ENV_EMIN, ENV_EMAX = -60, 40
ENVELOPE_BINS = (ENV_EMAX - ENV_EMIN) << ENV_MANTISSA_BITS
_ENV_SHIFT = 52 - ENV_MANTISSA_BITS
_ENV_OFFSET = (1023 + ENV_EMIN) << ENV_MANTISSA_BITS
FEW_MODES = 8  # up to this many modes, runs are grouped by one mask per mode; beyond, by one sort
PRODUCT_ROWS = 16  # rows of every matrix product call (see Determinism above); 16 beat 32 and 64 here


def _aligned_zeros(rows, cols):
    """Zeros ``(rows, cols)``, C order, the data starting on a 64-byte boundary (as every buffer of a batch)."""
    raw = np.zeros(rows * cols + 8)
    skip = (-raw.ctypes.data % 64) // 8
    return raw[skip:skip + rows * cols].reshape(rows, cols)


def _mode_groups(s, masks):
    """``(mode index, runs in that mode in run order)`` for each mode present in ``s``; ``None``: every run.

    With few modes, one mask per mode; with many, one stable sort (the same groups, in mode order).
    """
    B = s.shape[0]
    if masks is not None:
        for i in range(masks.shape[0]):
            np.equal(s, i + 1, out=masks[i])
            cnt = np.count_nonzero(masks[i])
            if cnt == B:
                yield i, None
            elif cnt:
                yield i, np.flatnonzero(masks[i])
        return
    order = np.argsort(s, kind="stable")
    ss = s[order]
    bounds = np.r_[0, np.flatnonzero(ss[1:] != ss[:-1]) + 1, B]
    if bounds.size == 2:
        yield int(ss[0]) - 1, None
        return
    for a, b in zip(bounds[:-1], bounds[1:]):
        yield int(ss[a]) - 1, order[a:b]


def _tiled_matmul(src, Wi, out, rows):
    """``out[:rows] = src[:rows, :d] @ Wi`` as ``rows / PRODUCT_ROWS`` matrix products of ``PRODUCT_ROWS`` rows each."""
    q, d = src.shape[1], Wi.shape[0]
    if rows == PRODUCT_ROWS:  # the same single product, without the stacked call's overhead
        np.matmul(src[:rows, :d], Wi, out=out[:rows])
        return
    np.matmul(src[:rows].reshape(-1, PRODUCT_ROWS, q)[:, :, :d], Wi, out=out[:rows].reshape(-1, PRODUCT_ROWS, q))


def envelope_bin_edges():
    """Upper edges of the envelope histogram bins (``ENVELOPE_BINS`` values, increasing)."""
    b = np.arange(1, ENVELOPE_BINS + 1)
    sub = 1 << ENV_MANTISSA_BITS
    return np.ldexp(1.0 + (b % sub) / sub, ENV_EMIN + b // sub)


def _envelope_bins(values, out=None):
    """Histogram bin of each non-negative float64 (exponent and leading mantissa bits of its IEEE pattern)."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    b = np.empty(values.shape, dtype=np.int64) if out is None else out
    np.right_shift(values.view(np.int64), _ENV_SHIFT, out=b)
    np.subtract(b, _ENV_OFFSET, out=b)
    np.maximum(b, 0, out=b)
    np.minimum(b, ENVELOPE_BINS - 1, out=b)
    return b


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """Per-mode closed-loop maps of plant + exosystem + regulator, state ``z = [x; xg; xr]``.

    Attributes
    ----------
    Phi : ndarray (N, d, d)
        ``z(k+1) = Phi[i] z(k)`` in mode ``i + 1``.
    E : ndarray (N, p, d)
        ``e(k) = E[i] z(k)``.
    n, ng, nr : int
        Sizes of ``x``, ``xg`` and ``xr`` in ``z``.
    """

    Phi: np.ndarray
    E: np.ndarray
    n: int
    ng: int
    nr: int

    @classmethod
    def from_design(cls, spec, design):
        """Build the maps from a spec and a regulator design.

        With ``e = Eg_i xg - C_i x`` and ``u = L_i xr + K_i e``:
        ``x+ = A_i x + B_i u + D_i xg``, ``xg+ = Ag_i xg``, ``xr+ = N_i xr + M_i e``.
        """
        from regulator_fmu.closed_loop import augmented_loop

        design.check_against(spec)
        Phi, E = augmented_loop(spec, design)
        return cls(Phi=Phi, E=E, n=spec.n, ng=spec.ng, nr=design.nr)

    @property
    def n_modes(self):
        return int(self.Phi.shape[0])

    @property
    def d(self):
        """Loop states ``n + ng + nr``."""
        return int(self.Phi.shape[1])

    @property
    def p(self):
        """Error components."""
        return int(self.E.shape[1])

    def stack(self, x0, xg0, xr0):
        """``z0 = [x0; xg0; xr0]`` for one run (1-D) or many (2-D, one row per run)."""
        return np.concatenate([np.atleast_2d(x0), np.atleast_2d(xg0), np.atleast_2d(xr0)], axis=1) \
            if np.ndim(x0) == 2 else np.concatenate([x0, xg0, xr0])

    def split(self, z):
        """``(x, xg, xr)`` of ``z`` (last axis)."""
        n, ng = self.n, self.ng
        return z[..., :n], z[..., n:n + ng], z[..., n + ng:]

    def step_matrices(self):
        """``[Phi_i^T | E_i^T]`` per mode, C-contiguous ``d x (d + p)``: ``z^T W_i = [z(k+1)^T, e(k)^T]``."""
        return tuple(np.ascontiguousarray(np.hstack([self.Phi[i].T, self.E[i].T])) for i in range(self.n_modes))


@dataclass(frozen=True, eq=False)
class BatchMetrics:
    """What :func:`run_batch` measured, one entry per run.

    Attributes
    ----------
    peak_abs_error : ndarray (B, p)
        ``max_k |e_j(k)|`` per output ``j``.
    peak_sample : ndarray of int (B,)
        First sample at which ``max_j |e_j(k)|`` reaches its peak.
    final_abs_error : ndarray (B, p)
        ``|e_j(K-1)|``.
    settling_sample : ndarray of int (B,)
        First sample ``k`` with ``max_j |e_j(k')| < tol`` for all ``k' >= k`` up to
        ``K-1``; ``-1`` when ``|e(K-1)| >= tol`` (not settled within the horizon).
    x_norm_initial, x_norm_peak : ndarray (B,)
        ``||x(0)||_2`` and ``max_k ||x(k)||_2`` (plant state, ``k = 0..K-1``).
    envelope : ndarray of int64 (W, ENVELOPE_BINS) or None
        Per time window, how many runs have ``max_j |e_j|`` (the largest value in
        the window) in each log bin.
    """

    peak_abs_error: np.ndarray
    peak_sample: np.ndarray
    final_abs_error: np.ndarray
    settling_sample: np.ndarray
    x_norm_initial: np.ndarray
    x_norm_peak: np.ndarray
    envelope: np.ndarray = None


def run_batch(loop, z0, sigma, samples=None, tol=0.0, observe=None, envelope_window=None):
    """Advance many runs of the closed loop at once and measure them.

    Parameters
    ----------
    loop : ClosedLoop
    z0 : ndarray (B, d)
        Initial states ``[x0; xg0; xr0]``, one row per run.
    sigma : ndarray of int (B, K) or callable
        Modes (1-based) per run and sample, or a function ``k -> (B,)`` array of
        modes called once per sample in order ``k = 0, 1, ..`` (so a signal can
        be generated as it is used and never stored).
    samples : int, optional
        ``K``; required with a callable ``sigma``.
    tol : float
        Settling tolerance for ``settling_sample``.
    observe : callable, optional
        ``observe(k, e)`` with ``e`` the ``(B, p)`` errors at sample ``k`` (a view,
        valid during the call only).
    envelope_window : int, optional
        Histogram ``max_j |e_j|`` over windows of this many samples; no envelope when omitted.

    Returns
    -------
    BatchMetrics
    """
    z0 = np.array(z0, dtype=np.float64, ndmin=2, order="C")
    B, d, p, n, N = z0.shape[0], loop.d, loop.p, loop.n, loop.n_modes
    if z0.shape[1] != d:
        raise SimulationError(f"initial states have {z0.shape[1]} entries per run; the loop has {d}")
    if callable(sigma):
        if samples is None:
            raise SimulationError("run_batch needs samples with a callable sigma")
        column = sigma
        K = int(samples)
    else:
        table = np.asarray(sigma)
        if table.ndim != 2 or table.shape[0] != B:
            raise SimulationError(f"sigma must have one row of modes per run ({B}); got shape {table.shape}")
        if table.size and (table.min() < 1 or table.max() > N):
            raise SimulationError(f"sigma has a mode outside 1..{N}")
        K = table.shape[1] if samples is None else int(samples)
        if K > table.shape[1]:
            raise SimulationError(f"sigma has {table.shape[1]} samples; {K} requested")
        columns = np.ascontiguousarray(table.T)

        def column(k):
            return columns[k]
    if K <= 0:
        raise SimulationError(f"samples must be positive; got {K}")
    W = loop.step_matrices()
    # two (B, d + p) buffers [z(k+1) | e(k)], used in turn; rows are gathered from the whole contiguous
    # previous buffer (gathering from the strided z part, or Z[ix], allocates a large temporary each time, and
    # under allocator settings such as Dask's MALLOC_TRIM_THRESHOLD_ every one costs page faults)
    Bp = -(-B // PRODUCT_ROWS) * PRODUCT_ROWS
    bufs = (_aligned_zeros(Bp, d + p), _aligned_zeros(Bp, d + p))
    bufs[1][:B, :d] = z0
    gathered, product = _aligned_zeros(Bp, d + p), _aligned_zeros(Bp, d + p)
    peak = np.zeros((p, B))  # per output in rows: column-wise ops on (B, p) views are slow for small p
    peak_all = np.full(B, -1.0)
    peak_k = np.zeros(B, dtype=np.int64)
    last_above = np.full(B, -1, dtype=np.int64)
    x2 = np.einsum("ij,ij->i", z0[:, :n], z0[:, :n])
    x2_peak = x2.copy()
    ae = np.empty((p, B))
    mk = np.empty(B)
    mask = np.empty(B, dtype=bool)
    masks = np.empty((N, B), dtype=bool) if N <= FEW_MODES else None
    if envelope_window is not None:
        n_win = -(-K // int(envelope_window))
        hist = np.zeros((n_win, ENVELOPE_BINS), dtype=np.int64)
        wmax = np.zeros(B)
        bins = np.empty(B, dtype=np.int64)
    for k in range(K):
        s = column(k)
        S, prev = bufs[k & 1], bufs[(k + 1) & 1]
        Z = prev[:B, :d]
        if k:
            np.einsum("ij,ij->i", Z[:, :n], Z[:, :n], out=x2)
            np.maximum(x2_peak, x2, out=x2_peak)
        # each mode's runs are gathered in run order, advanced in tiles of PRODUCT_ROWS rows and written back
        # (or advanced in place when every run is in that mode: the same tiles, the same positions)
        for i, ix in _mode_groups(s, masks):
            if ix is None:
                _tiled_matmul(prev, W[i], S, Bp)
            else:
                cnt = ix.size
                np.take(prev, ix, axis=0, out=gathered[:cnt], mode="clip")  # "raise" would buffer the copy
                _tiled_matmul(gathered, W[i], product, -(-cnt // PRODUCT_ROWS) * PRODUCT_ROWS)
                S[ix] = product[:cnt]
        e = S[:B, d:]
        if observe is not None:
            observe(k, e)
        for j in range(p):
            np.abs(e[:, j], out=ae[j])
        np.maximum(peak, ae, out=peak)
        mk[:] = ae[0]
        for j in range(1, p):  # a loop over the few outputs beats a reduction along a short axis
            np.maximum(mk, ae[j], out=mk)
        np.greater(mk, peak_all, out=mask)
        np.copyto(peak_k, k, where=mask)
        np.maximum(peak_all, mk, out=peak_all)
        np.greater_equal(mk, tol, out=mask)
        np.copyto(last_above, k, where=mask)
        if envelope_window is not None:
            np.maximum(wmax, mk, out=wmax)
            if (k + 1) % envelope_window == 0 or k == K - 1:
                hist[k // envelope_window] += np.bincount(_envelope_bins(wmax, bins), minlength=ENVELOPE_BINS)
                wmax[:] = 0.0
    settle = np.where(last_above == K - 1, -1, last_above + 1)
    return BatchMetrics(peak_abs_error=peak.T.copy(), peak_sample=peak_k, final_abs_error=ae.T.copy(),
                        settling_sample=settle,
                        x_norm_initial=np.sqrt(np.einsum("ij,ij->i", z0[:, :n], z0[:, :n])),
                        x_norm_peak=np.sqrt(x2_peak), envelope=hist if envelope_window is not None else None)


def simulate_batch(loop, z0, sigma):
    """The errors of every run, ``(B, K, p)``, and the metrics: :func:`run_batch` with a recorder."""
    z0 = np.array(z0, dtype=np.float64, ndmin=2)
    sigma = np.asarray(sigma, dtype=np.int64)
    sigma = sigma.reshape(1, -1) if sigma.ndim == 1 else sigma
    trace = np.empty((z0.shape[0], sigma.shape[1], loop.p))

    def record(k, e):
        trace[:, k] = e

    metrics = run_batch(loop, z0, sigma, observe=record)
    return trace, metrics
