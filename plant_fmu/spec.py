"""Switching-system specs: the plant, its exosystem and an optional experiment.

A spec describes the discrete-time linear switching system

    x(t+1)  = A_i x(t) + B_i u(t) + D_i xg(t)
    xg(t+1) = Ag_i xg(t)
    e(t)    = Eg_i xg(t) - C_i x(t)          (reference minus output)

with ``i = sigma(t)`` in ``{1, ..., N}``.  JSON is the file format: a top-level
object with ``sampling_time_s``, ``modes`` (an object keyed ``"1"`` ...
``"N"``, each with ``A``, ``B``, ``C``, ``Ag``, ``Eg`` and optional ``D``,
matrices as nested lists rows first), and optional ``name``, ``description``,
``conventions``, ``experiment`` and ``published`` (reference data, kept as
is).  The experiment block holds ``samples``, ``time_span_s``, ``sigma``
(a list of modes per sample, an object with ``per_sample``, or an object with
``schedule``: a list of ``[first_sample, mode]`` pairs) and
``initial_state`` (a note string, or an object with ``x0``, ``xg0``,
``xr0`` and ``note``).
"""

import copy
import json
import numbers
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .validate import as_matrix, as_vector, bounded, check_fields, positive_int, positive_number, where_text
from .errors import SpecError, SpecTypeError
from .signals import as_sigma, schedule_to_sigma

__all__ = [
    "Mode",
    "Experiment",
    "SwitchingSystem",
    "load_spec",
    "spec_from_dict",
    "default_spec",
    "parse_sigma",
    "schedule_to_sigma",
]

_TOP_FIELDS = {"name", "description", "conventions", "sampling_time_s", "modes", "experiment", "published"}
_MODE_FIELDS = {"A", "B", "C", "Ag", "Eg", "D"}
_EXPERIMENT_FIELDS = {"samples", "time_span_s", "sigma", "initial_state"}
_INITIAL_FIELDS = {"note", "x0", "xg0", "xr0"}
#: published reference matrices ``{"value": rows}`` that the solvability report compares with its own subspaces
_COMPARED = ("V_R_star", "V")


def _check_numbers(value, where):
    """Raise :class:`SpecError` at the first number of a JSON tree that is not finite or beyond a float."""
    if isinstance(value, dict):
        for key, item in value.items():
            _check_numbers(item, f"{where}.{key}")
    elif isinstance(value, list):
        for k, item in enumerate(value):
            _check_numbers(item, f"{where}[{k}]")
    elif isinstance(value, numbers.Real) and not isinstance(value, bool):
        try:
            fits = bool(np.isfinite(float(value)))
        except OverflowError:
            fits = False
        if not fits:  # swreg writes the spec into design files, and reads back finite numbers only
            raise SpecError(f"{where} is {value if isinstance(value, float) else 'an integer beyond a float'}; "
                            "the reference data must hold finite numbers")


def _require_mapping(value, where):
    if not isinstance(value, dict):
        raise SpecTypeError(f"{where} must be a JSON object; got {type(value).__name__}")
    return value


