"""Plots of co-simulation results (matplotlib, no display needed)."""

import numpy as np

__all__ = ["MAX_LABELLED_SWITCHES", "envelope_figure", "error_figure", "plot_envelope", "plot_error",
           "switching_instants"]

# beyond this many switches the instants are not labelled one by one (the σ strip shows them)
MAX_LABELLED_SWITCHES = 12
# beyond this many switches no vertical line is drawn per instant
MAX_MARKED_SWITCHES = 60


def switching_instants(results):
    """Times ``t_k`` at which sigma changes (``sigma(k) != sigma(k-1)``), with the new modes."""
    idx = np.flatnonzero(np.diff(results.sigma) != 0) + 1
    return [(float(results.time[k]), int(results.sigma[k])) for k in idx]


def _label_rows(times, t0, t1, gap=0.075):
    """Row (0, 1, 2, ...) of each switch label so that labels on one row are ``gap`` of the axis width apart."""
    span = (t1 - t0) or 1.0
    last, rows = [], []
    for t in times:
        x = (t - t0) / span
        row = next((r for r, end in enumerate(last) if x - end >= gap), len(last))
        if row == len(last):
            last.append(x)
        last[row] = x
        rows.append(row)
    return rows


def _log_floor(e):
    """The value exact zeros are drawn at on the log panel: a decade below the smallest non-zero |e|."""
    mag = np.abs(e)
    positive = mag[mag > 0]
    return float(positive.min()) / 10 if positive.size else 1e-300


