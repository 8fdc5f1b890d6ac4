"""Running a campaign's runs: seeds, blocks, chunks, and the in-process or Dask executor.

Runs are grouped in fixed blocks of ``block_runs`` by index; block ``b``
draws everything from ``SeedSequence(seed, spawn_key=(b,))`` and is
simulated as one batch (:func:`cosim.reference.batch.run_batch`, whose runs do
not depend on the batch's size, so the last, shorter block gives the runs of
a longer campaign).  A chunk, the unit of work of a task, is whole blocks.

Dask is imported only for ``workers``, ``scheduler`` or a client.  A
scheduler is probed first (TCP connect, then its first bytes), so a closed
port, a wrong address or a peer that accepts and never answers fails within
:data:`SCHEDULER_TIMEOUT_S`.  Dask's own logging is kept quiet while a
cluster starts, runs and stops (set ``SWREG_DEBUG=1`` to see it); its
failures arrive as one :class:`~plant_fmu.errors.SimulationError`.
"""

import ast
import contextlib
import logging
import os
import socket
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from plant_fmu.errors import SimulationError, SwregError, debug_enabled
from regulator_fmu.runtime import blas_threads

from cosim.campaign.config import parse_scheduler
from cosim.campaign.scenarios import InitialStateBox, SignalFamily
from cosim.reference.batch import ClosedLoop, run_batch

__all__ = ["Job", "run_chunk", "plan_chunks", "connect", "execute", "check_main_guard", "SCHEDULER_TIMEOUT_S"]

DEFAULT_CHUNK_BLOCKS = 16
SCHEDULER_TIMEOUT_S = 10.0
RECORD_SIGMA_BYTES = 1 << 24


@dataclass(frozen=True, eq=False)
class Job:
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


def top_runs(worst, keep):
    """The ``keep`` worst of the candidate runs ``worst`` (largest peak, ties by run index)."""
    order = np.lexsort((worst["rows"], -worst["peak"]))[:keep]
    return {k: v[order] for k, v in worst.items()}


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
    order = np.lexsort((np.arange(size), -peak_all))[:job.keep_worst]
    sigma = record[:, order].T.astype(np.int64) if record is not None else job.sigma_rows(b, order)
    return cols, m.envelope, {"rows": order + start, "z0": z0[order], "sigma": sigma, "peak": peak_all[order]}


def run_chunk(job, first_block, n_blocks):
    """Run blocks ``first_block .. first_block + n_blocks - 1``; the unit of work of a task."""
    cpu = time.thread_time()
    with blas_threads():
        parts = [_run_block(job, b) for b in range(first_block, first_block + n_blocks)]
    cpu = time.thread_time() - cpu
    cols = {k: np.concatenate([c[k] for c, _, _ in parts]) for k in parts[0][0]}
    env = parts[0][1].copy()
    for _, e, _ in parts[1:]:
        env += e
    worst = top_runs({k: np.concatenate([w[k] for _, _, w in parts]) for k in parts[0][2]}, job.keep_worst)
    return {"first_block": first_block, "n_blocks": n_blocks, "columns": cols, "envelope": env, "worst": worst,
            "cpu_seconds": cpu}


