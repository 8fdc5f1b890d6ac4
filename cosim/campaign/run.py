"""The campaign itself: :func:`run_campaign` checks everything, runs the blocks, and gathers what they found."""

import contextlib
import hashlib
import json
import time

import numpy as np

from plant_fmu.errors import DesignError, SimulationError
from plant_fmu.signals import available_memory, check_samples, result_bytes

from cosim.campaign.config import CampaignConfig
from cosim.campaign.execute import Job, connect, execute, plan_chunks, quiet_distributed, top_runs
from cosim.campaign.scenarios import InitialStateBox, SignalFamily, witness_words
from cosim.campaign.summary import (CampaignResult, bytes_per_run, envelope_percentiles, grid_time, metric_columns,
                                    summarize)
from cosim.reference.batch import ENVELOPE_BINS, ClosedLoop, simulate_batch

__all__ = ["run_campaign", "check_design_for_spec"]

MAX_ENVELOPE_POINTS = 1000


def _canonical_hash(obj):
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def check_design_for_spec(spec, design):
    """Raise :class:`DesignError` unless ``design`` fits ``spec``: sizes, and matrices when the design has its spec."""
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


def _initial_box(spec, design, loop, cfg):
    cx, cg, cr = spec.initial_state(cfg.x0, cfg.xg0, cfg.xr0, nr=design.nr)
    center = np.concatenate([cx, cg, cr])
    s = cfg.x0_scale
    if isinstance(s, dict):
        scale = np.concatenate([np.full(size, s.get(name, 0.0))
                                for name, size in (("x0", loop.n), ("xg0", loop.ng), ("xr0", loop.nr))])
    else:
        scale = np.full(loop.d, s)
    return InitialStateBox(center=center, scale=scale)


def _check_memory(cfg, spec):
    """Refuse, before any work, a campaign whose per-run metrics or per-sample arrays would not fit in memory."""
    avail = available_memory() if cfg.memory_limit is None else 2 * cfg.memory_limit
    limit = None if avail is None else avail // 2
    need = cfg.runs * bytes_per_run(spec.p)
    if limit is not None and need > limit:
        raise SimulationError(f"{cfg.runs} runs need {need / 2 ** 30:.3g} GiB for their per-run metrics; only "
                              f"{limit / 2 ** 30:.3g} GiB may be used here; run fewer runs (or several campaigns "
                              "with different seeds)")
    # per sample: the worst runs' traces and signals, the search's signals and runs, the FMU replay's results
    per_sample = 8 * (cfg.worst * (spec.p + 3) + 4 + 2 * spec.p)
    per_sample += result_bytes(1, spec.p, spec.m) if cfg.replay else 0
    try:
        check_samples(cfg.samples, per_sample, what="the campaign's worst runs, search and replay",
                      memory=None if avail is None else avail - 2 * need)
    except ValueError as exc:
        raise SimulationError(str(exc)) from None


def _config(config, options):
    if config is None:
        return CampaignConfig.from_options(options)
    if not isinstance(config, CampaignConfig):
        raise SimulationError(f"run_campaign(spec, design, config): config must be a CampaignConfig; got "
                              f"{type(config).__name__} (or give the options as keywords: runs=1000, samples=100)")
    if options:
        import dataclasses

        return dataclasses.replace(config, **options)
    return config


def run_campaign(spec, design, config=None, *, client=None, progress=None, **options):
    """Run a robustness campaign.

    Parameters
    ----------
    spec : SwitchingSystem
    design : Design
        Checked against ``spec`` (sizes, and matrices when the design carries its spec).
    config : CampaignConfig, optional
        The options; else they are given as keywords (``runs=..., samples=..., signal=...``; see
        :class:`~cosim.campaign.config.CampaignConfig`), or keywords replace some of ``config``'s.
    client : dask.distributed.Client, optional
        An existing client (instead of the ``workers`` / ``scheduler`` options).
    progress : callable, optional
        ``progress(done_runs, total_runs)``, called as chunks complete.

    Returns
    -------
    CampaignResult

    Notes
    -----
    With ``workers`` (worker processes), call it under ``if __name__ == "__main__":`` in a script: each worker
    imports the script again, and a campaign started from its top level is refused in one line.
    """
    cfg = _config(config, options)
    if client is not None and (cfg.workers is not None or cfg.scheduler is not None):
        raise SimulationError("give at most one of workers, scheduler and client")
    check_design_for_spec(spec, design)
    loop = ClosedLoop.from_design(spec, design)
    box = _initial_box(spec, design, loop, cfg)
    _check_memory(cfg, spec)
    if cfg.out is not None:
        from cosim.campaign.output import campaign_targets

        campaign_targets(cfg.out, cfg.force)  # fail before any work
    if client is not None or cfg.scheduler is None:
        return _run(spec, design, cfg, loop, box, client, progress)
    with quiet_distributed():  # the client's own reconnection attempts log tracebacks when the scheduler goes away
        client = connect(cfg.scheduler)
        try:
            return _run(spec, design, cfg, loop, box, client, progress)
        finally:
            with contextlib.suppress(Exception):
                client.close()


