"""Worst-case search within the campaign's signal family: a switching signal and initial state that maximise the peak.

The problem: maximise ``J = max_{k, j} |e_j(k)|`` over the switching signals
``σ`` of ``K`` samples that the campaign's family can produce, and initial
states ``z0`` in the campaign's box ``center ± scale``.  The families'
supports: ``iid`` and ``markov:P`` with ``0 < P < 1`` produce every signal
(arbitrary switching); ``dwell:D`` every signal whose completed dwells last at
least ``D`` samples; ``markov:1`` the signals that switch at every sample;
``markov:0``, ``witness`` and one-mode systems a finite list, searched
exhaustively.

The inner maximisation over ``z0`` is exact.  The loop is linear, so for a
fixed ``σ`` every error is a linear function of the initial state,
``e_j(k) = c_kj^T z0``, and over a box its largest magnitude is
``|c_kj^T center| + sum_i scale_i |c_kj,i|``, reached at a vertex.  One
batched simulation of ``1 + q`` runs (the centre and one scaled unit vector
per randomised component) gives that bound for every ``k, j`` at once.

The outer maximisation over ``σ`` is a steepest-ascent local search: from the
best of the starting signals in the family (the campaign's worst runs,
repetitions of the JSR witness words, constant modes), evaluate every
neighbour in the family that overwrites a segment of 1, 2, 4 or 8 samples
(and D, 2D, 4D, 8D under ``dwell:D``) with one mode, nearest the current
peak first, all in batched calls generated as they are simulated (no signal
is stored per candidate); move to the best, and stop at a local optimum,
after ``iterations`` moves, at ``SAMPLE_BUDGET`` simulated samples or at the
time budget (``seconds``).  It never reports less than the best start: a
lower bound on the family's worst case, not a certificate (except when the
search is exhaustive).  Stopped by its time budget, the result depends on
the machine's speed; the result says why it stopped.
"""

import time
from dataclasses import dataclass

import numpy as np

from cosim.reference.batch import run_batch

__all__ = ["WorstCase", "search_worst_case", "evaluate_signals", "family_support"]

SEGMENT_LENGTHS = (1, 2, 4, 8)
MAX_BATCH_RUNS = 4096
POSITIONS_BEFORE_PEAK = 128
POSITIONS_AFTER_PEAK = 8
SAMPLE_BUDGET = 3 * 10 ** 8  # closed-loop samples the search may simulate (about a minute on one core)
EXHAUSTIVE_LIMIT = 4096  # a finite family of at most this many signals is searched exhaustively


@dataclass(frozen=True, eq=False)
class Support:
    """The signals a family produces: completed dwells of ``min_run..max_run`` samples, or the list ``signals``."""

    family: str
    scope: str
    min_run: int = 1
    max_run: int = None
    signals: np.ndarray = None

    def admits(self, sigma):
        if self.signals is not None:
            return bool(np.any(np.all(self.signals == sigma, axis=1)))
        starts, ends = _run_bounds(sigma)
        lengths = ends - starts + 1
        return bool(np.all(lengths <= (self.max_run or len(sigma))) and np.all(lengths[:-1] >= self.min_run))


