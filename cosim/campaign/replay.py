"""FMU replay of a campaign's worst runs: the exported plant and regulator FMUs against the batched numbers."""

import tempfile

import numpy as np

from cosim.reference.batch import simulate_batch

__all__ = ["replay_worst", "REPLAY_TOL"]

REPLAY_TOL = 1e-9


def replay_worst(spec, design, loop, worst_runs, traces, worst_case):
    """Co-simulate the worst runs (and the searched worst case) with the exported FMUs.

    Returns
    -------
    dict
        ``runs``, ``max_deviation`` (largest ``|e|`` difference, or of the peak, from the batched engine),
        ``tolerance``, ``within_tolerance`` and one entry per case.
    """
    from cosim.master import cosimulate
    from cosim.workflows import export_fmus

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
            peak = float(np.max(np.abs(res.e)))
            details.append({"case": name, "max_abs_error_deviation": float(np.max(np.abs(res.e - trace))),
                            "peak_deviation": abs(peak - case["peak_abs_error"]), "cosim_peak_abs_error": peak})
    worst_dev = max(max(d["max_abs_error_deviation"], d["peak_deviation"]) for d in details)
    return {"runs": len(cases), "max_deviation": worst_dev, "tolerance": REPLAY_TOL,
            "within_tolerance": bool(worst_dev <= REPLAY_TOL), "cases": details}