def error_figure(results, title="Regulated error e = r - y"):
    """The figure of :func:`plot_error` (three axes: error, |error| on a log scale, σ(t)); close it after use."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, (ax, axl, axs) = plt.subplots(3, 1, figsize=(8, 7.5), dpi=120, sharex=True,
                                       gridspec_kw={"height_ratios": [3, 2, 0.9]})
    try:
        switches = switching_instants(results)
        floor = _log_floor(results.e)
        for j in range(results.e.shape[1]):
            ax.plot(results.time, results.e[:, j], marker=".", markersize=3, linewidth=1.2,
                    label=f"e[{j + 1}]", drawstyle="steps-post")
            mag = np.abs(results.e[:, j])
            axl.semilogy(results.time, np.maximum(mag, floor), marker=".", markersize=3, linewidth=1.0,
                         label=f"|e[{j + 1}]|", drawstyle="steps-post")
        if len(switches) <= MAX_MARKED_SWITCHES:
            for axis in (ax, axl, axs):
                for t, _ in switches:
                    axis.axvline(t, color="0.4", linestyle="--", linewidth=0.9)
        for axis in (ax, axl, axs):
            axis.grid(True, alpha=0.3)
        rows = 0
        if len(switches) <= MAX_LABELLED_SWITCHES:
            # above the top axes (never over the curves or the legend), in rows where switches are close
            label_rows = _label_rows([t for t, _ in switches], results.time[0], results.time[-1])
            for (t, mode), row in zip(switches, label_rows):
                ax.annotate(f"σ → {mode}", xy=(t, 1.0), xycoords=("data", "axes fraction"),
                            xytext=(0, 3 + 11 * row), textcoords="offset points", fontsize=8, color="0.3",
                            ha="center", va="bottom", annotation_clip=False)
            rows = max(label_rows, default=-1) + 1
        else:
            ax.text(0.01, 0.98, f"{len(switches)} switches (see the σ strip)", transform=ax.transAxes,
                    fontsize=8, color="0.3", va="top")
        ax.axhline(0.0, color="0.7", linewidth=0.8)
        ax.set_ylabel("error e(t) = r(t) − y(t)")
        ax.set_title(title, pad=6 + 11 * rows)
        ax.legend(loc="upper right")
        axl.set_ylabel("|e(t)| (log scale)")
        zeros = f"zeros drawn at {floor:.0e}" if np.any(results.e == 0) else None
        axl.legend(loc="upper right", title=zeros, title_fontsize=7)
        axs.step(results.time, results.sigma, where="post", color="C3", linewidth=1.2)
        axs.set_ylabel("σ(t)")
        axs.yaxis.set_major_locator(MaxNLocator(integer=True))
        lo, hi = int(results.sigma.min()), int(results.sigma.max())
        axs.set_ylim(lo - 0.5, hi + 0.5)
        axs.set_xlabel("time t [s]")
        fig.tight_layout()
    except BaseException:
        plt.close(fig)
        raise
    return fig


def _draw(results, path, title):
    import matplotlib.pyplot as plt

    fig = error_figure(results, title)
    try:
        fig.savefig(path, format="png")
    finally:
        plt.close(fig)


def plot_error(results, path, title="Regulated error e = r - y", overwrite=False):
    """Plot the error (linear and log scale) and a σ(t) strip against time; save as PNG.

    Switching instants are marked with a line on all three panels and
    labelled with the new mode above the top panel (in rows where switches are
    close, so labels never overlap each other or the legend) while there are
    at most :data:`MAX_LABELLED_SWITCHES` of them (lines up to 60 switches);
    beyond that the σ strip alone shows them.  Exact zeros of the error are
    drawn a decade below the smallest non-zero magnitude on the log panel
    (and said so), so the curve has no gaps.  ``path`` must end in ``.png``; an existing file is kept unless
    ``overwrite``; the file is written atomically.
    """
    from plant_fmu.files import atomic_write

    return atomic_write(path, lambda tmp: _draw(results, tmp, title), force=overwrite, suffix=".png")


def envelope_figure(campaign, sampling_time):
    """The figure of :func:`plot_envelope` (bands, worst run, the worst-case search's peak; σ strip); close it."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    env = campaign.envelope
    t = np.asarray(env["time_s"])
    bands = {q: np.asarray(v) for q, v in env["bands"].items()}
    fig, (ax, axs) = plt.subplots(2, 1, figsize=(8, 6), dpi=120, sharex=True, gridspec_kw={"height_ratios": [5, 1]})
    try:
        _draw_envelope(campaign, sampling_time, ax, axs, t, bands)
    except BaseException:
        plt.close(fig)
        raise
    fig.tight_layout()
    return fig


def _draw_envelope(campaign, sampling_time, ax, axs, t, bands):
    env = campaign.envelope
    floor = 1e-18
    pairs = [("50", "90", "0.55"), ("90", "99", "0.7"), ("99", "99.9", "0.82"), ("99.9", "100", "0.92")]
    for lo, hi, shade in reversed(pairs):
        ax.fill_between(t, np.maximum(bands[lo], floor), np.maximum(bands[hi], floor), step="post",
                        color=shade, label=f"p{lo}–{'max' if hi == '100' else 'p' + hi}", linewidth=0)
    ax.step(t, np.maximum(bands["50"], floor), where="post", color="0.3", linewidth=1.0, label="median")
    worst = campaign.worst_runs[0] if campaign.worst_runs else None
    if worst is not None:
        tr = np.abs(campaign.worst_error_traces[0]).max(axis=1)
        tk = np.arange(tr.shape[0]) * sampling_time
        ax.step(tk, np.where(tr > 0, tr, np.nan), where="post", color="tab:red", linewidth=1.4,
                label=f"worst run {worst['run']} (peak {worst['peak_abs_error']:.3g})")
        sg = np.asarray(worst["sigma"])
        axs.step(tk, sg, where="post", color="tab:red", linewidth=1.2)
        axs.set_yticks(sorted(set(sg.tolist())))
    wc = campaign.worst_case
    if wc:
        ax.plot([wc["peak_sample"] * sampling_time], [wc["peak_abs_error"]], marker="v", color="black",
                linestyle="none", markersize=7, label=f"worst-case search peak {wc['peak_abs_error']:.3g}")
        ax.axhline(wc["peak_abs_error"], color="black", linewidth=0.8, linestyle=":")
    ax.set_yscale("log")
    ax.set_ylabel("max_j |e_j(t)|")
    c = campaign.config
    ax.set_title(f"{c['spec']}: {c['runs']} runs, signal {c['signal']['text']}, seed {c['seed']}"
                 + (f" (window {env['window']} samples)" if env["window"] > 1 else ""))
    for a in (ax, axs):
        a.grid(True, which="major", alpha=0.3)
        a.grid(False, which="minor")
    ax.legend(loc="upper right", fontsize=8)
    axs.set_ylabel("σ (worst)")
    axs.set_xlabel("time t [s]")


def plot_envelope(campaign, path, sampling_time):
    """Percentile bands of ``max_j |e_j|`` over time, the worst run drawn over them, the worst-case search's peak,
    and the worst run's σ strip; save as PNG.

    ``campaign`` is a :class:`cosim.campaign.CampaignResult`.
    """
    import matplotlib.pyplot as plt

    fig = envelope_figure(campaign, sampling_time)
    try:
        path = str(path)
        fig.savefig(path)
    finally:
        plt.close(fig)
    return path