def plan_chunks(n_blocks, chunk_runs, block_runs, parallel):
    """``(blocks per chunk, [(first block, blocks), ...])``: a few chunks per worker unless ``chunk_runs`` says."""
    if chunk_runs is None:
        per_chunk = max(1, min(DEFAULT_CHUNK_BLOCKS, n_blocks // (4 * parallel)))
    else:
        per_chunk = max(1, -(-int(chunk_runs) // block_runs))
    return per_chunk, [(b, min(per_chunk, n_blocks - b)) for b in range(0, n_blocks, per_chunk)]


def check_main_guard():
    """Refuse to start worker processes from the unguarded top level of a script that each worker imports again.

    Dask starts workers by ``spawn``, which runs the main script again in each new process (as ``__mp_main__``);
    a campaign started from its top level would start again in every worker.
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    name = getattr(getattr(main, "__spec__", None), "name", None) or ""
    if not path or name == "__main__" or name.endswith(".__main__"):
        return  # interactive, -c, or `python -m package`: the main module is not run again
    import dask

    if dask.config.get("distributed.worker.multiprocessing-method", "spawn") == "fork":
        return
    frame, top = sys._getframe(1), None
    while frame is not None:
        if frame.f_globals is main.__dict__ and frame.f_code.co_name == "<module>":
            top = frame
        frame = frame.f_back
    if top is None:
        return
    try:
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read())
    except (OSError, SyntaxError, ValueError):
        return
    line = top.f_lineno
    for stmt in tree.body:
        if stmt.lineno <= line <= (stmt.end_lineno or stmt.lineno):
            if _is_main_guard(stmt):
                return
            raise SimulationError(f"a campaign with worker processes was started from the top level of {path} "
                                  f"(line {line}), which every worker imports again; put it under "
                                  "`if __name__ == \"__main__\":` (or use processes=False)")


def _is_main_guard(stmt):
    if not isinstance(stmt, ast.If) or not isinstance(stmt.test, ast.Compare) or len(stmt.test.ops) != 1:
        return False
    sides = [stmt.test.left, stmt.test.comparators[0]]
    return isinstance(stmt.test.ops[0], ast.Eq) and \
        any(isinstance(s, ast.Name) and s.id == "__name__" for s in sides) and \
        any(isinstance(s, ast.Constant) and s.value == "__main__" for s in sides)


def silence_distributed():
    """Raise Dask's loggers above CRITICAL (unless ``SWREG_DEBUG=1``); returns ``[(logger, old level), ...]``.

    The command line calls it for good: a client being closed after its scheduler went away logs its
    reconnection's cancellation from its own thread, after the campaign has returned.
    """
    if debug_enabled():
        return []
    import distributed  # noqa: F401 - its loggers exist (with its configured levels) once it is imported

    names = ["distributed"] + [n for n in logging.root.manager.loggerDict if n.startswith("distributed.")]
    saved = [(lg, lg.level) for lg in map(logging.getLogger, names)]
    for lg, _ in saved:
        lg.setLevel(logging.CRITICAL + 1)
    return saved


@contextlib.contextmanager
def quiet_distributed():
    """Keep Dask's loggers quiet (their failures reach the caller as exceptions); ``SWREG_DEBUG=1`` leaves them be."""
    saved = silence_distributed()
    try:
        yield
    finally:
        for lg, level in saved:
            lg.setLevel(level)


def _first_line(exc):
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _probe(scheme, host, port, timeout):
    """Connect, and for ``tcp://`` wait for the scheduler's first bytes (a Dask scheduler speaks first)."""
    deadline = time.monotonic() + timeout
    with socket.create_connection((host, port), timeout=timeout) as sock:
        if scheme == "tcp":
            sock.settimeout(max(0.01, deadline - time.monotonic()))
            if not sock.recv(1):
                raise ConnectionError("the peer closed the connection")


def connect(scheduler, timeout=None):
    """A ``dask.distributed.Client`` of the scheduler at ``scheduler``, or a one-line error within ``timeout`` s
    (default :data:`SCHEDULER_TIMEOUT_S`)."""
    timeout = SCHEDULER_TIMEOUT_S if timeout is None else timeout
    scheme, host, port = parse_scheduler(scheduler)
    address = f"{scheme}://{host if ':' not in host else f'[{host}]'}:{port}"
    t0 = time.monotonic()
    try:
        _probe(scheme, host, port, timeout)
    except socket.timeout:
        raise SimulationError(f"cannot reach the Dask scheduler at {scheduler} within {timeout:g} s (no answer)") \
            from None
    except OSError as exc:
        raise SimulationError(f"cannot reach the Dask scheduler at {scheduler} within {timeout:g} s "
                              f"({exc.strerror or _first_line(exc)})") from None
    import dask
    from dask.distributed import Client

    left = max(0.5, timeout - (time.monotonic() - t0))
    made = {}

    def make():  # in a thread, so that a peer that answers but not as a scheduler cannot hold us past the deadline
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{left}s"}):
                made["client"] = Client(address, timeout=left)
        except Exception as exc:  # noqa: BLE001 - e.g. MemoryError when a banner is read as a frame length
            made["error"] = exc

    with quiet_distributed():
        worker = threading.Thread(target=make, name="swreg-dask-connect", daemon=True)
        worker.start()
        worker.join(left + 0.5)
    if "client" in made:
        return made["client"]
    reason = "no answer as a Dask scheduler" if "error" not in made else \
        f"{type(made['error']).__name__}: {_first_line(made['error'])}"
    raise SimulationError(f"cannot reach a Dask scheduler at {scheduler} within {timeout:g} s ({reason})")


def _cluster_errors():
    """What a failing cluster raises (turned into one SimulationError); swreg's own errors pass through."""
    import asyncio
    import concurrent.futures

    from distributed import TimeoutError as DaskTimeout

    kinds = [OSError, TimeoutError, DaskTimeout, asyncio.CancelledError, concurrent.futures.CancelledError]
    with contextlib.suppress(ImportError):
        from distributed.scheduler import KilledWorker

        kinds.append(KilledWorker)
    return tuple(kinds)


def execute(job, chunks, on_result, workers=None, client=None, processes=True):
    """Run every chunk and hand each result to ``on_result`` as it completes.

    Returns the seconds from the first chunk started (after cluster start-up
    and worker warm-up) to the last result handed over.
    """
    if workers is None and client is None:
        t0 = time.perf_counter()
        for first, count in chunks:
            on_result(run_chunk(job, first, count))
        return time.perf_counter() - t0
    if workers is not None and processes:
        check_main_guard()
    errors = _cluster_errors()
    try:
        with quiet_distributed():
            return _execute_dask(job, chunks, on_result, workers, client, processes)
    except SwregError:
        raise
    except errors as exc:
        where = "the local Dask cluster" if client is None else "the Dask cluster"
        raise SimulationError(f"{where} failed ({type(exc).__name__}: {_first_line(exc)})") from None


def _warm_worker(ignore_sigint=False):
    """Import the engine on a worker before the timed work; in our own cluster, leave Ctrl-C to the master.

    (A terminal's Ctrl-C reaches every process of the group; the master then closes the cluster, which stops
    the workers, instead of each worker printing its own traceback.)
    """
    from cosim.campaign import execute  # noqa: F401

    if ignore_sigint:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    return os.getpid()


def _execute_dask(job, chunks, on_result, workers, client, processes):
    import dask
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    own_client = client is None
    futures = set()
    try:
        if client is None:
            where = {"host": "127.0.0.1"} if processes else {}  # loopback only; in-process workers use inproc://
            # the workers' statistical profiler takes the GIL every 10 ms: about 10% of a chunk here
            try:
                with dask.config.set({"distributed.worker.profile.enabled": False}):
                    cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=processes,
                                           dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL, **where)
            except Exception as exc:  # noqa: BLE001 - whatever stopped the start, one line says it
                raise SimulationError(f"the local Dask cluster of {workers} workers did not start "
                                      f"({type(exc).__name__}: {_first_line(exc)})") from None
            client = Client(cluster)
        client.run(_warm_worker, ignore_sigint=cluster is not None and processes)
        job_f = client.scatter(job, broadcast=True)
        t0 = time.perf_counter()
        futures = {client.submit(run_chunk, job_f, first, count, pure=False) for first, count in chunks}
        for fut in as_completed(list(futures)):
            on_result(fut.result())
            futures.discard(fut)  # the last reference: the worker may free the chunk's result now
            fut.release()
        return time.perf_counter() - t0
    finally:
        if futures and client is not None:
            with contextlib.suppress(Exception):  # shutting down must go on
                client.cancel(list(futures))
        if own_client and client is not None:
            with contextlib.suppress(Exception):
                client.close()
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()