def family_support(family, n_modes, samples):
    """The :class:`Support` of a :class:`~cosim.campaign.scenarios.SignalFamily` (``None``: arbitrary switching)."""
    K, text = samples, ("iid" if family is None else family.text())
    kind = "iid" if family is None else family.kind
    finite = None
    if n_modes == 1:
        finite = np.ones((1, K), dtype=np.int64)
    elif kind == "witness":
        finite = np.unique(np.array([[w[(ph + k) % len(w)] for k in range(K)] for w in family.words
                                     for ph in range(len(w))], dtype=np.int64), axis=0)
    elif kind == "markov" and family.p_switch == 0.0:
        finite = np.repeat(np.arange(1, n_modes + 1)[:, None], K, axis=1)
    if finite is not None:
        return Support(text, f"exhaustive over the {len(finite)} signal(s) of {text}", signals=finite)
    if kind == "dwell":
        return Support(text, f"within {text} (every completed dwell >= {family.dwell} samples)", min_run=family.dwell)
    if kind == "markov" and family.p_switch == 1.0:
        return Support(text, f"within {text} (a switch at every sample)", max_run=1)
    return Support(text, f"within {text} (arbitrary switching)")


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
    family, scope : str
        The signal family searched, and how (``within ...`` or ``exhaustive over ...``).
    stopped_by : str
        ``local optimum``, ``iterations``, ``exhaustive``, ``sample budget`` or ``time budget of S s``.
    seconds : float
        Time the search took (not in :meth:`to_dict`: the campaign reports it with its execution).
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
    family: str = "iid"
    scope: str = "within iid (arbitrary switching)"
    stopped_by: str = "local optimum"
    seconds: float = 0.0

    def to_dict(self):
        """JSON form."""
        return {"method": "exact vertex over the initial-state box, steepest ascent over segment overwrites "
                          "of the switching signal within the campaign's signal family",
                "family": self.family, "scope": self.scope,
                "peak_abs_error": self.peak_abs_error, "peak_sample": self.peak_sample,
                "peak_output": self.peak_output, "sigma": [int(v) for v in self.sigma], "x0": self.x0.tolist(),
                "xg0": self.xg0.tolist(), "xr0": self.xr0.tolist(),
                "start_peak_abs_error": self.start_peak_abs_error, "evaluations": self.evaluations,
                "iterations": self.iterations, "stopped_by": self.stopped_by}

    def text(self):
        return (f"worst-case search {self.scope}: peak |e| {self.peak_abs_error:.6g} at sample {self.peak_sample}, "
                f"output {self.peak_output} (best start {self.start_peak_abs_error:.6g}; {self.evaluations} signals, "
                f"{self.iterations} moves; stopped: {self.stopped_by})")


class _OutOfTime(Exception):
    pass


def _run_bounds(sigma):
    """Start and end (inclusive) of each run of equal modes."""
    change = np.flatnonzero(sigma[1:] != sigma[:-1]) + 1
    return np.r_[0, change], np.r_[change, len(sigma)] - 1


def _probe_states(box):
    """Centre plus one scaled unit vector per randomised component: ``(1 + q, d)``."""
    free = np.flatnonzero(box.scale > 0)
    z = np.zeros((1 + free.size, box.center.shape[0]))
    z[0] = box.center
    z[1 + np.arange(free.size), free] = box.scale[free]
    return z, free


