"""What a campaign found: per-run metric columns, statistics, envelope percentiles and :class:`CampaignResult`."""

import math
from dataclasses import dataclass, field

import numpy as np

from cosim.reference.batch import envelope_bin_edges
from cosim.results import grid_time_text

__all__ = ["CampaignResult", "metric_columns", "bytes_per_run", "summarize", "envelope_percentiles", "grid_time",
           "PERCENTILES", "ENVELOPE_PERCENTILES"]

PERCENTILES = (50.0, 90.0, 99.0, 99.9)
ENVELOPE_PERCENTILES = (50.0, 90.0, 99.0, 99.9, 100.0)


def grid_time(t):
    """A time on the sampling grid as a float without floating-point noise (``0.3``, not ``0.30000000000000004``)."""
    return float(grid_time_text(t))


def metric_columns(p):
    """Names and dtypes of the per-run metric columns for ``p`` error components."""
    return ([("run", np.int64), ("peak_abs_error", np.float64)]
            + [(f"peak_abs_error[{j + 1}]", np.float64) for j in range(p)]
            + [("peak_sample", np.int32), ("final_abs_error", np.float64), ("settling_sample", np.int32),
               ("x_norm_initial", np.float64), ("x_norm_peak", np.float64)])


def bytes_per_run(p):
    """Bytes of the per-run metrics of one run."""
    return sum(np.dtype(t).itemsize for _, t in metric_columns(p))


def _stats(values, scale=None):
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)] if v.size else v
    if v.size == 0:
        return None
    pct = np.percentile(v, PERCENTILES)
    out = {"min": float(v.min()), "mean": float(v.mean())}
    out.update({f"p{q:g}": float(x) for q, x in zip(PERCENTILES, pct)})
    out["max"] = float(v.max())
    return out if scale is None else {k: grid_time(x * scale) for k, x in out.items()}


def summarize(columns, p, h, tol):
    """Statistics (min, mean, percentiles, max) of every metric; settling times in seconds on the grid."""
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
                     "time_s": _stats(settle[settled], scale=h) if np.any(settled) else None,
                     "note": "first sample after which max_j |e_j| stays below tol up to the last sample"},
        "x_norm_peak": _stats(columns["x_norm_peak"]),
        "x_growth": _stats(growth),
        "x_growth_note": "max_k ||x(k)|| / ||x(0)|| over k = 0..K-1 (runs with x(0) = 0 left out)",
    }


def envelope_percentiles(hist, runs):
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
    """What :func:`cosim.campaign.run_campaign` found.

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
        env = {k: v for k, v in self.envelope.items() if k != "bands"}
        env["time_s"] = [grid_time(t) for t in np.asarray(env["time_s"]).tolist()]
        env["bands"] = {q: b.tolist() for q, b in self.envelope["bands"].items()}
        return {"format": "swreg-campaign", "version": 1, "swreg_version": self.config.get("swreg_version"),
                "runs": self.runs, "samples": self.samples, "seed": self.config["seed"], "config": self.config,
                "summary": self.summary, "worst_runs": list(self.worst_runs), "worst_case_search": self.worst_case,
                "replay": self.replay, "envelope": env, "execution": self.execution}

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
            lines.append(f"  worst-case search {wc['scope']}: peak |e| {wc['peak_abs_error']:.6g} at sample "
                         f"{wc['peak_sample']} (from {wc['start_peak_abs_error']:.6g}; {wc['evaluations']} signals "
                         f"evaluated; stopped: {wc['stopped_by']})")
        if self.replay:
            lines.append(f"  FMU replay of {self.replay['runs']} runs: max deviation from the batched numbers "
                         f"{self.replay['max_deviation']:.2e}"
                         + ("" if self.replay["within_tolerance"] else f" (ABOVE {self.replay['tolerance']:g})"))
        ex = self.execution
        if ex.get("seconds"):
            lines.append(f"  {ex['samples_per_second']:.3g} closed-loop samples/s ({ex['mode']}, "
                         f"{ex['seconds']:.2f} s)")
        return "\n".join(lines)
