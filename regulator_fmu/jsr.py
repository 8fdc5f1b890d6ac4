"""Joint spectral radius: the one home of the word search, with rigorous bounds.

- **Word search** (:func:`search_words`): spectral radii of the products of
  every primitive word (Lyndon words, one per rotation class) of length
  ``k = 1, 2, ...``, scored ``ρ(A_w)^(1/k)``, depth first with memory
  ``O(k d²)``, in balanced coordinates ``D^-1 A_i D`` (``D`` powers of 2, an
  exact similarity).  The default depth follows a time budget
  (``JSR_SEARCH_SECONDS``): lengths are completed one after the other until it
  runs out.  The best words are kept, ranked.
- **Rigorous lower bound** (:func:`jsr_lower`): the best words' products are
  formed exactly over the rationals and their eigenvalues enclosed in
  interval arithmetic (the roots of the exact characteristic polynomial,
  ``fmpz_poly.complex_roots``); the bound is the lower end of
  the largest modulus, to the power ``1/k``, rounded down.  It is never
  above the truth, and a bound ``>= 1`` proves instability for the periodic
  signal repeating the word.
- **Upper bounds** (:func:`jsr_bounds`, :func:`product_upper_bound`): a
  quadratic norm proved in exact arithmetic (:mod:`regulator_fmu.proof`),
  refined by ``max_w ||A_w||_P^(1/k)`` over all products of length ``k``
  (each norm proved) while the budget allows.
"""

import heapq
import itertools
import math
import time
from dataclasses import dataclass

import numpy as np

from plant_fmu.errors import SpecError

from .numerics import balancing

__all__ = ["JSRLower", "JSRBracket", "search_words", "jsr_lower", "jsr_lower_bound", "ranked_words",
           "product_upper_bound", "jsr_bounds", "validate_depth", "JSR_SEARCH_SECONDS", "MAX_DEPTH"]

#: default time budget of the word search when no depth is given
JSR_SEARCH_SECONDS = 1.0
#: longest word the default search examines
MAX_DEPTH = 40
#: budget for re-evaluating words after the first in interval arithmetic
RIGOROUS_SECONDS = 0.25


def validate_depth(depth):
    """``None`` or a positive int; :class:`SpecError` otherwise."""
    if depth is None:
        return None
    if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)) or depth < 1:
        raise SpecError(f"the JSR depth must be a positive integer; got {depth!r}")
    return int(depth)


def _is_lyndon(w):
    """True when ``w`` is strictly smaller than each of its proper rotations (so primitive)."""
    return all(w < w[s:] + w[:s] for s in range(1, len(w)))


@dataclass(frozen=True)
class _Search:
    words: tuple  # ((word 0-based), float score), best first
    depth: int
    depth_requested: int
    complete: bool


def search_words(As, depth=None, max_seconds=None, keep=8, clock=time.perf_counter):
    """Float search of the ``keep`` best primitive words (see the module docstring).

    ``depth`` ``None``: lengths up to ``MAX_DEPTH`` within ``JSR_SEARCH_SECONDS``
    (and ``max_seconds``); otherwise all lengths up to ``depth`` within ``max_seconds``.  ``clock`` (seconds)
    is read once per word examined.
    """
    depth = requested = validate_depth(depth)
    N = len(As)
    budget = max_seconds
    if depth is None:
        depth = 1 if N == 1 else MAX_DEPTH
        budget = JSR_SEARCH_SECONDS if max_seconds is None else min(max_seconds, JSR_SEARCH_SECONDS)
    D = balancing(As)
    Ab = [np.asarray(A, dtype=float) / D[:, None] * D[None, :] for A in As]
    d = Ab[0].shape[0]
    with np.errstate(over="ignore", invalid="ignore"):  # overflowing products score 0 below
        return _fkm_search(Ab, N, d, depth, requested, budget, keep, clock)


def _fkm_search(Ab, N, d, depth, requested, budget, keep, clock):
    t0 = clock()
    heap = []  # (rounded score, -length, negated word, score): the keep best
    done = 0
    stopped = False
    for k in range(1, depth + 1):
        # Fredricksen-Kessler-Maiorana: pre-necklaces depth first, so only prefixes of Lyndon words are formed
        stack = [((), 1, None)]
        while stack:
            w, p, prod = stack.pop()
            t = len(w) + 1
            if t <= k:
                base = w[t - p - 1] if t - p - 1 >= 0 else 0
                kids = [(w + (j,), t, Ab[j] if prod is None else Ab[j] @ prod) for j in range(N - 1, base, -1)]
                stack.extend(kids)
                stack.append((w + (base,), p, Ab[base] if prod is None else Ab[base] @ prod))
                continue
            if p == k:  # a Lyndon word
                if d and np.all(np.isfinite(prod)):
                    rho = float(np.max(np.abs(np.linalg.eigvals(prod)))) ** (1.0 / k)
                else:
                    rho = 0.0
                # scores equal to 1e-11 count as ties, and ties go to the shorter, then smaller word
                item = (round(rho, 11), -k, tuple(-x for x in w), rho)
                if len(heap) < keep:
                    heapq.heappush(heap, item)
                elif item > heap[0]:
                    heapq.heapreplace(heap, item)
            if budget is not None and clock() - t0 > budget:
                stopped = True
                break
        if stopped:
            break
        done = k
    ranked = [(tuple(-x for x in w), rho) for _, _, w, rho in sorted(heap, reverse=True)]
    # without a requested depth the budget decides how far it goes: that is complete by definition
    return _Search(words=tuple(ranked), depth=done, depth_requested=requested,
                   complete=requested is None or done == depth)


