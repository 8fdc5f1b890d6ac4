"""Robustness campaigns: many switching scenarios through the batched engine, in-process or on Dask.

A campaign draws ``runs`` scenarios (a switching signal of ``samples``
samples from a :class:`~cosim.campaign.scenarios.SignalFamily` and initial states
from an :class:`~cosim.campaign.scenarios.InitialStateBox`), simulates them with
:func:`cosim.reference.batch.run_batch`, and reports per-run metrics, a summary, the
worst runs (with their σ and initial states), an envelope of ``|e|`` over
time, a worst-case search (:mod:`cosim.campaign.worst_case`) and a replay of the
worst runs through the exported FMUs.

Determinism.  Runs are grouped in fixed blocks of ``block_runs`` by index;
block ``b`` draws everything from ``SeedSequence(seed, spawn_key=(b,))`` (the
``b``-th child of ``SeedSequence(seed)``) and is simulated as one batch.
Chunks (the unit of work of a task) are whole blocks, results are placed by
run index, envelope counts are integers and the worst runs are chosen by
``(peak, run index)``: the result is bit-identical for any chunk size and any
number of workers.

Without ``workers`` or ``scheduler`` everything runs in this process and
Dask is not imported.  BLAS is pinned to one thread (threadpoolctl) for the
simulation, in-process and in every worker.
"""

import hashlib
import importlib.util
import json
import logging
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plant_fmu.errors import DesignError, SimulationError, SpecTypeError, SwregError
from plant_fmu.signals import available_memory

from cosim.reference.batch import ENVELOPE_BINS, ClosedLoop, envelope_bin_edges, run_batch, simulate_batch
from cosim.campaign.scenarios import InitialStateBox, SignalFamily, parse_signal, witness_words

__all__ = ["run_campaign", "CampaignResult", "write_campaign", "metric_columns", "DEFAULT_BLOCK_RUNS",
           "CAMPAIGN_FILES", "PERCENTILES"]

DEFAULT_BLOCK_RUNS = 2048
DEFAULT_CHUNK_BLOCKS = 16
MAX_ENVELOPE_POINTS = 1000
PERCENTILES = (50.0, 90.0, 99.0, 99.9)
ENVELOPE_PERCENTILES = (50.0, 90.0, 99.0, 99.9, 100.0)
CAMPAIGN_FILES = ("campaign.json", "runs.parquet", "envelope.png")
SCHEDULER_TIMEOUT_S = 10.0
REPLAY_TOL = 1e-9
RECORD_SIGMA_BYTES = 1 << 24


def metric_columns(p):
    """Names and dtypes of the per-run metric columns for ``p`` error components."""
    return ([("run", np.int64), ("peak_abs_error", np.float64)]
            + [(f"peak_abs_error[{j + 1}]", np.float64) for j in range(p)]
            + [("peak_sample", np.int32), ("final_abs_error", np.float64), ("settling_sample", np.int32),
               ("x_norm_initial", np.float64), ("x_norm_peak", np.float64)])


def _bytes_per_run(p):
    return sum(np.dtype(t).itemsize for _, t in metric_columns(p))


def _canonical_hash(obj):
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _swreg_version():
    from plant_fmu import __version__

    return __version__


def check_design_for_spec(spec, design):
    """Raise :class:`DesignError` unless ``design`` fits ``spec``: sizes, and matrices when the design carries its spec."""
    design.check_against(spec)
    own = design.spec
    if own is None:
        return
    for i, (a, b) in enumerate(zip(own.modes, spec.modes), start=1):
        for name in ("A", "B", "C", "Ag", "Eg", "D"):
            ma, mb = getattr(a, name), getattr(b, name)
            if ma.shape != mb.shape or not np.allclose(ma, mb, rtol=1e-12, atol=1e-12):
                raise DesignError(f"the design was made for spec {own.name!r}, which differs from spec {spec.name!r} "
                                  f"(matrix {name} of mode {i}); give the spec the design was made for")


