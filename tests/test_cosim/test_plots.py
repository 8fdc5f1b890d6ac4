"""cosim.plots: error.png readable at close switches and at 12 switches; markers on every panel; no gaps."""

import numpy as np
import pytest

from cosim.plots import MAX_LABELLED_SWITCHES, error_figure, plot_error, switching_instants
from cosim.results import Results


def _results(first_samples, K=100, zeros_every=7):
    sigma = np.ones(K, dtype=int)
    for k0 in first_samples:
        sigma[k0:] = 3 - sigma[k0 - 1]
    k = np.arange(K)
    e = np.c_[np.exp(-0.05 * k) * np.cos(k), np.exp(-0.08 * k)]
    e[::zeros_every, 0] = 0.0
    return Results(time=0.0 + k * 0.1, sigma=sigma, e=e, y=e, r=np.zeros_like(e), u=np.zeros((K, 1)))


def _overlap(a, b):
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


@pytest.mark.parametrize("first_samples", [
    (10, 11, 12, 13),  # switches one sample apart
    (10, 12, 14, 30, 31, 50, 52, 54, 70, 85, 90, 93),  # 12 switches, some close, some under the legend
])
def test_switch_labels_do_not_collide(first_samples):
    import matplotlib.pyplot as plt

    res = _results(first_samples)
    assert len(switching_instants(res)) == len(first_samples) <= MAX_LABELLED_SWITCHES
    fig = error_figure(res)
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        ax, axl, axs = fig.axes
        labels = [t for t in ax.texts if t.get_text().startswith("σ →")]
        assert len(labels) == len(first_samples)
        boxes = [t.get_window_extent(renderer) for t in labels]
        for i, a in enumerate(boxes):
            for b in boxes[i + 1:]:
                assert not _overlap(a, b)
        legend = ax.get_legend().get_window_extent(renderer)
        title = ax.title.get_window_extent(renderer)
        assert not any(_overlap(b, legend) or _overlap(b, title) for b in boxes)
        # the switch markers are on the sigma strip too
        marked = sorted(line.get_xdata()[0] for line in axs.lines[:-1] if line.get_linestyle() == "--")
        assert marked == pytest.approx([t for t, _ in switching_instants(res)])
    finally:
        plt.close(fig)


def test_zero_samples_leave_no_gaps_on_the_log_panel(tmp_path):
    import matplotlib.pyplot as plt

    res = _results((30, 70))
    fig = error_figure(res)
    try:
        axl = fig.axes[1]
        curves = [line for line in axl.lines if line.get_label().startswith("|e[")]
        assert len(curves) == 2
        for line in curves:
            y = np.asarray(line.get_ydata(), dtype=float)
            assert np.all(np.isfinite(y)) and np.all(y > 0)  # zeros were NaN before: a gap
        floor = np.abs(res.e[res.e != 0]).min() / 10
        assert np.asarray(curves[0].get_ydata())[0] == pytest.approx(floor)
        assert axl.get_legend().get_title().get_text() == f"zeros drawn at {floor:.0e}"
    finally:
        plt.close(fig)
    assert plot_error(res, tmp_path / "e.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_error_plot_has_a_sigma_strip_and_readable_labels():
    from matplotlib import pyplot as plt

    from cosim.plots import MAX_LABELLED_SWITCHES, error_figure

    def figure(sigma):
        K = len(sigma)
        res = Results(time=0.1 * np.arange(K), sigma=np.asarray(sigma), e=np.ones((K, 2)), y=np.zeros((K, 2)),
                      r=np.ones((K, 2)), u=np.zeros((K, 1)))
        return error_figure(res)

    fig = figure([1] * 30 + [2] * 40 + [1] * 30)
    try:
        ax, _, strip = fig.axes
        assert strip.get_ylabel() == "σ(t)"
        assert [t.get_text() for t in ax.texts] == ["σ → 2", "σ → 1"]
    finally:
        plt.close(fig)
    fig = figure(np.random.default_rng(0).integers(1, 3, size=400).tolist())
    try:
        ax = fig.axes[0]
        labels = [t.get_text() for t in ax.texts]
        assert len(labels) <= MAX_LABELLED_SWITCHES and labels[0].endswith("switches (see the σ strip)")
    finally:
        plt.close(fig)
