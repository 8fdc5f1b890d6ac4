"""The options of a campaign, validated once: :class:`CampaignConfig`.

Every option is checked when the configuration is made, before any work,
and a bad one is refused with a one-line :class:`~plant_fmu.errors.SimulationError`
(a ``ValueError``) naming it.  What depends on the system (the initial-state
sizes, the memory the runs need) is checked by :func:`cosim.campaign.run_campaign`
before the first run.
"""

import importlib.util
import math
import numbers
import os
import re
from dataclasses import dataclass, fields
from pathlib import Path

from plant_fmu.errors import SimulationError

__all__ = ["CampaignConfig", "DEFAULT_BLOCK_RUNS", "DEFAULT_SEARCH_SECONDS", "usable_cpus", "parse_scheduler"]

DEFAULT_BLOCK_RUNS = 2048
DEFAULT_SEARCH_SECONDS = 30.0
_ADDRESS = re.compile(r"^(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+):(?P<port>\d{1,5})/?$")
_SCHEMES = ("tcp", "tls", "ws", "wss")


def usable_cpus():
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def parse_scheduler(address):
    """``(scheme, host, port)`` of a Dask scheduler address such as ``tcp://10.0.0.5:8786`` or ``host:8786``."""
    m = _ADDRESS.match(address.strip()) if isinstance(address, str) else None
    scheme = (m.group("scheme") or "tcp") if m else None
    if m is None or scheme not in _SCHEMES or not 0 < int(m.group("port")) < 65536:
        raise SimulationError(f"scheduler {address!r} is not a Dask scheduler address; expected "
                              "tcp://HOST:PORT (or tls://, ws://, wss://; PORT 1..65535)")
    return scheme, m.group("host").strip("[]"), int(m.group("port"))


def _whole(name, v, least, none=False):
    if v is None and none:
        return None
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < least:
        what = "a positive whole number" if least == 1 else f"a whole number >= {least}"
        raise SimulationError(f"{name} must be {what}; got {v!r}")
    return int(v)


def _real(name, v, least=0.0, strict=False):
    ok = isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v) \
        and (v > least if strict else v >= least)
    if not ok:
        raise SimulationError(f"{name} must be a finite number {'>' if strict else '>='} {least:g}; got {v!r}")
    return float(v)


def _flag(name, v):
    if not isinstance(v, bool):
        raise SimulationError(f"{name} must be True or False; got {v!r}")
    return v


def _scale(v):
    if isinstance(v, dict):
        unknown = sorted(set(v) - {"x0", "xg0", "xr0"}, key=str)
        if unknown:
            raise SimulationError(f"x0_scale has unknown key(s) {', '.join(map(str, unknown))}; use x0, xg0, xr0")
        return {k: _real(f"x0_scale[{k!r}]", s) for k, s in v.items()}
    try:
        return _real("the initial-state scale x0_scale", v)
    except SimulationError:
        raise SimulationError(f"the initial-state scale must be finite and >= 0 (or a dict of x0, xg0, xr0 "
                              f"scales); got {v!r}") from None


def _vector(name, v):
    if v is None:
        return None
    try:
        values = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise SimulationError(f"{name} must be a sequence of numbers; got {v!r}") from None
    if not all(math.isfinite(x) for x in values):
        raise SimulationError(f"{name} must hold finite numbers; got {v!r}")
    return values