@dataclass(frozen=True, eq=False)
class _Job:
    """Everything a worker needs to run blocks (picklable)."""

    loop: ClosedLoop
    signal: SignalFamily
    init: InitialStateBox
    seed: int
    runs: int
    samples: int
    tol: float
    block_runs: int
    keep_worst: int
    envelope_window: int

    def block_rng(self, b):
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence(self.seed, spawn_key=(b,))))

    def block_range(self, b):
        start = b * self.block_runs
        return start, min(start + self.block_runs, self.runs)

    def scenario(self, b):
        """Initial states (block size rows) and a signal source of block ``b``, drawn in the fixed order."""
        rng = self.block_rng(b)
        z0 = self.init.draw(rng, self.block_runs)
        return z0, self.signal.source(rng, self.block_runs, self.loop.n_modes)

    def sigma_rows(self, b, rows):
        """The modes of the given rows of block ``b`` (regenerated from its seed)."""
        _, src = self.scenario(b)
        return np.stack([src(k)[rows] for k in range(self.samples)], axis=1) if len(rows) else \
            np.zeros((0, self.samples), dtype=np.int64)


def _run_block(job, b):
    start, stop = job.block_range(b)
    size = stop - start
    z0, src = job.scenario(b)
    z0 = z0[:size]
    # keep the modes for the worst rows when they fit (int8, at most RECORD_SIGMA_BYTES); else regenerate them
    record = np.empty((job.samples, size), dtype=np.int8) \
        if job.loop.n_modes <= 127 and job.samples * size <= RECORD_SIGMA_BYTES else None

    def column(k):
        col = src(k)[:size]
        if record is not None:
            record[k] = col
        return col

    m = run_batch(job.loop, z0, column, samples=job.samples, tol=job.tol, envelope_window=job.envelope_window)
    peak_all = m.peak_abs_error.max(axis=1)
    cols = {"run": np.arange(start, stop, dtype=np.int64), "peak_abs_error": peak_all}
    for j in range(job.loop.p):
        cols[f"peak_abs_error[{j + 1}]"] = m.peak_abs_error[:, j]
    cols.update({"peak_sample": m.peak_sample.astype(np.int32), "final_abs_error": m.final_abs_error.max(axis=1),
                 "settling_sample": m.settling_sample.astype(np.int32), "x_norm_initial": m.x_norm_initial,
                 "x_norm_peak": m.x_norm_peak})
    # worst rows of the block: largest peak, ties by run index (lexsort: last key first)
    order = np.lexsort((np.arange(size), -peak_all))[:job.keep_worst]
    sigma = record[:, order].T.astype(np.int64) if record is not None else job.sigma_rows(b, order)
    worst = {"rows": order + start, "z0": z0[order], "sigma": sigma,
             "peak": peak_all[order]}
    return cols, m.envelope, worst


_BLAS = {}


def _one_blas_thread():
    """A context that limits BLAS to one thread (threadpoolctl)."""
    from threadpoolctl import ThreadpoolController

    ctl = _BLAS.get("ctl")
    if ctl is None:
        ctl = _BLAS["ctl"] = ThreadpoolController()
    return ctl.limit(limits=1, user_api="blas")


def _run_chunk(job, first_block, n_blocks):
    """Run blocks ``first_block .. first_block + n_blocks - 1``; the unit of work of a task."""
    cpu = time.thread_time()
    with _one_blas_thread():
        parts = [_run_block(job, b) for b in range(first_block, first_block + n_blocks)]
    cpu = time.thread_time() - cpu
    cols = {k: np.concatenate([c[k] for c, _, _ in parts]) for k in parts[0][0]}
    env = parts[0][1].copy()
    for _, e, _ in parts[1:]:
        env += e
    worst = {k: np.concatenate([w[k] for _, _, w in parts]) for k in parts[0][2]}
    return {"first_block": first_block, "n_blocks": n_blocks, "columns": cols, "envelope": env, "worst": worst,
            "cpu_seconds": cpu}


def _connect(scheduler, timeout):
    from dask.distributed import Client

    try:
        return Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SimulationError(f"cannot reach the Dask scheduler at {scheduler} within {timeout:g} s ({first})") from None