@dataclass(frozen=True, eq=False)
class Mode:
    """The matrices of one mode ``i`` of the plant and exosystem.

    Attributes
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    C : ndarray, shape (p, n)
    Ag : ndarray, shape (ng, ng)
    Eg : ndarray, shape (p, ng)
    D : ndarray, shape (n, ng)
        Disturbance from the exosystem into the plant (zero by default).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Ag: np.ndarray
    Eg: np.ndarray
    D: np.ndarray

    def extended(self):
        """Return ``(A_e, B_e, E_e)`` of the extended system, state ``[x; xg]``.

        ``A_e = [[A, D], [0, Ag]]``, ``B_e = [[B], [0]]``, ``E_e = [-C, Eg]``.
        """
        n, ng = self.A.shape[0], self.Ag.shape[0]
        A_e = np.block([[self.A, self.D], [np.zeros((ng, n)), self.Ag]])
        B_e = np.vstack([self.B, np.zeros((ng, self.B.shape[1]))])
        E_e = np.hstack([-self.C, self.Eg])
        return A_e, B_e, E_e


@dataclass(frozen=True, eq=False)
class Experiment:
    """An experiment: switching signal per sample and initial states.

    Attributes
    ----------
    sigma : ndarray of int or None
        Active mode (1-based) at each sample ``0 .. samples-1``.
    x0, xg0, xr0 : ndarray or None
        Initial states of plant, exosystem and regulator; ``None`` means the
        documented default (zeros for ``x0`` and ``xr0``, ones for ``xg0``).
    time_span : tuple of float or None
        ``(t0, t_end)`` in seconds, as stated in the spec.
    rule, initial_note : str
        Free-text notes carried from the file.
    """

    sigma: np.ndarray = None
    x0: np.ndarray = None
    xg0: np.ndarray = None
    xr0: np.ndarray = None
    time_span: tuple = None
    rule: str = ""
    initial_note: str = ""

    @property
    def samples(self):
        """Number of samples, or ``None`` when no switching signal is given."""
        return None if self.sigma is None else int(self.sigma.shape[0])


def _is_int(v):
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def parse_sigma(value, n_modes=None, samples=None):
    """Read a switching signal in any accepted form (see :func:`plant_fmu.signals.as_sigma`).

    Parameters
    ----------
    value : list of int, ndarray, dict or str
        A per-sample list, ``{"per_sample": [...], "rule": "..."}``,
        ``{"schedule": [[k0, mode], ...], "samples": K}`` or a text form.
    n_modes : int, optional
        Number of modes, to check the range.
    samples : int, optional
        Expected length (required for a schedule without its own ``samples``).

    Returns
    -------
    ndarray of int
    """
    return as_sigma(value, n_modes, samples)


@dataclass(frozen=True, eq=False)
class SwitchingSystem:
    """A discrete-time linear switching plant with exosystem (a spec).

    Attributes
    ----------
    modes : tuple of Mode
        Mode ``i`` (1-based in every message and file) is ``modes[i - 1]``.
    sampling_time : float
        Sampling time ``T_s`` in seconds.
    name, description : str
    experiment : Experiment or None
    published : dict or None
        Reference data carried as is (e.g. the paper's subspaces and gains).
    """

    modes: tuple
    sampling_time: float
    name: str = "switching_system"
    description: str = ""
    experiment: Experiment = None
    published: dict = None
    conventions: dict = None

    @property
    def n_modes(self):
        return len(self.modes)

    @property
    def n(self):
        """Plant states."""
        return self.modes[0].A.shape[0]

    @property
    def m(self):
        """Plant inputs."""
        return self.modes[0].B.shape[1]

    @property
    def p(self):
        """Regulated outputs (= error components)."""
        return self.modes[0].C.shape[0]

    @property
    def ng(self):
        """Exosystem states."""
        return self.modes[0].Ag.shape[0]

    @property
    def n_e(self):
        """Extended states ``n + ng``."""
        return self.n + self.ng

    def mode(self, i):
        """Return mode ``i`` (1-based)."""
        if not _is_int(i) or not 1 <= i <= self.n_modes:
            raise SpecError(f"mode {i!r} does not exist; modes are 1..{self.n_modes}")
        return self.modes[i - 1]

    def stop_time(self, samples):
        """``samples * sampling_time`` in seconds; :class:`SpecError` when it is beyond a float (``1e307 s``)."""
        stop = int(samples) * self.sampling_time
        if not np.isfinite(stop):
            raise SpecError(f"{samples} samples of sampling_time_s {self.sampling_time:g} last longer than a "
                            "float can hold; use a sampling time in seconds")
        return stop

    def extended(self):
        """Lists ``(A_e, B_e, E_e)`` over the modes (see :meth:`Mode.extended`)."""
        triples = [mo.extended() for mo in self.modes]
        return [t[0] for t in triples], [t[1] for t in triples], [t[2] for t in triples]

    def initial_state(self, x0=None, xg0=None, xr0=None, nr=None):
        """Initial states: given ones, else the experiment's, else documented defaults.

        Defaults are ``x0 = 0``, ``xg0 = 1`` (all ones), ``xr0 = 0``.
        Returns ``(x0, xg0, xr0)``; ``xr0`` is ``None`` when ``nr`` is ``None``
        and nothing was given.
        """
        ex = self.experiment or Experiment()
        x0 = ex.x0 if x0 is None else x0
        xg0 = ex.xg0 if xg0 is None else xg0
        xr0 = ex.xr0 if xr0 is None else xr0
        x0 = np.zeros(self.n) if x0 is None else as_vector(x0, "x0", size=self.n)
        xg0 = np.ones(self.ng) if xg0 is None else as_vector(xg0, "xg0", size=self.ng)
        if xr0 is None:
            xr0 = None if nr is None else np.zeros(nr)
        else:
            xr0 = as_vector(xr0, "xr0", size=nr)
        return x0, xg0, xr0

    def to_dict(self):
        """The JSON form (matrices as nested lists); :func:`spec_from_dict` reads it back."""
        modes = {}
        for i, mo in enumerate(self.modes, start=1):
            d = {k: getattr(mo, k).tolist() for k in ("A", "B", "C", "Ag", "Eg")}
            if np.any(mo.D):
                d["D"] = mo.D.tolist()
            modes[str(i)] = d
        out = {"name": self.name, "description": self.description, "sampling_time_s": self.sampling_time, "modes": modes}
        if self.conventions is not None:
            out["conventions"] = copy.deepcopy(self.conventions)
        ex = self.experiment
        if ex is not None:
            e = {}
            if ex.sigma is not None:
                e["samples"] = int(ex.sigma.shape[0])
                e["sigma"] = {"per_sample": ex.sigma.tolist()}
                if ex.rule:
                    e["sigma"]["rule"] = ex.rule
            if ex.time_span is not None:
                e["time_span_s"] = list(ex.time_span)
            init = {k: getattr(ex, k).tolist() for k in ("x0", "xg0", "xr0") if getattr(ex, k) is not None}
            if init:
                if ex.initial_note:
                    init["note"] = ex.initial_note
                e["initial_state"] = init
            elif ex.initial_note:
                e["initial_state"] = ex.initial_note
            out["experiment"] = e
        if self.published is not None:
            out["published"] = copy.deepcopy(self.published)
        return out

    def save(self, path):
        """Write the spec as JSON to ``path`` (refuses to overwrite an existing file)."""
        from .files import atomic_write

        return atomic_write(path, json.dumps(self.to_dict(), indent=1), error=SpecError)


_CONSISTENT = {"A": (0, "rows"), "B": (1, "columns"), "C": (0, "rows"), "Ag": (0, "rows")}


def _same_as_first(name, arr, i, ref):
    """Raise unless ``arr`` (matrix ``name`` of mode ``i``) has mode 1's number of states/inputs/outputs."""
    if ref is None or name not in _CONSISTENT:
        return
    axis, what = _CONSISTENT[name]
    got, want = arr.shape[axis], getattr(ref, name).shape[axis]
    if got != want:
        raise SpecError(
            f"matrix {name} of mode {i} has {got} {what}; expected {want} as in mode 1 "
            "(all modes must have the same numbers of states, inputs, outputs and exosystem states)"
        )


def _matrix(value, name, mode, **shape):
    """:func:`as_matrix` with entries bounded by :data:`~plant_fmu.validate.MAX_ENTRY`."""
    return bounded(as_matrix(value, name, mode=mode, **shape), where_text(name, mode))


def _parse_mode(key, d, i, ref=None):
    """Parse mode ``i``; ``ref`` (mode 1) fixes the sizes, so each matrix is blamed for its own size."""
    _require_mapping(d, f"mode {key}")
    check_fields(d, _MODE_FIELDS, f"mode {key}")
    missing = [k for k in ("A", "B", "C", "Ag", "Eg") if k not in d]
    if missing:
        raise SpecError(f"mode {key} is missing matrix {', '.join(missing)}")
    A = _matrix(d["A"], "A", i)
    _same_as_first("A", A, i, ref)
    n = A.shape[0]
    if A.shape[1] != n:
        raise SpecError(f"matrix A of mode {i} has {A.shape[1]} columns; expected {n} (A must be square)")
    B = _matrix(d["B"], "B", i, rows=n)
    _same_as_first("B", B, i, ref)
    C = _matrix(d["C"], "C", i, cols=n)
    _same_as_first("C", C, i, ref)
    Ag = _matrix(d["Ag"], "Ag", i)
    _same_as_first("Ag", Ag, i, ref)
    ng = Ag.shape[0]
    if Ag.shape[1] != ng:
        raise SpecError(f"matrix Ag of mode {i} has {Ag.shape[1]} columns; expected {ng} (Ag must be square)")
    Eg = _matrix(d["Eg"], "Eg", i, rows=C.shape[0], cols=ng)
    if "D" in d and d["D"] is not None:
        D = _matrix(d["D"], "D", i, rows=n, cols=ng)
    else:
        D = np.zeros((n, ng))
    return Mode(A=A, B=B, C=C, Ag=Ag, Eg=Eg, D=D)


def _check_consistent(modes):
    ref = modes[0]
    for i, mo in enumerate(modes[1:], start=2):
        for name in _CONSISTENT:
            _same_as_first(name, getattr(mo, name), i, ref)


def _parse_experiment(d, n_modes):
    _require_mapping(d, "experiment")
    check_fields(d, _EXPERIMENT_FIELDS, "experiment")
    samples = d.get("samples")
    if samples is not None:
        samples = positive_int(samples, "experiment.samples")
    sigma, rule = None, ""
    if "sigma" in d:
        if isinstance(d["sigma"], str):
            raise SpecTypeError("experiment.sigma must be a list of modes or an object with 'per_sample' or "
                                "'schedule'; got a string")
        sigma = as_sigma(d["sigma"], n_modes, samples, where="sigma", samples_name="experiment.samples")
        if isinstance(d["sigma"], dict):
            rule = str(d["sigma"].get("rule", ""))
    elif samples is not None:
        raise SpecError("experiment.samples is given but experiment.sigma is missing")
    span = d.get("time_span_s")
    if span is not None:
        if (not isinstance(span, (list, tuple)) or len(span) != 2
                or not all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in span)):
            raise SpecError(f"experiment.time_span_s must be [t0, t_end] in seconds; got {span!r}")
        try:
            span = (float(span[0]), float(span[1]))
        except OverflowError:
            span = (np.inf, np.inf)
        if not (np.isfinite(span[0]) and np.isfinite(span[1]) and span[1] > span[0]):
            raise SpecError(f"experiment.time_span_s must have t_end > t0, both finite; got {d['time_span_s']!r}")
    init = d.get("initial_state")
    x0 = xg0 = xr0 = None
    note = ""
    if isinstance(init, str):
        note = init
    elif init is not None:
        _require_mapping(init, "experiment.initial_state")
        check_fields(init, _INITIAL_FIELDS, "experiment.initial_state")
        note = str(init.get("note", ""))
        x0 = as_vector(init["x0"], "x0") if "x0" in init else None
        xg0 = as_vector(init["xg0"], "xg0") if "xg0" in init else None
        xr0 = as_vector(init["xr0"], "xr0") if "xr0" in init else None
    return Experiment(sigma=sigma, x0=x0, xg0=xg0, xr0=xr0, time_span=span, rule=rule, initial_note=note)