def _evaluate(loop, box, count, columns, samples, deadline=None, clock=time.monotonic):
    """Box maxima of ``count`` candidates; ``columns(a, b)`` gives ``k -> modes`` of candidates ``a..b-1``.

    Returns ``(value, k_best, j_best, done)``: ``done`` candidates (a prefix) were evaluated before the deadline.
    """
    probes, _ = _probe_states(box)
    q1 = probes.shape[0]
    value, k_best, j_best = np.full(count, -1.0), np.zeros(count, dtype=np.int64), np.zeros(count, dtype=np.int64)
    per = max(1, MAX_BATCH_RUNS // q1)
    for a in range(0, count, per):
        b = min(count, a + per)
        c, col = b - a, columns(a, b)
        val, kb, jb = value[a:b].copy(), k_best[a:b].copy(), j_best[a:b].copy()

        def observe(k, e):
            if deadline is not None and k % 32 == 31 and clock() > deadline:
                raise _OutOfTime
            ae = np.abs(e).reshape(c, q1, -1)
            bound = ae[:, 0, :] + ae[:, 1:, :].sum(axis=1)
            j = np.argmax(bound, axis=1)
            v = bound[np.arange(c), j]
            better = v > val
            val[better], kb[better], jb[better] = v[better], k, j[better]

        try:
            run_batch(loop, np.tile(probes, (c, 1)), lambda k: np.repeat(col(k), q1), samples=samples,
                      observe=observe)
        except _OutOfTime:
            return value, k_best, j_best, a
        value[a:b], k_best[a:b], j_best[a:b] = val, kb, jb
        if deadline is not None and clock() > deadline:
            return value, k_best, j_best, b
    return value, k_best, j_best, count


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
    value, k_best, j_best, _ = _evaluate(loop, box, len(sigmas), lambda a, b: (lambda k: sigmas[a:b, k]),
                                         sigmas.shape[1])
    return value, k_best, j_best


def _moves(sigma, support, n_modes, k_peak):
    """Admissible segment overwrites ``(t, end, mode)`` of ``sigma``, nearest the peak first, without repeats."""
    K = sigma.shape[0]
    lo, hi = max(0, k_peak - POSITIONS_BEFORE_PEAK), min(K - 1, k_peak + POSITIONS_AFTER_PEAK)
    lengths = sorted(set(SEGMENT_LENGTHS) | {support.min_run * f for f in SEGMENT_LENGTHS}) \
        if support.max_run != 1 else [1]
    pos = np.array(sorted(range(lo, hi + 1), key=lambda t: (abs(t - k_peak), t)), dtype=np.int64)
    t, L, m = (g.ravel() for g in np.meshgrid(pos, lengths, np.arange(1, n_modes + 1), indexing="ij"))
    a = np.minimum(t + L, K)
    starts, ends = _run_bounds(sigma)
    rid = np.repeat(np.arange(starts.size), ends - starts + 1)
    rs, re = starts[rid], ends[rid]
    changed = ~((sigma[t] == m) & (re[t] >= a - 1))
    tl, ar = np.maximum(t - 1, 0), np.minimum(a, K - 1)
    has_l, has_r = t > 0, a < K
    merge_l, merge_r = has_l & (sigma[tl] == m), has_r & (sigma[ar] == m)
    ms, me = np.where(merge_l, rs[tl], t), np.where(merge_r, re[ar], a - 1)
    mid = me - ms + 1
    ok = changed & (~has_l | merge_l | (t - rs[tl] >= support.min_run))
    ok &= ~has_r | merge_r | (re[ar] - a + 1 >= support.min_run) | (re[ar] == K - 1)
    ok &= (mid <= (support.max_run or K)) & ((mid >= support.min_run) | (me == K - 1))
    # the same signal from two moves: the changed stretch starts after a leading run of `mode` and ends before a
    # trailing one
    t0 = np.where(sigma[t] == m, re[t] + 1, t)
    a0 = np.where(sigma[a - 1] == m, rs[a - 1], a)
    t, a, m, t0, a0 = t[ok], a[ok], m[ok], t0[ok], a0[ok]
    _, first = np.unique(np.stack([t0, a0, m]), axis=1, return_index=True)
    keep = np.sort(first)
    return t[keep], a[keep], m[keep]


def search_worst_case(loop, samples, box, starts, iterations=20, family=None, seconds=None, clock=time.monotonic):
    """Search a switching signal of the family and an initial state in ``box`` that maximise the peak error.

    Parameters
    ----------
    loop : ClosedLoop
    samples : int
        ``K``.
    box : InitialStateBox
        Initial states allowed (the campaign's distribution's support).
    starts : sequence of array_like
        Starting signals (each of length ``samples``, 1-based modes); those outside the family are left out.
    iterations : int
        Largest number of ascent moves.
    family : SignalFamily, optional
        The campaign's family (default: arbitrary switching).
    seconds : float, optional
        Time budget; the first start is always evaluated.
    clock : callable
        Seconds, for the budget.

    Returns
    -------
    WorstCase
    """
    t_start = clock()
    deadline = None if seconds is None else t_start + seconds
    support = family_support(family, loop.n_modes, samples)
    starts = [np.resize(np.asarray(s, dtype=np.int64), samples) for s in starts]
    cands = [s for s in starts if support.admits(s)] if support.signals is None else []
    if support.signals is not None:
        cands = list(support.signals[:EXHAUSTIVE_LIMIT])
    cands = np.array(cands if cands else starts[:1])
    probes = 1 + int(np.count_nonzero(box.scale > 0))

    def explicit(sig):
        return lambda a, b: (lambda k: sig[a:b, k])

    val, kb, jb, _ = _evaluate(loop, box, 1, explicit(cands), samples)
    done = 1
    if len(cands) > 1:
        v2, k2, j2, n2 = _evaluate(loop, box, len(cands) - 1, explicit(cands[1:]), samples, deadline, clock)
        val, kb, jb, done = np.r_[val, v2[:n2]], np.r_[kb, k2[:n2]], np.r_[jb, j2[:n2]], 1 + n2
    evaluations, spent = done, done * probes * samples
    best = int(np.lexsort((np.arange(done), -val))[0])
    sigma, J, k_peak, j_peak = cands[best].copy(), float(val[best]), int(kb[best]), int(jb[best])
    start_value, moves = J, 0
    stopped = "exhaustive" if support.signals is not None else None
    if done < len(cands):
        stopped = f"time budget of {seconds:g} s"
    while stopped is None:
        if moves >= iterations:
            stopped = "iterations"
            break
        t, a, m = _moves(sigma, support, loop.n_modes, k_peak)
        fit = min(len(t), (SAMPLE_BUDGET - spent) // (probes * samples))
        if len(t) == 0:
            stopped = "local optimum"
            break
        if fit <= 0:
            stopped = "sample budget"
            break
        base = sigma.copy()

        def moved(lo, hi, base=base, t=t, a=a, m=m):
            return lambda k: np.where((t[lo:hi] <= k) & (k < a[lo:hi]), m[lo:hi], base[k])

        v, k, j, n = _evaluate(loop, box, int(fit), moved, samples, deadline, clock)
        evaluations, spent = evaluations + n, spent + n * probes * samples
        if n < fit:
            stopped = f"time budget of {seconds:g} s"
        elif fit < len(t):
            stopped = "sample budget"
        i = int(np.lexsort((np.arange(n), -v[:n]))[0]) if n else None
        if i is None or not v[i] > J * (1 + 1e-12):
            stopped = stopped or "local optimum"
            break
        sigma = base.copy()
        sigma[t[i]:a[i]] = m[i]
        J, k_peak, j_peak = float(v[i]), int(k[i]), int(j[i])
        moves += 1
    return _vertex(loop, box, sigma, k_peak, j_peak, samples, dict(
        start_peak_abs_error=start_value, evaluations=evaluations, iterations=moves, family=support.family,
        scope=support.scope, stopped_by=stopped, seconds=clock() - t_start))


def _vertex(loop, box, sigma, k_peak, j_peak, samples, info):
    """The initial state (a vertex of the box) attaining the bound at ``(k_peak, j_peak)``, and its run's peak."""
    probes, free = _probe_states(box)
    at = np.zeros(probes.shape[0])

    def grab(k, e):
        if k == k_peak:
            at[:] = e[:, j_peak]

    run_batch(loop, probes, lambda k: np.full(probes.shape[0], sigma[k]), samples=samples, observe=grab)
    z = box.center.copy()
    z[free] += (1.0 if at[0] >= 0 else -1.0) * np.where(at[1:] >= 0, 1.0, -1.0) * box.scale[free]
    best = [-1.0, 0, 0]

    def peak(k, e):
        ae = np.abs(e[0])
        j = int(np.argmax(ae))
        if ae[j] > best[0]:
            best[:] = [float(ae[j]), k, j]

    run_batch(loop, z[None, :], sigma[None, :], observe=peak)
    x0, xg0, xr0 = loop.split(z)
    return WorstCase(peak_abs_error=best[0], peak_sample=int(best[1]), peak_output=int(best[2]) + 1, sigma=sigma,
                     x0=x0.copy(), xg0=xg0.copy(), xr0=xr0.copy(), **info)
