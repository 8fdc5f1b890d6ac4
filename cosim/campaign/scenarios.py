"""Random scenarios for campaigns: switching-signal families and initial-state distributions.

Every draw comes from one ``numpy.random.Generator`` per block of runs, in a
fixed order (initial states of the whole block first, then the signal's own
choices, then one column of modes per sample), and always for the full block
size, so what a run gets depends only on the seed, the block size and its
index: never on how the runs are split into chunks or workers.
"""

from dataclasses import dataclass

import numpy as np

from plant_fmu.errors import SimulationError

__all__ = ["SignalFamily", "parse_signal", "InitialStateBox", "witness_words", "SIGNAL_KINDS"]

SIGNAL_KINDS = ("iid", "dwell", "markov", "witness")


@dataclass(frozen=True)
class SignalFamily:
    """A family of random switching signals.

    Attributes
    ----------
    kind : str
        ``"iid"``: each sample's mode uniform on ``1..N``, independently.
        ``"dwell"``: the first mode uniform; every mode is held at least
        ``dwell`` samples, then at each sample the signal switches with
        probability 1/2 to a uniformly chosen other mode.
        ``"markov"``: the first mode uniform; at each later sample the signal
        switches with probability ``p_switch`` to a uniformly chosen other mode.
        ``"witness"``: periodic repetition of one of ``words`` (chosen uniformly
        per run) started at a uniform phase.
    dwell : int or None
    p_switch : float or None
    words : tuple of tuple of int
        For ``"witness"``: the words (1-based modes), worst first.
    """

    kind: str
    dwell: int = None
    p_switch: float = None
    words: tuple = ()

    def text(self):
        """The command-line form (``iid``, ``dwell:D``, ``markov:P``, ``witness``)."""
        if self.kind == "dwell":
            return f"dwell:{self.dwell}"
        if self.kind == "markov":
            return f"markov:{self.p_switch!r}"
        return self.kind

    def to_dict(self):
        """JSON form."""
        out = {"kind": self.kind, "text": self.text()}
        if self.dwell is not None:
            out["dwell"] = self.dwell
        if self.p_switch is not None:
            out["p_switch"] = self.p_switch
        if self.words:
            out["words"] = [list(w) for w in self.words]
        return out

    def source(self, rng, size, n_modes):
        """A function ``k -> (size,)`` modes, to be called for ``k = 0, 1, ..`` in order."""
        N = n_modes
        if self.kind == "iid":
            return lambda k: rng.integers(1, N + 1, size=size)
        if self.kind == "witness":
            if not self.words:
                raise SimulationError("the witness signal needs at least one word")
            lengths = np.array([len(w) for w in self.words])
            table = np.zeros((len(self.words), int(lengths.max())), dtype=np.int64)
            for i, w in enumerate(self.words):
                table[i, :len(w)] = w
            which = rng.integers(0, len(self.words), size=size)
            phase = rng.integers(0, np.iinfo(np.int64).max, size=size) % lengths[which]
            period = lengths[which]
            return lambda k: table[which, (phase + k) % period]
        state = {"mode": None, "held": None}

        def step(k):
            u = rng.random(size)
            other = rng.integers(1, N, size=size) if N > 1 else np.zeros(size, dtype=np.int64)
            if state["mode"] is None:
                state["mode"] = rng.integers(1, N + 1, size=size)
                state["held"] = np.ones(size, dtype=np.int64)
                return state["mode"]
            if self.kind == "markov":
                switch = u < self.p_switch
            else:
                switch = (state["held"] >= self.dwell) & (u < 0.5)
            if N > 1:
                mode = np.where(switch, (state["mode"] - 1 + other) % N + 1, state["mode"])
            else:
                mode = state["mode"]
            state["held"] = np.where(mode != state["mode"], 1, state["held"] + 1)
            state["mode"] = mode
            return mode

        return step


def parse_signal(text, words=None):
    """Read ``iid``, ``dwell:D`` (integer ``D >= 1``), ``markov:P`` (``0 <= P <= 1``) or ``witness``.

    ``words`` are attached to a ``witness`` family.  Raises :class:`SimulationError`
    with a one-line reason for anything else.
    """
    if isinstance(text, SignalFamily):
        return text
    if not isinstance(text, str):
        raise SimulationError(f"signal must be a string such as 'iid', 'dwell:5', 'markov:0.2' or 'witness'; got {text!r}")
    t = text.strip().lower()
    kind, _, arg = t.partition(":")
    if kind in ("iid", "witness"):
        if arg:
            raise SimulationError(f"signal {text!r}: '{kind}' takes no value")
        return SignalFamily(kind, words=tuple(tuple(int(v) for v in w) for w in (words or ())) if kind == "witness"
                            else ())
    if kind == "dwell":
        try:
            D = int(arg)
        except ValueError:
            D = None
        if D is None or D < 1 or str(D) != arg.strip().lstrip("+"):
            raise SimulationError(f"signal {text!r}: dwell needs a whole number of samples >= 1, e.g. dwell:5")
        return SignalFamily("dwell", dwell=D)
    if kind == "markov":
        try:
            P = float(arg)
        except ValueError:
            P = None
        if P is None or not 0.0 <= P <= 1.0:
            raise SimulationError(f"signal {text!r}: markov needs a switching probability in [0, 1], e.g. markov:0.2")
        return SignalFamily("markov", p_switch=P)
    raise SimulationError(f"unknown signal {text!r}; expected iid, dwell:D, markov:P or witness")


@dataclass(frozen=True, eq=False)
class InitialStateBox:
    """Initial states uniform in a box: ``z0 = center + scale * u``, ``u`` uniform on ``[-1, 1]^d``.

    Each component of ``x0``, ``xg0`` and ``xr0`` is drawn independently,
    uniform on ``[c - s, c + s]`` where ``c`` is the nominal state (the spec's
    experiment, else ``x0 = 0``, ``xg0 = 1``, ``xr0 = 0``) and ``s`` its scale;
    a scale 0 keeps that state fixed at its nominal value.

    Attributes
    ----------
    center, scale : ndarray (d,)
        Over ``z = [x; xg; xr]``.
    """

    center: np.ndarray
    scale: np.ndarray

    def draw(self, rng, size):
        """``(size, d)`` initial states (always ``size * d`` uniform draws)."""
        u = rng.uniform(-1.0, 1.0, size=(size, self.center.shape[0]))
        return self.center + self.scale * u

    def to_dict(self, loop):
        """JSON form, split into ``x0``, ``xg0``, ``xr0``."""
        out = {"distribution": "uniform on [center - scale, center + scale], each component independently"}
        for name, c, s in zip(("x0", "xg0", "xr0"), loop.split(self.center), loop.split(self.scale)):
            out[name] = {"center": c.tolist(), "scale": s.tolist()}
        return out


def _is_power(w):
    """True when ``w`` is a repetition of a shorter word."""
    k = len(w)
    return any(k % q == 0 and w == w[:q] * (k // q) for q in range(1, k))


def witness_words(As, max_depth=None, count=8):
    """The worst words of the joint-spectral-radius search of verification, worst first.

    :func:`regulator_fmu.jsr.ranked_words`: the one word search (primitive
    words, one per rotation class, scored ``rho^(1/k)``), keeping the
    ``count`` best; the first word is verification's witness.

    Returns
    -------
    list of (tuple of int, float)
        ``(word, rho^(1/k))``, 1-based modes.
    """
    from regulator_fmu.jsr import ranked_words

    return ranked_words(As, max_depth, count)