def spec_from_dict(d, *, source="spec"):
    """Build and validate a :class:`SwitchingSystem` from its JSON form.

    Parameters
    ----------
    d : dict
        The decoded JSON object.
    source : str
        Where it came from, for messages.

    Raises
    ------
    SpecError, SpecTypeError
        With a message naming the field, matrix, mode and dimension at fault.
    """
    _require_mapping(d, source)
    check_fields(d, _TOP_FIELDS, source)
    if "sampling_time_s" not in d:
        raise SpecError(f"{source} is missing 'sampling_time_s' (the sampling time in seconds)")
    ts = positive_number(d["sampling_time_s"], "sampling_time_s", unit="seconds")
    if "modes" not in d:
        raise SpecError(f"{source} is missing 'modes'")
    modes_d = _require_mapping(d["modes"], "modes")
    if not modes_d:
        raise SpecError("'modes' is empty; a switching system needs at least one mode")
    keys = list(modes_d)
    expected = [str(i) for i in range(1, len(keys) + 1)]
    if sorted(keys, key=lambda k: (len(k), k)) != expected:
        raise SpecError(f"modes must be keyed \"1\"..\"{len(keys)}\"; got {', '.join(map(repr, keys))}")
    first = _parse_mode("1", modes_d["1"], 1)
    modes = (first,) + tuple(_parse_mode(k, modes_d[k], int(k), ref=first) for k in expected[1:])
    _check_consistent(modes)
    experiment = None
    if d.get("experiment") is not None:
        experiment = _parse_experiment(d["experiment"], len(modes))
        n, ng = modes[0].A.shape[0], modes[0].Ag.shape[0]
        if experiment.sigma is not None:
            SwitchingSystem(modes=modes, sampling_time=ts).stop_time(experiment.samples)
        for name, val, size in (("x0", experiment.x0, n), ("xg0", experiment.xg0, ng)):
            if val is not None and val.shape[0] != size:
                raise SpecError(f"vector {name} has {val.shape[0]} entries; expected {size}")
    published = d.get("published")
    if published is not None:
        _check_numbers(_require_mapping(published, "published"), "published")
        for key in _COMPARED:  # the published subspaces the solvability report compares with its own
            entry = published.get(key)
            if isinstance(entry, dict) and entry.get("value") is not None:
                _matrix(entry["value"], f"published.{key}.value", None)
    conventions = d.get("conventions")
    if conventions is not None:
        _require_mapping(conventions, "conventions")
    name = d.get("name", "switching_system")
    description = d.get("description", "")
    for field_name, val in (("name", name), ("description", description)):
        if not isinstance(val, str):
            raise SpecTypeError(f"{field_name} must be a string; got {type(val).__name__}")
    return SwitchingSystem(
        modes=modes,
        sampling_time=ts,
        name=name,
        description=description,
        experiment=experiment,
        published=copy.deepcopy(published),
        conventions=copy.deepcopy(conventions),
    )


def load_spec(path=None):
    """Load a spec from a JSON file; the built-in example when ``path`` is ``None``.

    Raises
    ------
    SpecError
        The file does not exist, is not JSON, or the spec is invalid.
    """
    if path is None:
        return default_spec()
    from .inputs import read_json

    path = Path(path)
    return spec_from_dict(read_json(path, "spec file", SpecError), source=f"spec file {path.name}")


def default_spec():
    """The worked example of Zattoni, Perdon and Conte (2013), shipped with swreg.

    It is the paper's example as transcribed in the reference file, with
    documented initial states added (the source gives none): plant and
    regulator at rest, ``xg0 = [1, 0.1, -0.5, 0.05]``.
    """
    text = resources.files("plant_fmu").joinpath("data/zpc2013_example.json").read_text()
    spec = spec_from_dict(json.loads(text), source="built-in example")
    return SwitchingSystem(
        modes=spec.modes,
        sampling_time=spec.sampling_time,
        name="zpc2013_example",
        description=spec.description,
        experiment=spec.experiment,
        published=spec.published,
        conventions=spec.conventions,
    )
