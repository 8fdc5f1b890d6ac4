"""Worst-case search: a switching signal and initial state that maximise the peak error.

The problem: maximise ``J = max_{k, j} |e_j(k)|`` over switching signals
``σ`` (arbitrary switching, ``K`` samples) and initial states ``z0`` in the
campaign's box ``center ± scale``.

The inner maximisation over ``z0`` is exact.  The loop is linear, so for a
fixed ``σ`` every error is a linear function of the initial state,
``e_j(k) = c_kj^T z0``, and over a box its largest magnitude is
``|c_kj^T center| + sum_i scale_i |c_kj,i|``, reached at a vertex.  One
batched simulation of ``1 + q`` runs (the centre and one scaled unit vector
per randomised component) gives that bound for every ``k, j`` at once; the
vertex for the best ``(k, j)`` is read off the signs.

The outer maximisation over ``σ`` (``N^K`` signals) is a steepest-ascent local
search: from the best of the starting signals (the campaign's worst runs,
repetitions of the JSR witness words, constant modes), evaluate every
neighbour that overwrites a segment of 1, 2, 4 or 8 samples with one mode
(positions up to the current peak sample and a few after it, at most 128
before it: the error at the peak forgets older modes at the loop's decay
rate), all in batched calls, move to the best, and stop at a local optimum
or after ``iterations`` moves.  It is deterministic, reuses the batched
engine, and by construction never reports less than the best start, so it is
at least as bad as anything the random campaign found.  It is a local
search: a lower bound on the true worst case, not a certificate.
"""

from dataclasses import dataclass

import numpy as np

from cosim.reference.batch import run_batch, simulate_batch

__all__ = ["WorstCase", "search_worst_case", "evaluate_signals"]

SEGMENT_LENGTHS = (1, 2, 4, 8)
MAX_BATCH_RUNS = 4096
POSITIONS_BEFORE_PEAK = 128
POSITIONS_AFTER_PEAK = 8
SAMPLE_BUDGET = 3 * 10 ** 8  # closed-loop samples the search may simulate (about a minute on one core)


@dataclass(frozen=True, eq=False)
class WorstCase:
    """Result of :func:`search_worst_case`.

    Attributes
    ----------
    peak_abs_error : float
        Peak ``|e|`` of the found scenario (simulated from its initial state).
    peak_sample, peak_output : int
        Where it occurs (output 1-based).
    sigma : ndarray of int
    x0, xg0, xr0 : ndarray
    start_peak_abs_error : float
        The best starting signal's value.
    evaluations, iterations : int
        Signals evaluated, ascent moves made.
    budget_limited : bool
        The search stopped because the next move would exceed ``SAMPLE_BUDGET`` simulated samples.
    """

    peak_abs_error: float
    peak_sample: int
    peak_output: int
    sigma: np.ndarray
    x0: np.ndarray
    xg0: np.ndarray
    xr0: np.ndarray
    start_peak_abs_error: float
    evaluations: int
    iterations: int
    budget_limited: bool = False

    def to_dict(self):
        """JSON form."""
        return {"method": "exact vertex over the initial-state box, steepest ascent over segment overwrites "
                          "of the switching signal",
                "peak_abs_error": self.peak_abs_error, "peak_sample": self.peak_sample,
                "peak_output": self.peak_output, "sigma": [int(v) for v in self.sigma], "x0": self.x0.tolist(),
                "xg0": self.xg0.tolist(), "xr0": self.xr0.tolist(),
                "start_peak_abs_error": self.start_peak_abs_error, "evaluations": self.evaluations,
                "iterations": self.iterations, "stopped_by_sample_budget": self.budget_limited}

    def text(self):
        return (f"worst-case search: peak |e| {self.peak_abs_error:.6g} at sample {self.peak_sample}, output "
                f"{self.peak_output} (best start {self.start_peak_abs_error:.6g}; {self.evaluations} signals, "
                f"{self.iterations} moves)")


def _probe_states(box):
    """Centre plus one scaled unit vector per randomised component: ``(1 + q, d)``."""
    free = np.flatnonzero(box.scale > 0)
    z = np.zeros((1 + free.size, box.center.shape[0]))
    z[0] = box.center
    z[1 + np.arange(free.size), free] = box.scale[free]
    return z, free


