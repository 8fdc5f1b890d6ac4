"""The error plot: a σ strip and labels that stay readable."""

import numpy as np

from cosim import Results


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