def _warm_worker(ignore_sigint=False):
    """Import the engine on a worker before the timed work; in our own cluster, leave Ctrl-C to the master.

    (A terminal's Ctrl-C reaches every process of the group; the master then closes the cluster, which stops
    the workers, instead of each worker printing its own traceback.)
    """
    from threadpoolctl import ThreadpoolController  # noqa: F401

    from cosim import campaign  # noqa: F401

    if ignore_sigint:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    return os.getpid()


def _execute(job, chunks, on_result, workers=None, client=None, processes=True):
    """Run every chunk and hand each result to ``on_result`` as it completes.

    Returns the seconds from the first chunk started (after cluster start-up
    and worker warm-up) to the last result handed over.
    """
    if workers is None and client is None:
        t0 = time.perf_counter()
        for first, count in chunks:
            on_result(_run_chunk(job, first, count))
        return time.perf_counter() - t0
    import dask
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    own_client = client is None
    futures = []
    try:
        if client is None:
            where = {"host": "127.0.0.1"} if processes else {}  # loopback only; in-process workers use inproc://
            # the workers' statistical profiler takes the GIL every 10 ms: about 10% of a chunk here
            with dask.config.set({"distributed.worker.profile.enabled": False}):
                cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=processes,
                                       dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR, **where)
            client = Client(cluster)
        client.run(_warm_worker, ignore_sigint=cluster is not None and processes)
        job_f = client.scatter(job, broadcast=True)
        t0 = time.perf_counter()
        futures = {client.submit(_run_chunk, job_f, first, count, pure=False) for first, count in chunks}
        for fut in as_completed(list(futures)):
            on_result(fut.result())
            futures.discard(fut)  # the last reference: the worker may free the chunk's result now
            fut.release()
        return time.perf_counter() - t0
    finally:
        if futures and client is not None:
            try:
                client.cancel(list(futures))
            except Exception:  # noqa: BLE001 - shutting down must go on
                pass
        if own_client and client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _stats(values):
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)] if v.size else v
    if v.size == 0:
        return None
    pct = np.percentile(v, PERCENTILES)
    out = {"min": float(v.min()), "mean": float(v.mean())}
    out.update({f"p{q:g}": float(x) for q, x in zip(PERCENTILES, pct)})
    out["max"] = float(v.max())
    return out


def _envelope_percentiles(hist, runs):
    """Per window, the upper bin edge at each of ``ENVELOPE_PERCENTILES`` of ``max_j |e_j|``."""
    edges = envelope_bin_edges()
    cum = np.cumsum(hist, axis=1)
    out = {}
    for q in ENVELOPE_PERCENTILES:
        need = max(1, int(math.ceil(q / 100.0 * runs)))
        idx = np.argmax(cum >= need, axis=1)
        out[f"{q:g}"] = edges[idx]
    return out


