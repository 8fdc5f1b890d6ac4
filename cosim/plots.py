"""Plots of co-simulation results (matplotlib, no display needed)."""

from pathlib import Path

import numpy as np

__all__ = ["plot_error", "switching_instants"]


def switching_instants(results):
    """Times ``t_k`` at which sigma changes (``sigma(k) != sigma(k-1)``), with the new modes."""
    idx = np.flatnonzero(np.diff(results.sigma) != 0) + 1
    return [(float(results.time[k]), int(results.sigma[k])) for k in idx]


def plot_error(results, path, title="Regulated error e = r - y"):
    """Plot every error component against time (linear and log scale), switching instants marked; save as PNG."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, (ax, axl) = plt.subplots(2, 1, figsize=(8, 6.5), dpi=120, sharex=True,
                                  gridspec_kw={"height_ratios": [3, 2]})
    try:
        switches = switching_instants(results)
        for j in range(results.e.shape[1]):
            ax.plot(results.time, results.e[:, j], marker=".", markersize=3, linewidth=1.2,
                    label=f"e[{j + 1}]", drawstyle="steps-post")
            mag = np.abs(results.e[:, j])
            axl.semilogy(results.time, np.where(mag > 0, mag, np.nan), marker=".", markersize=3, linewidth=1.0,
                         label=f"|e[{j + 1}]|", drawstyle="steps-post")
        for axis in (ax, axl):
            for t, _ in switches:
                axis.axvline(t, color="0.4", linestyle="--", linewidth=0.9)
            axis.grid(True, alpha=0.3)
        for t, mode in switches:
            ax.annotate(f"σ → {mode}", xy=(t, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12),
                        textcoords="offset points", fontsize=8, color="0.3")
        ax.axhline(0.0, color="0.7", linewidth=0.8)
        ax.set_ylabel("error e(t) = r(t) − y(t)")
        ax.set_title(title)
        ax.legend(loc="upper right")
        axl.set_xlabel("time t [s]")
        axl.set_ylabel("|e(t)| (log scale)")
        axl.legend(loc="upper right")
        fig.tight_layout()
        path = Path(path)
        fig.savefig(path)
    finally:
        plt.close(fig)
    return path