@dataclass(frozen=True)
class CampaignConfig:
    """What a campaign runs and how; every option validated when the configuration is made.

    Attributes
    ----------
    runs, samples : int
        Number of scenarios ``R`` and samples per run ``K``.
    signal : str or SignalFamily
        ``"iid"``, ``"dwell:D"``, ``"markov:P"`` or ``"witness"``; kept as a
        :class:`~cosim.campaign.scenarios.SignalFamily`.
    seed : int or None
        Root of the ``SeedSequence``; ``None`` draws fresh entropy now (kept, so the run can be repeated).
    x0_scale : float or dict
        Scale ``S`` of the initial-state box, for all states or per state
        (``{"x0": S, "xg0": S, "xr0": S}``, missing = 0).
    x0, xg0, xr0 : sequence of float, optional
        Centres of the box (default: the spec's initial state).
    tol : float
        Settling tolerance on ``max_j |e_j|``.
    worst : int
        How many worst runs to report (and replay).
    replay : bool
        Co-simulate the worst runs (and the worst-case search's signal) with the exported FMUs.
    search_iterations : int
        Ascent moves of the worst-case search (0: no search).
    search_seconds : float
        Time budget of the worst-case search; it stops there and says so.
    workers : int, optional
        Start a Dask ``LocalCluster`` of this many single-threaded workers: at most the CPUs this process may use.
    scheduler : str, optional
        Address of an existing Dask scheduler.
    processes : bool
        Worker processes (default) or threads for ``workers``.
    block_runs : int
        Runs per block (the unit of randomness; part of the result's identity).
    chunk_runs : int, optional
        Runs per task, rounded up to whole blocks; does not change the result.
    out : path, optional
        Folder for ``campaign.json``, ``runs.parquet`` and ``envelope.png``.
    force : bool
        Replace those files when they exist.
    memory_limit : int, optional
        Bytes the campaign may plan to use (default: half the available memory).
    """

    runs: int
    samples: int
    signal: object = "iid"
    seed: int = 0
    x0_scale: object = 1.0
    x0: tuple = None
    xg0: tuple = None
    xr0: tuple = None
    tol: float = 1e-3
    worst: int = 3
    replay: bool = True
    search_iterations: int = 20
    search_seconds: float = DEFAULT_SEARCH_SECONDS
    workers: int = None
    scheduler: str = None
    processes: bool = True
    block_runs: int = DEFAULT_BLOCK_RUNS
    chunk_runs: int = None
    out: Path = None
    force: bool = False
    memory_limit: int = None

    def __post_init__(self):
        from cosim.campaign.scenarios import parse_signal

        def put(name, value):
            object.__setattr__(self, name, value)

        put("runs", _whole("runs", self.runs, 1))
        put("samples", _whole("samples", self.samples, 1))
        put("signal", parse_signal(self.signal))
        if self.seed is None:
            import numpy as np

            put("seed", int(np.random.SeedSequence().entropy))
        put("seed", _whole("seed", self.seed, 0))
        put("x0_scale", _scale(self.x0_scale))
        for name in ("x0", "xg0", "xr0"):
            put(name, _vector(name, getattr(self, name)))
        put("tol", _real("tol", self.tol))
        put("worst", _whole("worst", self.worst, 1))
        put("replay", _flag("replay", self.replay))
        put("search_iterations", _whole("search_iterations", self.search_iterations, 0))
        put("search_seconds", _real("search_seconds", self.search_seconds, strict=True))
        put("processes", _flag("processes", self.processes))
        put("force", _flag("force", self.force))
        put("block_runs", _whole("block_runs", self.block_runs, 1))
        put("chunk_runs", _whole("chunk_runs", self.chunk_runs, 1, none=True))
        put("memory_limit", _whole("memory_limit", self.memory_limit, 1, none=True))
        if self.out is not None:
            if not isinstance(self.out, (str, os.PathLike)) or not str(self.out).strip():
                raise SimulationError(f"out must name a folder; got {self.out!r}")
            put("out", Path(self.out))
        if self.workers is not None and self.scheduler is not None:
            raise SimulationError("give at most one of workers and scheduler")
        put("workers", _whole("workers", self.workers, 1, none=True))
        cpus = usable_cpus()
        if self.workers is not None and self.workers > cpus:
            raise SimulationError(f"workers={self.workers} is more than the {cpus} CPU(s) this process may use; "
                                  f"use at most {cpus} (or a Dask scheduler for a larger cluster)")
        if self.scheduler is not None:
            parse_scheduler(self.scheduler)
        if (self.workers is not None or self.scheduler is not None) and importlib.util.find_spec("distributed") is None:
            raise SimulationError("workers and scheduler need dask.distributed; install it with "
                                  "pip install 'swreg[campaign]' (or run in-process without them)")

    @classmethod
    def from_options(cls, options):
        """A configuration from a dict of keyword options; an unknown name is refused in one line."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(options) - set(names))
        if unknown:
            raise SimulationError(f"unknown campaign option(s) {', '.join(unknown)}; the options are "
                                  f"{', '.join(names)}")
        missing = [n for n in ("runs", "samples") if n not in options]
        if missing:
            raise SimulationError(f"a campaign needs {' and '.join(missing)} (e.g. runs=1000, samples=100)")
        return cls(**options)