@dataclass(frozen=True, eq=False)
class CampaignResult:
    """What :func:`run_campaign` found.

    Attributes
    ----------
    config : dict
        Runs, samples, seed, signal, initial-state distribution, tolerance, block size.
    summary : dict
        ``peak_abs_error_max``, ``final_abs_error_max`` and statistics
        (min, mean, percentiles, max) of every metric.
    worst_runs : tuple of dict
        The worst runs by peak ``|e|``: ``run``, ``peak_abs_error`` (largest
        ``|e_j(k)|`` over outputs and samples), per output, ``peak_sample``,
        ``sigma``, ``x0``, ``xg0``, ``xr0``.
    columns : dict
        Per-run metrics, name -> array (see :func:`metric_columns`).
    envelope : dict
        ``window`` (samples), ``time_s`` and percentile bands of ``max_j |e_j|``.
    worst_error_traces : tuple of ndarray
        ``e`` (K x p) of each worst run (batched engine).
    worst_case : dict or None
        The worst-case search (:func:`cosim.campaign.worst_case.search_worst_case`).
    replay : dict or None
        FMU co-simulation of the worst runs: largest deviation from the batched numbers.
    execution : dict
        How it ran (workers, chunks, seconds, samples per second); not part of the result proper.
    """

    config: dict
    summary: dict
    worst_runs: tuple
    columns: dict
    envelope: dict
    worst_error_traces: tuple
    worst_case: dict = None
    replay: dict = None
    execution: dict = field(default_factory=dict)

    @property
    def runs(self):
        return self.config["runs"]

    @property
    def samples(self):
        return self.config["samples"]

    def to_dict(self):
        """The JSON form written to ``campaign.json`` (per-run columns and traces left out)."""
        return {"format": "swreg-campaign", "version": 1, "swreg_version": self.config.get("swreg_version"),
                "runs": self.runs, "samples": self.samples, "seed": self.config["seed"], "config": self.config,
                "summary": self.summary, "worst_runs": list(self.worst_runs), "worst_case_search": self.worst_case,
                "replay": self.replay, "envelope": {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                                                    for k, v in self.envelope.items() if k != "bands"}
                | {"bands": {q: b.tolist() for q, b in self.envelope["bands"].items()}},
                "execution": self.execution}

    def text(self):
        """A short human-readable report."""
        s, c = self.summary, self.config
        pk = s["peak_abs_error"]
        lines = [f"campaign: {c['runs']} runs x {c['samples']} samples, signal {c['signal']['text']}, seed {c['seed']}",
                 f"  peak |e|: max {pk['max']:.4g}, p99.9 {pk['p99.9']:.4g}, p99 {pk['p99']:.4g}, median "
                 f"{pk['p50']:.4g}",
                 f"  final |e|: max {s['final_abs_error_max']:.3e}",
                 f"  settled (|e| < {c['tol']:g} to the end): {100 * s['settling']['settled_fraction']:.2f}% of runs"
                 + (f", latest at {s['settling']['time_s']['max']:g} s" if s["settling"]["time_s"] else "")]
        g = s.get("x_growth")
        if g:
            lines.append(f"  growth of |x| (max_k |x(k)| / |x(0)|): max {g['max']:.4g}, median {g['p50']:.4g}")
        for w in self.worst_runs[:3]:
            lines.append(f"  worst run {w['run']}: peak |e| {w['peak_abs_error']:.6g} at sample {w['peak_sample']}")
        if self.worst_case:
            wc = self.worst_case
            lines.append(f"  worst-case search: peak |e| {wc['peak_abs_error']:.6g} at sample {wc['peak_sample']} "
                         f"(from {wc['start_peak_abs_error']:.6g}; {wc['evaluations']} signals evaluated)")
        if self.replay:
            lines.append(f"  FMU replay of {self.replay['runs']} runs: max deviation from the batched numbers "
                         f"{self.replay['max_deviation']:.2e}"
                         + ("" if self.replay["within_tolerance"] else f" (ABOVE {self.replay['tolerance']:g})"))
        ex = self.execution
        if ex.get("seconds"):
            lines.append(f"  {ex['samples_per_second']:.3g} closed-loop samples/s ({ex['mode']}, "
                         f"{ex['seconds']:.2f} s)")
        return "\n".join(lines)


def _initial_box(spec, design, loop, x0, xg0, xr0, x0_scale):
    cx, cg, cr = spec.initial_state(x0, xg0, xr0, nr=design.nr)
    center = np.concatenate([cx, cg, cr])
    if isinstance(x0_scale, dict):
        unknown = sorted(set(x0_scale) - {"x0", "xg0", "xr0"})
        if unknown:
            raise SimulationError(f"x0_scale has unknown key(s) {', '.join(unknown)}; use x0, xg0, xr0")
        parts = [np.full(size, float(x0_scale.get(name, 0.0)))
                 for name, size in (("x0", loop.n), ("xg0", loop.ng), ("xr0", loop.nr))]
        scale = np.concatenate(parts)
    else:
        scale = np.full(loop.d, float(x0_scale))
    if not np.all(np.isfinite(scale)) or np.any(scale < 0):
        raise SimulationError(f"the initial-state scale must be finite and >= 0; got {x0_scale!r}")
    return InitialStateBox(center=center, scale=scale)