def _run(spec, design, cfg, loop, box, client, progress):
    from regulator_fmu.verification import closed_loop_matrices

    words = witness_words([c[0] for c in closed_loop_matrices(spec, design)])
    family = cfg.signal
    if family.kind == "witness":
        family = SignalFamily("witness", words=tuple(w for w, _ in words))
    runs, samples, block_runs = cfg.runs, cfg.samples, cfg.block_runs
    window = max(1, -(-samples // MAX_ENVELOPE_POINTS))
    job = Job(loop=loop, signal=family, init=box, seed=cfg.seed, runs=runs, samples=samples, tol=cfg.tol,
              block_runs=block_runs, keep_worst=cfg.worst, envelope_window=window)
    n_blocks = -(-runs // block_runs)
    parallel = cfg.workers or (max(1, len(client.scheduler_info().get("workers", {}))) if client is not None else 1)
    per_chunk, chunks = plan_chunks(n_blocks, cfg.chunk_runs, block_runs, parallel)

    columns = {name: np.empty(runs, dtype=dt) for name, dt in metric_columns(loop.p)}
    hist = np.zeros((-(-samples // window), ENVELOPE_BINS), dtype=np.int64)
    state = {"worst": None, "done": 0, "cpu": 0.0}

    def on_result(res):
        start = res["first_block"] * block_runs
        stop = min(runs, (res["first_block"] + res["n_blocks"]) * block_runs)
        for name, arr in res["columns"].items():
            columns[name][start:stop] = arr
        hist[...] += res["envelope"]
        w = res["worst"] if state["worst"] is None else \
            {k: np.concatenate([state["worst"][k], res["worst"][k]]) for k in res["worst"]}
        state["worst"] = top_runs(w, cfg.worst)  # the same runs whatever the order the chunks complete in
        state["cpu"] += res["cpu_seconds"]
        state["done"] += stop - start
        if progress is not None:
            progress(state["done"], runs)

    if cfg.workers is None and client is None:
        mode = "in-process"
    else:
        mode = f"dask ({cfg.workers} local workers)" if cfg.workers is not None else "dask (existing cluster)"
    seconds = execute(job, chunks, on_result, workers=cfg.workers, client=client, processes=cfg.processes)

    h = spec.sampling_time
    worst_runs, traces = _worst_runs(loop, columns, state["worst"], h)
    config = {"runs": runs, "samples": samples, "seed": cfg.seed, "signal": family.to_dict(),
              "initial_state": box.to_dict(loop), "tol": cfg.tol, "block_runs": block_runs,
              "sampling_time_s": h, "spec": spec.name, "spec_sha256": _canonical_hash(spec.to_dict()),
              "design_sha256": _canonical_hash(design.to_dict()), "swreg_version": _swreg_version(),
              "witness_words": [{"word": list(w), "rho": r} for w, r in words],
              "seed_rule": "block b of block_runs runs draws from SeedSequence(seed, spawn_key=(b,))"}
    worst_case, search_seconds = None, 0.0
    if cfg.search_iterations > 0:
        worst_case, search_seconds = _search(loop, family, box, worst_runs, words, cfg, h)
    replayed = None
    if cfg.replay:
        from cosim.campaign.replay import replay_worst

        replayed = replay_worst(spec, design, loop, worst_runs, traces, worst_case)
    execution = {"mode": mode, "chunks": len(chunks), "chunk_runs": per_chunk * block_runs, "seconds": seconds,
                 "samples_per_second": runs * samples / seconds if seconds > 0 else None,
                 "cpu_seconds": state["cpu"], "search_seconds": search_seconds,
                 "samples_per_cpu_second": runs * samples / state["cpu"] if state["cpu"] > 0 else None}
    result = CampaignResult(config=config, summary=summarize(columns, loop.p, h, cfg.tol),
                            worst_runs=tuple(worst_runs), columns=columns,
                            envelope={"window": window, "time_s": np.arange(hist.shape[0]) * window * h,
                                      "method": "log histogram of max_j |e_j| over each window, 16 bins per "
                                                "octave; upper bin edges",
                                      "bands": envelope_percentiles(hist, runs)},
                            worst_error_traces=tuple(traces), worst_case=worst_case, replay=replayed,
                            execution=execution)
    if cfg.out is not None:
        from cosim.campaign.output import write_campaign

        write_campaign(result, cfg.out, force=cfg.force, sampling_time=h)
    return result


def _worst_runs(loop, columns, worst, h):
    """The worst runs' records (by peak, ties by run index) and their error traces."""
    records, traces = [], []
    for r, z, sg in zip(worst["rows"], worst["z0"], worst["sigma"]):
        trace, _ = simulate_batch(loop, z[None, :], sg[None, :])
        traces.append(trace[0])
        xx, gg, rr = loop.split(z)
        r = int(r)
        k = int(columns["peak_sample"][r])
        records.append({"run": r, "peak_abs_error": float(columns["peak_abs_error"][r]),
                        "peak_abs_error_per_output": [float(columns[f"peak_abs_error[{j + 1}]"][r])
                                                      for j in range(loop.p)],
                        "peak_sample": k, "peak_time_s": grid_time(k * h),
                        "final_abs_error": float(columns["final_abs_error"][r]),
                        "settling_sample": int(columns["settling_sample"][r]),
                        "sigma": [int(v) for v in sg], "x0": xx.tolist(), "xg0": gg.tolist(), "xr0": rr.tolist()})
    return records, traces


def _search(loop, family, box, worst_runs, words, cfg, h):
    from cosim.campaign.worst_case import search_worst_case

    K = cfg.samples
    stretch = family.dwell if family.kind == "dwell" else 1
    starts = [np.asarray(w["sigma"]) for w in worst_runs]
    starts += [np.resize(np.repeat(np.asarray(w), stretch), K) for w, _ in words]
    starts += [np.full(K, i + 1) for i in range(loop.n_modes)]
    found = search_worst_case(loop, K, box, starts, iterations=cfg.search_iterations, family=family,
                              seconds=cfg.search_seconds, clock=time.monotonic)
    out = found.to_dict()
    out["peak_time_s"] = grid_time(found.peak_sample * h)
    return out, found.seconds


def _swreg_version():
    from plant_fmu import __version__

    return __version__