def _lyndon_words(N, k):
    """The Lyndon words of length ``k`` over ``0..N-1`` in lexicographic order (Duval's successor)."""
    w = [-1]
    while w:
        w[-1] += 1
        if len(w) == k:
            yield tuple(w)
        m = len(w)
        while len(w) < k:
            w.append(w[-m])
        while w and w[-1] == N - 1:
            w.pop()


def _radius_lower(Aq, word):
    """Rigorous lower bound of ``ρ(A_w)^(1/k)`` from exact products and eigenvalue enclosures; None if it fails."""
    import flint

    M = Aq[word[0]]
    for j in word[1:]:
        M = Aq[j] * M
    if M.nrows() == 0:
        return 0.0
    # the roots of the exact characteristic polynomial, isolated rigorously (multiple roots included); faster
    # than acb_mat.eig on loops, whose clustered eigenvalues defeat the isolation
    try:
        poly = M.charpoly()
        roots = poly.numer().complex_roots()
        lo = max(abs(r).lower() for r, _mult in roots)
        return _root_down(lo, len(word))
    except (ValueError, ArithmeticError):
        pass
    old = flint.ctx.prec
    flint.ctx.prec = 128
    try:
        ev = [e for e in flint.acb_mat(M).eig(nonstop=True) if e.is_finite()]
        lo = max((abs(e).lower() for e in ev), default=None)
        return None if lo is None else _root_down(lo, len(word))
    except (ValueError, ArithmeticError):
        return None
    finally:
        flint.ctx.prec = old


def _root_down(lo, k):
    """A float not above ``lo^(1/k)`` (``lo`` an arb lower end)."""
    import flint

    if not lo > 0:
        return 0.0
    root = flint.arb(lo) ** (flint.arb(1) / k)
    return max(0.0, math.nextafter(float(root.lower()), -math.inf))


@dataclass(frozen=True)
class JSRLower:
    """A rigorous lower bound of the joint spectral radius.

    Attributes
    ----------
    bound : float
        Never above the truth (interval re-evaluation of the best words).
    word : tuple of int
        The 1-based word that attains ``bound``.
    estimate : float
        The float score of the best word of the search.
    depth, depth_requested : int
        Longest length examined completely, and the length asked for.
    complete : bool
        False when the time budget stopped the search first.
    rigorous : bool
        ``bound`` comes from an interval enclosure (False only if every enclosure failed; ``bound`` is then 0).
    ranked : tuple of (tuple of int, float)
        The best words of the search (1-based) with their float scores.
    """

    bound: float
    word: tuple
    estimate: float
    depth: int
    depth_requested: int
    complete: bool
    rigorous: bool
    ranked: tuple = ()


def jsr_lower(As, depth=None, max_seconds=None, keep=8, exact_As=None, clock=time.perf_counter):
    """Rigorous lower bound: :func:`search_words`, then the best words re-evaluated in interval arithmetic.

    The first word is always re-evaluated; the others while ``RIGOROUS_SECONDS`` allows (on ``clock``, the clock
    of the search's budget too).
    ``exact_As``: the matrices as ``flint.fmpq_mat`` when the caller has them exactly.
    """
    from .proof import exact

    res = search_words(As, depth, max_seconds, keep, clock)
    D = balancing(As)
    if exact_As is None:
        # balanced coordinates are exact (powers of 2) and enclose better
        Aq = [exact(np.asarray(A, dtype=float) / D[:, None] * D[None, :]) for A in As]
    else:
        Aq = list(exact_As)
    t0 = clock()
    best, word, rigorous = 0.0, res.words[0][0] if res.words else (0,), False
    # the float ranking can be wrong in ill-conditioned coordinates: after the best words of the search,
    # every short Lyndon word (by length) is re-evaluated while the budget lasts
    seen = {w for w, _ in res.words}
    short = (w for k in range(1, res.depth + 1) for w in _lyndon_words(len(As), k) if w not in seen)
    candidates = itertools.chain((w for w, _ in res.words), short)
    for k, w in enumerate(candidates):
        if k and clock() - t0 > RIGOROUS_SECONDS:
            break
        lo = _radius_lower(Aq, w)
        if lo is None:
            continue
        if not rigorous or lo > best * (1 + 1e-11):
            best, word = lo, w
        rigorous = True
    ranked = tuple((tuple(j + 1 for j in w), s) for w, s in res.words)
    return JSRLower(bound=best, word=tuple(j + 1 for j in word), estimate=res.words[0][1] if res.words else 0.0,
                    depth=res.depth, depth_requested=res.depth_requested, complete=res.complete,
                    rigorous=rigorous, ranked=ranked)