def prepare_out_dir(out, force):
    """Check that ``out`` may be written (absent, empty, or ``force``); raise :class:`SwregError` otherwise."""
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise SwregError(f"{out} exists and is not a folder")
        if any(out.iterdir()) and not force:
            raise SwregError(f"output folder {out} exists and is not empty; not overwriting it (use --force)")
    if not out.parent.exists():
        raise SwregError(f"the parent folder of {out} does not exist")
    return out


def run_campaign(spec, design, runs, samples, signal="iid", seed=0, x0_scale=1.0, x0=None, xg0=None, xr0=None,
                 tol=1e-3, worst=3, replay=True, search_iterations=20, workers=None, scheduler=None, client=None,
                 processes=True, block_runs=DEFAULT_BLOCK_RUNS, chunk_runs=None, out=None, force=False,
                 progress=None, memory_limit=None):
    """Run a robustness campaign.

    Parameters
    ----------
    spec : SwitchingSystem
    design : Design
        Checked against ``spec`` (sizes, and matrices when the design carries its spec).
    runs, samples : int
        Number of scenarios ``R`` and samples per run ``K``.
    signal : str or SignalFamily
        ``"iid"``, ``"dwell:D"``, ``"markov:P"`` or ``"witness"`` (see :class:`SignalFamily`).
    seed : int or None
        Root of the ``SeedSequence``; ``None`` draws fresh entropy (recorded in the result).
    x0_scale : float or dict
        Scale ``S`` of the initial-state box (:class:`InitialStateBox`), for all
        three states or per state (``{"x0": S, "xg0": S, "xr0": S}``, missing = 0).
    x0, xg0, xr0 : array_like, optional
        Centres of the box (default: the spec's initial state).
    tol : float
        Settling tolerance on ``max_j |e_j|``.
    worst : int
        How many worst runs to report (and replay).
    replay : bool
        Co-simulate the worst runs (and the worst-case search's signal) with the exported FMUs.
    search_iterations : int
        Steepest-ascent iterations of the worst-case search (0: no search).
    workers : int, optional
        Start a Dask ``LocalCluster`` with this many single-threaded workers.
    scheduler : str, optional
        Address of an existing Dask scheduler.
    client : dask.distributed.Client, optional
        An existing client (instead of ``workers`` / ``scheduler``).
    processes : bool
        Worker processes (default) or threads for ``workers``.
    block_runs : int
        Runs per block (the unit of randomness and of batching; part of the result's identity).
    chunk_runs : int, optional
        Runs per task, rounded up to whole blocks (default 16 blocks); does not change the result.
    out : path, optional
        Write ``campaign.json``, ``runs.parquet`` and ``envelope.png`` there (see :func:`write_campaign`).
    force : bool
        Replace those files in an existing non-empty folder.
    progress : callable, optional
        ``progress(done_runs, total_runs)``, called as chunks complete.
    memory_limit : int, optional
        Bytes the per-run metrics may take (default: half the available memory).

    Returns
    -------
    CampaignResult
    """
    for name, v in (("runs", runs), ("samples", samples)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
            raise SimulationError(f"{name} must be a positive whole number; got {v!r}")
    runs, samples = int(runs), int(samples)
    if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
        raise SimulationError(f"workers must be at least 1; got {workers!r}")
    if sum(x is not None for x in (workers, scheduler, client)) > 1:
        raise SimulationError("give at most one of workers, scheduler and client")
    if not (isinstance(tol, (int, float)) and np.isfinite(tol) and tol >= 0):
        raise SimulationError(f"tol must be a finite number >= 0; got {tol!r}")
    if int(block_runs) < 1 or (chunk_runs is not None and int(chunk_runs) < 1):
        raise SimulationError("block_runs and chunk_runs must be positive")
    if int(worst) < 1:
        raise SimulationError(f"worst must be at least 1; got {worst!r}")
    if (workers is not None or scheduler is not None) and importlib.util.find_spec("distributed") is None:
        raise SimulationError("workers and scheduler need dask.distributed; install it with "
                              "pip install 'swreg[campaign]' (or run in-process without them)")
    family = parse_signal(signal)
    check_design_for_spec(spec, design)
    p = spec.p
    need = runs * _bytes_per_run(p)
    limit = memory_limit if memory_limit is not None else (lambda a: None if a is None else a // 2)(available_memory())
    if limit is not None and need > limit:
        raise SimulationError(f"{runs} runs need {need / 2 ** 30:.3g} GiB for their per-run metrics; only "
                              f"{limit / 2 ** 30:.3g} GiB may be used here; run fewer runs (or several campaigns "
                              "with different seeds)")
    if out is not None:
        out = prepare_out_dir(out, force)
    if seed is None:
        seed = int(np.random.SeedSequence().entropy)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SimulationError(f"seed must be a whole number >= 0; got {seed!r}")
    seed = int(seed)
    if client is None and scheduler is not None:
        client = _connect(scheduler, SCHEDULER_TIMEOUT_S)  # fail before any work
        own = True
    else:
        own = False
    try:
        return _run(spec, design, runs, samples, family, seed, x0_scale, x0, xg0, xr0, tol, int(worst), replay,
                    int(search_iterations), workers, scheduler, client, processes, int(block_runs), chunk_runs, out,
                    force, progress)
    finally:
        if own:
            client.close()


def _run(spec, design, runs, samples, family, seed, x0_scale, x0, xg0, xr0, tol, worst, replay, search_iterations,
         workers, scheduler, client, processes, block_runs, chunk_runs, out, force, progress):
    loop = ClosedLoop.from_design(spec, design)
    box = _initial_box(spec, design, loop, x0, xg0, xr0, x0_scale)
    from regulator_fmu.verification import closed_loop_matrices

    As = [c[0] for c in closed_loop_matrices(spec, design)]
    words = witness_words(As)
    if family.kind == "witness":
        family = SignalFamily("witness", words=tuple(w for w, _ in words))
    window = max(1, -(-samples // MAX_ENVELOPE_POINTS))
    job = _Job(loop=loop, signal=family, init=box, seed=seed, runs=runs, samples=samples, tol=float(tol),
               block_runs=block_runs, keep_worst=worst, envelope_window=window)
    n_blocks = -(-runs // block_runs)
    if chunk_runs is None:  # a few chunks per worker balance the load; the result does not depend on it
        if workers is not None:
            parallel = int(workers)
        elif client is not None:
            parallel = max(1, len(client.scheduler_info().get("workers", {})))
        else:
            parallel = 1
        per_chunk = max(1, min(DEFAULT_CHUNK_BLOCKS, n_blocks // (4 * parallel)))
    else:
        per_chunk = max(1, -(-int(chunk_runs) // block_runs))
    chunks = [(b, min(per_chunk, n_blocks - b)) for b in range(0, n_blocks, per_chunk)]

    columns = {name: np.empty(runs, dtype=dt) for name, dt in metric_columns(loop.p)}
    hist = np.zeros((-(-samples // window), ENVELOPE_BINS), dtype=np.int64)
    cand = []
    done, cpu = [0], [0.0]

    def on_result(res):
        start = res["first_block"] * block_runs
        stop = min(runs, (res["first_block"] + res["n_blocks"]) * block_runs)
        for name, arr in res["columns"].items():
            columns[name][start:stop] = arr
        hist[...] += res["envelope"]
        cand.append(res["worst"])
        cpu[0] += res["cpu_seconds"]
        done[0] += stop - start
        if progress is not None:
            progress(done[0], runs)

    if workers is None and client is None:
        mode = "in-process"
    else:
        mode = f"dask ({workers} local workers)" if workers is not None else "dask (existing cluster)"
    seconds = _execute(job, chunks, on_result, workers=workers, client=client, processes=processes)

    # worst runs: by peak, ties by run index, after gathering (independent of completion order)
    rows = np.concatenate([c["rows"] for c in cand])
    peaks = np.concatenate([c["peak"] for c in cand])
    pick = np.lexsort((rows, -peaks))[:worst]
    z0s = np.concatenate([c["z0"] for c in cand])[pick]
    sigmas = np.concatenate([c["sigma"] for c in cand])[pick]
    h = spec.sampling_time
    worst_runs, traces = [], []
    for r, z, sg in zip(rows[pick], z0s, sigmas):
        trace, _ = simulate_batch(loop, z[None, :], sg[None, :])
        traces.append(trace[0])
        xx, gg, rr = loop.split(z)
        r = int(r)
        worst_runs.append({"run": r, "peak_abs_error": float(columns["peak_abs_error"][r]),
                           "peak_abs_error_per_output": [float(columns[f"peak_abs_error[{j + 1}]"][r])
                                                         for j in range(loop.p)],
                           "peak_sample": int(columns["peak_sample"][r]),
                           "peak_time_s": float(int(columns["peak_sample"][r]) * h),
                           "final_abs_error": float(columns["final_abs_error"][r]),
                           "settling_sample": int(columns["settling_sample"][r]),
                           "sigma": [int(v) for v in sg], "x0": xx.tolist(), "xg0": gg.tolist(), "xr0": rr.tolist()})

    summary = _summary(columns, loop.p, samples, h, tol)
    bands = _envelope_percentiles(hist, runs)
    envelope = {"window": window, "time_s": np.arange(hist.shape[0]) * window * h,
                "method": "log histogram of max_j |e_j| over each window, 16 bins per octave; upper bin edges",
                "bands": bands}
    config = {"runs": runs, "samples": samples, "seed": seed, "signal": family.to_dict(),
              "initial_state": box.to_dict(loop), "tol": float(tol), "block_runs": block_runs,
              "sampling_time_s": h, "spec": spec.name, "spec_sha256": _canonical_hash(spec.to_dict()),
              "design_sha256": _canonical_hash(design.to_dict()), "swreg_version": _swreg_version(),
              "witness_words": [{"word": list(w), "rho": r} for w, r in words],
              "seed_rule": "block b of block_runs runs draws from SeedSequence(seed, spawn_key=(b,))"}
    worst_case = None
    if search_iterations > 0:
        from cosim.campaign.worst_case import search_worst_case

        starts = [np.asarray(w["sigma"]) for w in worst_runs]
        starts += [np.resize(np.asarray(w), samples) for w, _ in words]
        starts += [np.full(samples, i + 1) for i in range(loop.n_modes)]
        worst_case = search_worst_case(loop, samples, box, starts, iterations=search_iterations).to_dict()
    replayed = _replay(spec, design, loop, worst_runs, traces, worst_case) if replay else None
    execution = {"mode": mode, "chunks": len(chunks), "chunk_runs": per_chunk * block_runs, "seconds": seconds,
                 "samples_per_second": runs * samples / seconds if seconds > 0 else None,
                 "cpu_seconds": cpu[0], "samples_per_cpu_second": runs * samples / cpu[0] if cpu[0] > 0 else None}
    result = CampaignResult(config=config, summary=summary, worst_runs=tuple(worst_runs), columns=columns,
                            envelope=envelope, worst_error_traces=tuple(traces), worst_case=worst_case,
                            replay=replayed, execution=execution)
    if out is not None:
        write_campaign(result, out, force=force, sampling_time=h)
    return result


def _summary(columns, p, samples, h, tol):
    peak = columns["peak_abs_error"]
    settle = columns["settling_sample"]
    settled = settle >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        growth = np.where(columns["x_norm_initial"] > 0, columns["x_norm_peak"] / columns["x_norm_initial"], np.nan)
    return {
        "peak_abs_error_max": float(peak.max()),
        "final_abs_error_max": float(columns["final_abs_error"].max()),
        "peak_abs_error": _stats(peak),
        "peak_abs_error_per_output": [_stats(columns[f"peak_abs_error[{j + 1}]"]) for j in range(p)],
        "final_abs_error": _stats(columns["final_abs_error"]),
        "settling": {"tol": float(tol), "settled_fraction": float(np.count_nonzero(settled) / settled.size),
                     "time_s": _stats(settle[settled] * h) if np.any(settled) else None,
                     "note": "first sample after which max_j |e_j| stays below tol up to the last sample"},
        "x_norm_peak": _stats(columns["x_norm_peak"]),
        "x_growth": _stats(growth),
        "x_growth_note": "max_k ||x(k)|| / ||x(0)|| over k = 0..K-1 (runs with x(0) = 0 left out)",
    }


def _replay(spec, design, loop, worst_runs, traces, worst_case):
    """Co-simulate the worst runs (and the searched worst case) with the exported FMUs."""
    from cosim.workflows import export_fmus
    from cosim.master import cosimulate

    cases = [(f"run {w['run']}", w, tr) for w, tr in zip(worst_runs, traces)]
    if worst_case is not None:
        z = loop.stack(np.asarray(worst_case["x0"]), np.asarray(worst_case["xg0"]), np.asarray(worst_case["xr0"]))
        tr, _ = simulate_batch(loop, z[None, :], np.asarray(worst_case["sigma"])[None, :])
        cases.append(("worst-case search", worst_case, tr[0]))
    details = []
    with tempfile.TemporaryDirectory(prefix="swreg-campaign-replay-") as tmp:
        first = cases[0][1]
        built = export_fmus(design, spec, tmp, first["x0"], first["xg0"], first["xr0"], sigma=first["sigma"])
        for name, case, trace in cases:
            res = cosimulate(built["plant.fmu"], built["regulator.fmu"], case["sigma"], x0=case["x0"],
                             xg0=case["xg0"], xr0=case["xr0"], progress=False)
            dev = float(np.max(np.abs(res.e - trace)))
            peak_dev = abs(float(np.max(np.abs(res.e))) - case["peak_abs_error"])
            details.append({"case": name, "max_abs_error_deviation": dev, "peak_deviation": peak_dev,
                            "cosim_peak_abs_error": float(np.max(np.abs(res.e)))})
    worst_dev = max(max(d["max_abs_error_deviation"], d["peak_deviation"]) for d in details)
    return {"runs": len(cases), "max_deviation": worst_dev, "tolerance": REPLAY_TOL,
            "within_tolerance": bool(worst_dev <= REPLAY_TOL), "cases": details}


def write_campaign(result, out, force=False, sampling_time=None):
    """Write ``campaign.json``, ``runs.parquet`` and ``envelope.png`` into ``out``, staged.

    Everything is written into a temporary folder beside ``out`` first; then
    the folder is moved into place (or, with ``force`` and an existing
    folder, each file replaces its old version).  An interruption leaves no
    half-written output.
    """
    out = prepare_out_dir(out, force)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.swreg-", dir=out.parent))
    try:
        (staging / "campaign.json").write_text(json.dumps(result.to_dict(), indent=1,
                                                         default=_json_default))
        _write_parquet(result, staging / "runs.parquet")
        from cosim.plots import plot_envelope

        h = sampling_time if sampling_time is not None else result.config["sampling_time_s"]
        plot_envelope(result, staging / "envelope.png", sampling_time=h)
        if not out.exists():
            os.replace(staging, out)
            staging = None
        else:
            for name in CAMPAIGN_FILES:
                os.replace(staging / name, out / name)
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
    return {name: out / name for name in CAMPAIGN_FILES}


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise SpecTypeError(f"{type(obj).__name__} is not JSON serializable")  # a TypeError, as json expects


def _write_parquet(result, path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = dict(result.columns)
    with np.errstate(divide="ignore", invalid="ignore"):
        cols["x_growth"] = np.where(cols["x_norm_initial"] > 0, cols["x_norm_peak"] / cols["x_norm_initial"], np.nan)
    table = pa.table(cols)
    meta = {"swreg.campaign": json.dumps({k: result.config[k] for k in ("runs", "samples", "seed", "block_runs",
                                                                        "tol", "spec_sha256", "design_sha256")})}
    table = table.replace_schema_metadata(meta)
    pq.write_table(table, path, row_group_size=1 << 20)