def evaluate_signals(loop, box, sigmas):
    """The exact box maximum of the peak error for each signal.

    Parameters
    ----------
    loop : ClosedLoop
    box : InitialStateBox
    sigmas : ndarray of int (C, K)

    Returns
    -------
    value : ndarray (C,)
        ``max_{k,j} max_{z0 in box} |e_j(k)|``.
    k_best, j_best : ndarray of int (C,)
        Where the maximum is reached (first sample, lowest output on ties).
    """
    sigmas = np.asarray(sigmas, dtype=np.int64)
    probes, _ = _probe_states(box)
    q1 = probes.shape[0]
    C, K = sigmas.shape
    value, k_best, j_best = np.full(C, -1.0), np.zeros(C, dtype=np.int64), np.zeros(C, dtype=np.int64)
    per = max(1, MAX_BATCH_RUNS // q1)
    for a in range(0, C, per):
        b = min(C, a + per)
        c = b - a
        z0 = np.tile(probes, (c, 1))
        sig = np.repeat(sigmas[a:b], q1, axis=0)
        val, kb, jb = value[a:b], k_best[a:b], j_best[a:b]

        def observe(k, e):
            ae = np.abs(e).reshape(c, q1, -1)
            bound = ae[:, 0, :] + ae[:, 1:, :].sum(axis=1)
            j = np.argmax(bound, axis=1)
            v = bound[np.arange(c), j]
            better = v > val
            val[better], kb[better], jb[better] = v[better], k, j[better]

        run_batch(loop, z0, sig, observe=observe)
    return value, k_best, j_best


def _neighbours(sigma, n_modes, k_peak):
    K = sigma.shape[0]
    lo, hi = max(0, k_peak - POSITIONS_BEFORE_PEAK), min(K - 1, k_peak + POSITIONS_AFTER_PEAK)
    out = []
    seen = set()
    for t in range(lo, hi + 1):
        for L in SEGMENT_LENGTHS:
            seg = slice(t, min(K, t + L))
            for mode in range(1, n_modes + 1):
                if np.all(sigma[seg] == mode):
                    continue
                cand = sigma.copy()
                cand[seg] = mode
                key = cand.tobytes()
                if key not in seen:
                    seen.add(key)
                    out.append(cand)
    return np.array(out) if out else np.zeros((0, K), dtype=np.int64)


def search_worst_case(loop, samples, box, starts, iterations=20):
    """Search a switching signal and an initial state in ``box`` that maximise the peak error.

    Parameters
    ----------
    loop : ClosedLoop
    samples : int
        ``K``.
    box : InitialStateBox
        Initial states allowed (the campaign's distribution's support).
    starts : sequence of array_like
        Starting signals (each of length ``samples``, 1-based modes).
    iterations : int
        Largest number of ascent moves.

    Returns
    -------
    WorstCase
    """
    starts = np.array([np.asarray(s, dtype=np.int64)[:samples] for s in starts])
    val, kb, jb = evaluate_signals(loop, box, starts)
    evaluations = len(starts)
    best = int(np.lexsort((np.arange(len(starts)), -val))[0])
    sigma, J, k_peak, j_peak = starts[best].copy(), float(val[best]), int(kb[best]), int(jb[best])
    start_value = J
    moves = 0
    probes_per_signal = 1 + int(np.count_nonzero(box.scale > 0))
    spent = evaluations * probes_per_signal * samples
    budget_limited = False
    while moves < iterations:
        cands = _neighbours(sigma, loop.n_modes, k_peak)
        if len(cands) == 0:
            break
        cost = len(cands) * probes_per_signal * samples
        if spent + cost > SAMPLE_BUDGET:
            budget_limited = True
            break
        spent += cost
        v, k, j = evaluate_signals(loop, box, cands)
        evaluations += len(cands)
        i = int(np.lexsort((np.arange(len(cands)), -v))[0])
        if not v[i] > J * (1 + 1e-12):
            break
        sigma, J, k_peak, j_peak = cands[i], float(v[i]), int(k[i]), int(j[i])
        moves += 1
    # the vertex that attains the bound at (k_peak, j_peak)
    probes, free = _probe_states(box)
    trace, _ = simulate_batch(loop, probes, np.repeat(sigma[None, :], probes.shape[0], axis=0))
    at = trace[:, k_peak, j_peak]
    s0 = 1.0 if at[0] >= 0 else -1.0
    z = box.center.copy()
    z[free] += s0 * np.where(at[1:] >= 0, 1.0, -1.0) * box.scale[free]
    trace, m = simulate_batch(loop, z[None, :], sigma[None, :])
    ae = np.abs(trace[0])
    k_real, j_real = np.unravel_index(int(np.argmax(ae)), ae.shape)
    x0, xg0, xr0 = loop.split(z)
    return WorstCase(peak_abs_error=float(ae.max()), peak_sample=int(k_real), peak_output=int(j_real) + 1,
                     sigma=sigma, x0=x0.copy(), xg0=xg0.copy(), xr0=xr0.copy(), start_peak_abs_error=start_value,
                     evaluations=evaluations, iterations=moves, budget_limited=budget_limited)