def jsr_lower_bound(As, depth=None, max_words=None, max_seconds=None, clock=time.perf_counter):
    """Rigorous lower bound on the joint spectral radius from products of length up to ``depth``.

    Parameters
    ----------
    As : sequence of ndarray
    depth : int, optional
        Longest word length (a positive integer); default: as long as the
        time budget ``JSR_SEARCH_SECONDS`` allows (at most ``MAX_DEPTH``).
    max_words : int, optional
        How many of the best words are re-evaluated rigorously (default 8).
    max_seconds : float, optional
        Time budget of the search; the returned depth is the last length examined completely.
    clock : callable, optional
        The clock of that budget, in seconds (default ``time.perf_counter``); read once per word examined.

    Returns
    -------
    (bound, word, depth)
        ``bound`` never above the truth; ``word`` a tuple of 1-based modes.

    Raises
    ------
    SpecError
        When ``depth`` is not a positive integer.
    """
    res = jsr_lower(As, depth, max_seconds, keep=8 if max_words is None else max(1, int(max_words)), clock=clock)
    return res.bound, res.word, res.depth


def ranked_words(As, max_depth=None, count=8):
    """The ``count`` worst primitive words, worst first: ``[(word, score)]``, 1-based; the first is the witness."""
    res = jsr_lower(As, max_depth, keep=max(count, 1))
    words = [(res.word, res.bound)] + [(w, s) for w, s in res.ranked if w != res.word]
    return words[:count]


def _all_words(N, k):
    if k == 0:
        yield ()
        return
    for w in _all_words(N, k - 1):
        for j in range(N):
            yield w + (j,)


def product_upper_bound(As, P, length, max_seconds=5.0, exact_As=None):
    """Proven ``max_w ||A_w||_P^(1/k)`` over all ``N^k`` words of length ``k = length``; ``inf`` if not proved.

    Each word's norm is estimated in floats and proved in exact arithmetic
    (``||A_w||_P <= c`` iff ``c^2 P - A_w^T P A_w >= 0``); the budget
    ``max_seconds`` stops it (``inf``).
    """
    from .proof import _contracts, _sym_exact, dyadic_up, exact, norm_estimate

    t0 = time.perf_counter()
    Aq = list(exact_As) if exact_As is not None else [exact(A) for A in As]
    Pq = _sym_exact(P)
    worst = 0.0
    for w in _all_words(len(As), length):
        if time.perf_counter() - t0 > max_seconds:
            return float("inf")
        Af = np.linalg.multi_dot([As[j] for j in reversed(w)]) if length > 1 else np.asarray(As[w[0]])
        Mq = Aq[w[0]]
        for j in w[1:]:
            Mq = Aq[j] * Mq
        c = dyadic_up(norm_estimate(Af, P, P) * (1 + 1e-9) + 1e-300)
        if not math.isfinite(c) or not _contracts(Pq, Pq, Mq, c):
            return float("inf")
        worst = max(worst, c)
    return math.nextafter(worst ** (1.0 / length), math.inf)


@dataclass(frozen=True)
class JSRBracket:
    """``lower <= JSR <= upper``, both proved; ``gap = upper - lower``; ``word`` attains ``lower``."""

    lower: float
    upper: float
    word: tuple
    upper_source: str

    @property
    def gap(self):
        return self.upper - self.lower


def jsr_bounds(As, depth=None, max_seconds=10.0, product_length=None):
    """Bracket the joint spectral radius of any set (not only stable ones).

    The lower bound is :func:`jsr_lower`.  The upper bound is a common
    quadratic norm found by the Lyapunov LMI on ``A_i / s`` (``s`` just above
    the lower bound, so the scaled set is stable) and proved exactly on the
    given matrices, then refined by :func:`product_upper_bound` for
    ``k = 2, ...`` (or only ``product_length``) within ``max_seconds``.
    """
    from .lyapunov import find_common_lyapunov
    from .proof import prove_common

    t0 = time.perf_counter()
    low = jsr_lower(As, depth, max_seconds=max_seconds)
    s = max(low.estimate, low.bound, 1e-300) * 1.01
    got = find_common_lyapunov([np.asarray(A, float) / s for A in As], lower=low.bound / s, steps=30)
    if got is None:
        return JSRBracket(low.bound, float("inf"), low.word, "none")
    P, rate = got
    proof = prove_common(P, As, rate * s)
    if not proof.ok:
        return JSRBracket(low.bound, float("inf"), low.word, "none")
    upper, source = proof.rate, "quadratic norm"
    lengths = [product_length] if product_length else range(2, 9)
    for k in lengths:
        left = max_seconds - (time.perf_counter() - t0)
        if left <= 0 or len(As) ** k > 4096:
            break
        u = product_upper_bound(As, P, k, max_seconds=left)
        if u < upper:
            upper, source = u, f"products of length {k} in the quadratic norm"
    return JSRBracket(low.bound, upper, low.word, source)
