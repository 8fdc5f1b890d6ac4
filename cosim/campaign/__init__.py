"""Robustness campaigns: many switching scenarios through the batched engine, in-process or on Dask.

A campaign draws ``runs`` scenarios (a switching signal of ``samples``
samples from a :class:`~cosim.campaign.scenarios.SignalFamily` and initial states
from an :class:`~cosim.campaign.scenarios.InitialStateBox`), simulates them with
:func:`cosim.reference.batch.run_batch`, and reports per-run metrics, a summary, the
worst runs (with their σ and initial states), an envelope of ``|e|`` over
time, a worst-case search within the signal family and a replay of the worst
runs through the exported FMUs.

Modules:

- :mod:`~cosim.campaign.config`: :class:`CampaignConfig`, every option validated once;
- :mod:`~cosim.campaign.run`: :func:`run_campaign`, which checks the system, memory and output first;
- :mod:`~cosim.campaign.execute`: blocks, chunks, seeds, the in-process or Dask executor;
- :mod:`~cosim.campaign.scenarios`: signal families and the initial-state box;
- :mod:`~cosim.campaign.summary`: statistics, envelope percentiles, :class:`CampaignResult`;
- :mod:`~cosim.campaign.worst_case`: the worst-case search;
- :mod:`~cosim.campaign.replay`: the FMU replay of the worst runs;
- :mod:`~cosim.campaign.output`: ``campaign.json``, ``runs.parquet``, ``envelope.png`` through :mod:`plant_fmu.files`;
- :mod:`~cosim.campaign.command`: the ``swreg campaign`` options.

Determinism.  Runs are grouped in fixed blocks of ``block_runs`` by index;
block ``b`` draws everything from ``SeedSequence(seed, spawn_key=(b,))`` (the
``b``-th child of ``SeedSequence(seed)``) and is simulated as one batch, whose
runs do not depend on the batch's size.  Chunks (the unit of work of a task)
are whole blocks, results are placed by run index, envelope counts are
integers and the worst runs are chosen by ``(peak, run index)``: the result is
bit-identical for any chunk size and any number of workers, and the runs of a
campaign are the first runs of a longer one with the same seed.  (A worst-case
search stopped by its time budget depends on the machine's speed; it says so.)

Without ``workers`` or ``scheduler`` everything runs in this process and
Dask is not imported.  BLAS is pinned to one thread
(:func:`regulator_fmu.runtime.blas_threads`) for the simulation, in-process
and in every worker.  Worker processes import the main script again: start a
campaign with ``workers`` under ``if __name__ == "__main__":``.

The names below are loaded on first use, so that the command line starts without numpy.
"""

from plant_fmu.lazy import lazy_exports

_EXPORTS = {"run_campaign": "run", "CampaignConfig": "config", "CampaignResult": "summary",
            "write_campaign": "output", "metric_columns": "summary", "DEFAULT_BLOCK_RUNS": "config",
            "CAMPAIGN_FILES": "output", "PERCENTILES": "summary", "check_design_for_spec": "run"}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
