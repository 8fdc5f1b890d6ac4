"""Campaigns: the batched engine against the per-run numpy simulation, determinism across chunks and
Dask workers, the worst-case search, the FMU replay, the output folder and the command line."""

import json
import subprocess
import sys

import numpy as np
import pytest

from helpers.systems import random_solvable_spec
from cosim import simulate_closed_loop
from cosim.reference.batch import ClosedLoop, run_batch, simulate_batch
from cosim.campaign.scenarios import InitialStateBox, SignalFamily, parse_signal, witness_words
from plant_fmu.errors import SimulationError
from regulator_fmu.design import design_from_dict

TOL = 1e-12


def _random_design(spec, nr, seed):
    """Any regulator of the right sizes (the engine does not care whether it regulates)."""
    rng = np.random.default_rng(seed)
    modes = {}
    for i in range(1, spec.n_modes + 1):
        modes[str(i)] = {"N": (0.3 * rng.standard_normal((nr, nr))).tolist(),
                         "M": (0.3 * rng.standard_normal((nr, spec.p))).tolist(),
                         "L": (0.3 * rng.standard_normal((spec.m, nr))).tolist(),
                         "K": (0.1 * rng.standard_normal((spec.m, spec.p))).tolist()}
    return design_from_dict({"sampling_time_s": spec.sampling_time, "modes": modes})


def _reference_x_norms(spec, design, sigma, x0, xg0, xr0):
    """||x(k)|| for k = 0..K-1 by the plain recurrence (written out here, independent of both engines)."""
    x, xg, xr = x0.copy(), xg0.copy(), xr0.copy()
    out = []
    for s in sigma:
        i = int(s) - 1
        mo = spec.modes[i]
        out.append(np.linalg.norm(x))
        e = mo.Eg @ xg - mo.C @ x
        u = design.L[i] @ xr + design.K[i] @ e
        x, xg, xr = mo.A @ x + mo.B @ u + mo.D @ xg, mo.Ag @ xg, design.N[i] @ xr + design.M[i] @ e
    return np.array(out)


@pytest.mark.parametrize("case", ["example", "three_modes"])
def test_batch_matches_numpy_sim_run_by_run(case, example_spec, example_design):
    if case == "example":
        spec, design = example_spec, example_design
    else:
        spec = random_solvable_spec(4, 2, 2, 3, seed=3)
        design = _random_design(spec, 5, seed=4)
    loop = ClosedLoop.from_design(spec, design)
    rng = np.random.default_rng(11)
    R, K = 9, 70
    z0 = rng.uniform(-1, 1, (R, loop.d))
    sigma = rng.integers(1, spec.n_modes + 1, (R, K))
    sigma[0] = 1  # one run entirely in one mode (the whole batch takes one product for it at some samples)
    tol = 1e-2
    trace, m = simulate_batch(loop, z0, sigma)
    m_tol = run_batch(loop, z0, sigma, tol=tol)
    for r in range(R):
        x0, xg0, xr0 = loop.split(z0[r])
        ref = simulate_closed_loop(spec, design, sigma[r], x0, xg0, xr0)
        scale = max(1.0, float(np.abs(ref.e).max()))
        np.testing.assert_allclose(trace[r], ref.e, rtol=0, atol=TOL * scale)
        ae = np.abs(ref.e)
        np.testing.assert_allclose(m.peak_abs_error[r], ae.max(axis=0), rtol=0, atol=TOL * scale)
        np.testing.assert_allclose(m.final_abs_error[r], ae[-1], rtol=0, atol=TOL * scale)
        mk = ae.max(axis=1)
        assert m.peak_sample[r] == int(np.argmax(mk))
        above = np.flatnonzero(mk >= tol)
        expect = 0 if above.size == 0 else (-1 if above[-1] == K - 1 else above[-1] + 1)
        assert m_tol.settling_sample[r] == expect
        xn = _reference_x_norms(spec, design, sigma[r], x0, xg0, xr0)
        np.testing.assert_allclose(m.x_norm_peak[r], xn.max(), rtol=TOL)
        np.testing.assert_allclose(m.x_norm_initial[r], xn[0], rtol=TOL)


def test_batch_rejects_bad_sigma(example_spec, example_design):
    loop = ClosedLoop.from_design(example_spec, example_design)
    with pytest.raises(SimulationError, match="outside 1..2"):
        run_batch(loop, np.zeros((2, loop.d)), np.array([[1, 3], [1, 1]]))


def test_signal_families():
    rng = np.random.default_rng(0)
    B, K, N = 400, 200, 3

    def draw(family):
        src = family.source(np.random.default_rng(5), B, N)
        return np.stack([src(k) for k in range(K)], axis=1)

    iid = draw(parse_signal("iid"))
    assert iid.min() == 1 and iid.max() == N
    D = 7
    dw = draw(parse_signal("dwell:7"))
    for row in dw:
        runs = np.diff(np.flatnonzero(np.diff(np.r_[0, row, 0]) != 0))
        assert np.all(runs[:-1] >= D)  # every completed segment is held at least D samples
    mk = draw(parse_signal("markov:0.1"))
    rate = np.mean(mk[:, 1:] != mk[:, :-1])
    assert abs(rate - 0.1) < 0.01
    wit = draw(SignalFamily("witness", words=((1, 2, 2), (3,))))
    for row in wit:
        assert np.all(row == 3) or (np.all(np.roll(row, -3)[:-3] == row[:-3]) and sorted(set(row)) == [1, 2])
    assert rng is not None
    for bad, msg in (("foo", "unknown signal"), ("dwell:0", "dwell"), ("dwell:2.5", "dwell"),
                     ("markov:1.5", "markov"), ("markov:x", "markov"), ("iid:3", "takes no value")):
        with pytest.raises(SimulationError, match=msg):
            parse_signal(bad)


def test_witness_words_start_with_verification_witness(example_spec, example_design):
    from regulator_fmu.verification import closed_loop_matrices, verify

    As = [c[0] for c in closed_loop_matrices(example_spec, example_design)]
    words = witness_words(As, count=5)
    v = verify(example_spec, example_design)
    assert words[0][0] == tuple(v.witness)
    assert abs(words[0][1] - v.jsr_lower) < 1e-12
    assert len({w for w, _ in words}) == len(words) > 1


def _same(a, b):
    assert a.summary == b.summary
    assert a.worst_runs == b.worst_runs
    assert a.worst_case == b.worst_case
    assert a.columns.keys() == b.columns.keys()
    for k in a.columns:
        assert np.array_equal(a.columns[k], b.columns[k]), k
    for q in a.envelope["bands"]:
        assert np.array_equal(a.envelope["bands"][q], b.envelope["bands"][q])


def test_bit_identical_for_any_chunking_and_workers(example_spec, example_design):
    from cosim.campaign import run_campaign

    kw = dict(runs=300, samples=40, signal="markov:0.3", seed=7, block_runs=64, replay=False, search_iterations=2)
    base = run_campaign(example_spec, example_design, chunk_runs=64, **kw)
    _same(base, run_campaign(example_spec, example_design, chunk_runs=1000, **kw))
    pytest.importorskip("dask.distributed")
    _same(base, run_campaign(example_spec, example_design, chunk_runs=128, workers=2, processes=False, **kw))
    _same(base, run_campaign(example_spec, example_design, chunk_runs=64, workers=1, processes=True, **kw))
    # the worst runs' modes are the same whether kept during the run or regenerated from the block's seed
    import cosim.campaign.execute as execute

    saved, execute.RECORD_SIGMA_BYTES = execute.RECORD_SIGMA_BYTES, 0
    try:
        _same(base, run_campaign(example_spec, example_design, **kw))
    finally:
        execute.RECORD_SIGMA_BYTES = saved
    # the runs are those of a longer campaign with the same seed (a run depends only on the seed and its index)
    longer = run_campaign(example_spec, example_design, **{**kw, "runs": 400})
    for k in base.columns:
        assert np.array_equal(base.columns[k], longer.columns[k][:300]), k


def test_worst_runs_are_what_they_say(example_spec, example_design):
    from cosim.campaign import run_campaign

    res = run_campaign(example_spec, example_design, runs=700, samples=50, signal="dwell:3", seed=3, block_runs=256,
                       worst=4,
                       replay=False, search_iterations=0)
    peaks = res.columns["peak_abs_error"]
    order = np.lexsort((np.arange(peaks.size), -peaks))[:4]
    assert [w["run"] for w in res.worst_runs] == order.tolist()
    assert res.summary["peak_abs_error_max"] == peaks.max()
    for w in res.worst_runs:
        ref = simulate_closed_loop(example_spec, example_design, w["sigma"], w["x0"], w["xg0"], w["xr0"])
        assert abs(np.abs(ref.e).max() - w["peak_abs_error"]) <= TOL * max(1.0, w["peak_abs_error"])
        runs = np.diff(np.flatnonzero(np.diff(np.r_[0, w["sigma"], 0]) != 0))
        assert np.all(runs[:-1] >= 3)
        # inside the box nominal +- 1
        assert np.all(np.abs(np.asarray(w["x0"])) <= 1.0)


def test_worst_case_search(example_spec, example_design):
    from cosim.campaign.worst_case import evaluate_signals, search_worst_case

    loop = ClosedLoop.from_design(example_spec, example_design)
    center = loop.stack(*example_spec.initial_state(nr=example_design.nr))
    box = InitialStateBox(center=center, scale=np.r_[np.full(loop.n, 0.5), np.zeros(loop.ng), np.full(loop.nr, 0.5)])
    K = 40
    rng = np.random.default_rng(2)
    starts = rng.integers(1, 3, (3, K))
    wc = search_worst_case(loop, K, box, starts, iterations=5)
    bound, _, _ = evaluate_signals(loop, box, starts)
    assert wc.peak_abs_error >= bound.max() * (1 - 1e-12)
    # the reported scenario gives the reported peak in the per-run reference simulation
    ref = simulate_closed_loop(example_spec, example_design, wc.sigma, wc.x0, wc.xg0, wc.xr0)
    assert abs(np.abs(ref.e).max() - wc.peak_abs_error) <= TOL * max(1.0, wc.peak_abs_error)
    assert np.all(np.abs(wc.x0) <= 0.5 + 1e-15) and np.array_equal(wc.xg0, center[loop.n:loop.n + loop.ng])
    # the box bound is exact: no sampled initial state beats it, and it is attained
    sig = wc.sigma[None, :]
    val, _, _ = evaluate_signals(loop, box, sig)
    z = box.draw(rng, 300)
    _, m = simulate_batch(loop, z, np.repeat(sig, 300, axis=0))
    assert m.peak_abs_error.max() <= val[0] * (1 + 1e-12)
    assert abs(val[0] - wc.peak_abs_error) <= TOL * val[0]


@pytest.fixture(scope="module")
def design_file(tmp_path_factory, example_design):
    path = tmp_path_factory.mktemp("campaign") / "design.json"
    example_design.save(path)
    return path


def test_cli_campaign_outputs_and_simulate_replay(tmp_path, design_file, capsys):
    from cosim.cli import main
    from cosim.results import read_csv

    out = tmp_path / "camp"
    code = main(["campaign", str(design_file), "--runs", "3000", "--samples", "60", "--signal", "iid", "--seed", "5",
                 "--x0-scale", "0.5", "--out", str(out)])
    text = capsys.readouterr()
    assert code == 0, text.err
    doc = json.loads((out / "campaign.json").read_text())
    assert doc["runs"] == 3000 and doc["samples"] == 60 and doc["seed"] == 5
    assert doc["summary"]["peak_abs_error_max"] == doc["worst_runs"][0]["peak_abs_error"]
    assert doc["summary"]["final_abs_error_max"] > 0
    assert len(doc["worst_runs"]) == 3 and doc["replay"]["max_deviation"] <= 1e-9
    assert doc["worst_case_search"]["peak_abs_error"] >= doc["summary"]["peak_abs_error_max"]
    for key in ("spec_sha256", "design_sha256", "swreg_version"):
        assert doc["config"][key]
    pq = pytest.importorskip("pyarrow.parquet")
    table = pq.read_table(out / "runs.parquet")
    assert table.num_rows == 3000
    assert max(table.column("peak_abs_error").to_pylist()) == doc["summary"]["peak_abs_error_max"]
    assert (out / "envelope.png").stat().st_size > 10_000

    # the worst run's sigma and initial states, fed to swreg simulate, give its peak
    w = doc["worst_runs"][0]
    assert {"run", "peak_abs_error", "sigma", "x0", "xg0", "xr0"} <= set(w)
    fmus = tmp_path / "fmus"
    assert main(["export", str(design_file), "--out", str(fmus)]) == 0
    csv = tmp_path / "worst.csv"

    def vec(v):
        return ",".join(repr(float(a)) for a in v)

    code = main(["simulate", str(fmus / "plant.fmu"), str(fmus / "regulator.fmu"), "--sigma",
                 ",".join(map(str, w["sigma"])), f"--x0={vec(w['x0'])}", f"--xg0={vec(w['xg0'])}",
                 f"--xr0={vec(w['xr0'])}", "-o", str(csv)])
    assert code == 0, capsys.readouterr().err
    peak = float(np.abs(read_csv(csv).e).max())
    assert abs(peak - w["peak_abs_error"]) <= 1e-9 * max(1.0, peak)

    # refuses to overwrite; --force replaces the campaign files and keeps the user's
    (out / "mine.txt").write_text("keep")
    capsys.readouterr()
    assert main(["campaign", str(design_file), "--runs", "10", "--samples", "5", "--out", str(out)]) == 2
    assert "not overwriting" in capsys.readouterr().err
    assert json.loads((out / "campaign.json").read_text())["runs"] == 3000
    assert main(["campaign", str(design_file), "--runs", "10", "--samples", "5", "--out", str(out), "--force",
                 "--no-replay", "--search", "0"]) == 0
    assert json.loads((out / "campaign.json").read_text())["runs"] == 10
    assert (out / "mine.txt").read_text() == "keep"


def test_cli_bad_input_is_one_line_before_any_work(tmp_path, design_file, example_path, capsys, monkeypatch):
    import cosim.campaign.execute as execute
    from cosim.cli import main

    other = json.loads(example_path.read_text())
    other["name"] = "other"
    other["modes"]["1"]["A"][0][0] += 0.5
    other_path = tmp_path / "other.json"
    other_path.write_text(json.dumps(other))
    monkeypatch.setattr(execute, "SCHEDULER_TIMEOUT_S", 1.0)
    out = tmp_path / "never"
    cases = [
        (["--runs", "0", "--samples", "10"], "runs must be a positive"),
        (["--runs", "10", "--samples", "-1"], "samples must be a positive"),
        (["--runs", "10", "--samples", "10", "--signal", "sometimes"], "unknown signal"),
        (["--runs", "10", "--samples", "10", "--signal", "dwell:0"], "dwell"),
        (["--runs", "10", "--samples", "10", "--signal", "markov:2"], "markov"),
        (["--runs", str(10 ** 13), "--samples", "10"], "per-run metrics"),
    ]
    for extra, msg in cases:
        assert main(["campaign", str(design_file), *extra, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1, err
    assert main(["campaign", str(other_path), str(design_file), "--runs", "10", "--samples", "10",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "differs from spec 'other'" in err and err.count("\n") == 1
    pytest.importorskip("dask.distributed")
    assert main(["campaign", str(design_file), "--runs", "10", "--samples", "10", "--scheduler",
                 "tcp://127.0.0.1:9", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "tcp://127.0.0.1:9" in err and "within 1 s" in err and err.count("\n") == 1
    assert not out.exists()


def test_interruption_leaves_no_output(tmp_path, example_spec, example_design, monkeypatch):
    import cosim.campaign.output as output
    from cosim.campaign import run_campaign

    out = tmp_path / "camp"

    def stop(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(example_spec, example_design, runs=500, samples=20, block_runs=100, chunk_runs=100, out=out,
                              progress=stop, replay=False)
    assert not out.exists()

    def broken(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(output, "_write_parquet", broken)
    with pytest.raises(KeyboardInterrupt):
        run_campaign(example_spec, example_design, runs=50, samples=20, out=out, replay=False, search_iterations=0)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # no staging folder left behind


def test_interruption_stops_dask_workers(example_spec, example_design):
    pytest.importorskip("dask.distributed")
    import threading

    from cosim.campaign import run_campaign

    def stop(done, total):
        raise KeyboardInterrupt

    before = threading.active_count()
    with pytest.raises(KeyboardInterrupt):
        run_campaign(example_spec, example_design, runs=400, samples=20, block_runs=50, chunk_runs=50, workers=2,
                     processes=False, progress=stop, replay=False)
    # the cluster's worker threads are gone once it is closed
    for _ in range(50):
        if threading.active_count() <= before + 1:
            break
        import time

        time.sleep(0.1)
    assert threading.active_count() <= before + 1


def test_in_process_campaign_does_not_import_dask(design_file):
    code = ("import sys; from cosim.campaign import run_campaign; from regulator_fmu import load_design; "
            "from plant_fmu import default_spec; "
            f"run_campaign(default_spec(), load_design({str(design_file)!r}), runs=100, samples=10, replay=False); "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


def test_block_streams_are_children_of_one_seed_sequence(example_spec, example_design):
    from cosim.campaign.execute import Job

    loop = ClosedLoop.from_design(example_spec, example_design)
    box = InitialStateBox(center=np.zeros(loop.d), scale=np.ones(loop.d))
    job = Job(loop=loop, signal=parse_signal("iid"), init=box, seed=42, runs=10_000, samples=5, tol=0.0,
                        block_runs=1000, keep_worst=1, envelope_window=1)
    children = np.random.SeedSequence(42).spawn(10)
    for b in (0, 3, 9):
        assert job.block_rng(b).random() == np.random.default_rng(children[b]).random()


@pytest.mark.parametrize("signal", ["iid", "markov:0.3"])
def test_batch_runs_do_not_depend_on_the_batch_size(signal, example_spec, example_design):
    """A run's numbers are bit-identical in any batch that holds the same runs before it (the last block of a
    campaign is shorter; OpenBLAS computes the last row of an odd-sized product by another kernel)."""
    loop = ClosedLoop.from_design(example_spec, example_design)
    rng = np.random.default_rng(5)
    B, K = 64, 30
    z0 = rng.uniform(-1, 1, (B, loop.d))
    src = parse_signal(signal).source(rng, B, loop.n_modes)
    sigma = np.stack([src(k) for k in range(K)], axis=1)
    full, m_full = simulate_batch(loop, z0, sigma)
    for size in (1, 7, 33, 43, 44, 63):
        part, m = simulate_batch(loop, z0[:size], sigma[:size])
        assert np.array_equal(part, full[:size]), size
        for name in ("peak_abs_error", "final_abs_error", "x_norm_peak", "peak_sample"):
            assert np.array_equal(getattr(m, name), getattr(m_full, name)[:size]), (size, name)


# --- issue 16: bounded, fail-fast campaigns ---------------------------------------------------------------------

def _never_compute(monkeypatch):
    import cosim.campaign.execute as execute

    def computed(*args, **kwargs):
        raise AssertionError("the campaign computed before refusing")

    monkeypatch.setattr(execute, "run_chunk", computed)


def test_unwritable_out_fails_before_any_computation(tmp_path, design_file, capsys, monkeypatch):
    from cosim.cli import main

    _never_compute(monkeypatch)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    assert main(["campaign", str(design_file), "--runs", "10", "--samples", "10", "-o", str(blocker / "camp")]) == 2
    err = capsys.readouterr().err
    assert "not a folder" in err and err.count("\n") == 1, err


def test_options_refused_in_one_line(tmp_path, design_file, capsys, monkeypatch):
    from cosim.campaign.config import CampaignConfig, usable_cpus
    from cosim.cli import main

    _never_compute(monkeypatch)
    for bad, msg in (({"workers": 2.7}, "workers must be a positive whole number"),
                     ({"workers": True}, "workers must be"),
                     ({"workers": usable_cpus() + 1}, f"more than the {usable_cpus()} CPU"),
                     ({"search_iterations": -1}, "search_iterations must be a whole number >= 0"),
                     ({"search_seconds": float("nan")}, "search_seconds must be a finite number > 0"),
                     ({"out": ""}, "out must name a folder"),
                     ({"scheduler": "not an address"}, "is not a Dask scheduler address"),
                     ({"workers": 1, "scheduler": "tcp://127.0.0.1:1"}, "at most one of")):
        with pytest.raises(SimulationError, match=msg):
            CampaignConfig(runs=10, samples=10, **bad)
    with pytest.raises(SimulationError, match="unknown campaign option"):
        CampaignConfig.from_options({"runs": 1, "samples": 1, "sample": 3})
    out = tmp_path / "never"
    for extra, msg in ((["--search", "-1"], "search_iterations must be"),
                       (["--workers", str(usable_cpus() + 1)], "CPU(s) this process may use"),
                       (["--scheduler", "not an address"], "not a Dask scheduler address")):
        assert main(["campaign", str(design_file), "--runs", "10", "--samples", "10", *extra, "-o", str(out)]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1, err
    assert not out.exists()


def test_samples_are_sized_against_memory(example_spec, example_design, monkeypatch):
    from cosim.campaign import run_campaign

    _never_compute(monkeypatch)
    with pytest.raises(SimulationError, match=r"1000000000 samples need about .* for the campaign's worst runs"):
        run_campaign(example_spec, example_design, runs=10, samples=10 ** 9)


def test_worst_case_search_stays_in_the_signal_family(example_spec, example_design):
    from cosim.campaign.worst_case import family_support, search_worst_case

    loop = ClosedLoop.from_design(example_spec, example_design)
    box = InitialStateBox(center=loop.stack(*example_spec.initial_state(nr=example_design.nr)),
                          scale=np.full(loop.d, 0.5))
    K = 60
    starts = [np.full(K, 1), np.full(K, 2), np.resize(np.repeat([1, 2], 5), K)]
    for text in ("dwell:5", "markov:1"):
        family = parse_signal(text)
        wc = search_worst_case(loop, K, box, starts + [np.resize([1, 2], K)], iterations=4, family=family)
        assert family_support(family, 2, K).admits(wc.sigma), text
        runs = np.diff(np.r_[0, np.flatnonzero(np.diff(wc.sigma)) + 1, K])
        if text == "dwell:5":
            assert np.all(runs[:-1] >= 5) and wc.scope.startswith("within dwell:5")
        else:
            assert np.all(runs == 1)
        ref = simulate_closed_loop(example_spec, example_design, wc.sigma, wc.x0, wc.xg0, wc.xr0)
        assert abs(np.abs(ref.e).max() - wc.peak_abs_error) <= TOL * max(1.0, wc.peak_abs_error)
    # a finite family is searched exhaustively: no signal of it beats the result
    family = SignalFamily("witness", words=((1, 2, 2), (1,)))
    wc = search_worst_case(loop, K, box, starts, family=family)
    assert wc.stopped_by == "exhaustive" and wc.scope == "exhaustive over the 4 signal(s) of witness"
    from cosim.campaign.worst_case import evaluate_signals

    every = family_support(family, 2, K).signals
    assert wc.peak_abs_error >= evaluate_signals(loop, box, every)[0].max() * (1 - 1e-12)


def test_worst_case_search_stops_at_its_time_budget(example_spec, example_design):
    from cosim.campaign.worst_case import search_worst_case

    loop = ClosedLoop.from_design(example_spec, example_design)
    box = InitialStateBox(center=np.zeros(loop.d), scale=np.ones(loop.d))
    ticks = iter(range(10 ** 9))

    def clock():  # one "second" per look at the clock: the budget runs out during the first moves
        return float(next(ticks))

    K = 80
    wc = search_worst_case(loop, K, box, [np.full(K, 1), np.full(K, 2)], iterations=50, seconds=5, clock=clock)
    assert wc.stopped_by == "time budget of 5 s" and wc.iterations < 50
    assert "stopped: time budget of 5 s" in wc.text()
    free = search_worst_case(loop, K, box, [np.full(K, 1), np.full(K, 2)], iterations=50)
    assert free.stopped_by in ("local optimum", "iterations") and free.peak_abs_error >= wc.peak_abs_error


def test_campaign_json_times_on_the_grid_and_folder_mode(tmp_path, example_spec, example_design):
    import os

    from cosim.campaign import run_campaign

    out = tmp_path / "camp"
    res = run_campaign(example_spec, example_design, runs=50, samples=30, seed=2, replay=False, search_iterations=2,
                       signal="dwell:3", out=out)
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask  # as export's folders, not 0700
    text = (out / "campaign.json").read_text()
    doc = json.loads(text)
    times = doc["envelope"]["time_s"]
    assert times[3] == 0.3 and "0000000000" not in json.dumps(times)
    assert all(t == float(f"{t:.15g}") for t in times)
    assert doc["worst_case_search"]["scope"].startswith("within dwell:3")
    assert doc["worst_case_search"]["stopped_by"] in ("local optimum", "iterations")
    assert "worst-case search within dwell:3" in res.text() and "stopped:" in res.text()
    w = doc["worst_runs"][0]
    assert w["peak_time_s"] == float(f"{w['peak_sample'] * 0.1:.15g}")


def test_envelope_figure_shows_the_search_peak_without_minor_grid(example_spec, example_design):
    import matplotlib.pyplot as plt

    from cosim.campaign import run_campaign
    from cosim.plots import envelope_figure

    res = run_campaign(example_spec, example_design, runs=40, samples=30, replay=False, search_iterations=2)
    fig = envelope_figure(res, example_spec.sampling_time)
    try:
        ax = fig.axes[0]
        labels = ax.get_legend_handles_labels()[1]
        assert any(lb.startswith("worst-case search peak") for lb in labels), labels
        for a in fig.axes:
            for axis in (a.xaxis, a.yaxis):
                assert not any(t.gridline.get_visible() for t in axis.get_minor_ticks())
    finally:
        plt.close(fig)


def test_scheduler_that_never_answers_fails_in_the_stated_time(design_file, capsys, monkeypatch):
    pytest.importorskip("dask.distributed")
    import socket
    import time

    import cosim.campaign.execute as execute
    from cosim.cli import main

    monkeypatch.setattr(execute, "SCHEDULER_TIMEOUT_S", 1.0)
    with socket.socket() as silent:  # the kernel accepts connections on a listening socket; nothing answers
        silent.bind(("127.0.0.1", 0))
        silent.listen(4)
        port = silent.getsockname()[1]
        t0 = time.monotonic()
        code = main(["campaign", str(design_file), "--runs", "10", "--samples", "10", "--scheduler",
                     f"tcp://127.0.0.1:{port}", "--no-replay"])
        took = time.monotonic() - t0
    err = capsys.readouterr().err
    assert code == 2 and "within 1 s" in err and err.count("\n") == 1, err
    assert took < 2.5, took
    # a peer that speaks first, but not as a scheduler (an SSH banner read as a frame length)
    import threading

    with socket.socket() as banner:
        banner.bind(("127.0.0.1", 0))
        banner.listen(4)
        held = []

        def serve():
            conn, _ = banner.accept()
            conn.sendall(b"SSH-2.0-OpenSSH_9.0\r\n")
            held.append(conn)

        threading.Thread(target=serve, daemon=True).start()
        t0 = time.monotonic()
        code = main(["campaign", str(design_file), "--runs", "10", "--samples", "10", "--scheduler",
                     f"tcp://127.0.0.1:{banner.getsockname()[1]}", "--no-replay"])
        took = time.monotonic() - t0
        for conn in held:
            conn.close()
    err = capsys.readouterr().err
    assert code == 2 and "within 1 s" in err and err.count("\n") == 1, err
    assert took < 2.5, took


def test_cluster_start_errors_are_one_line(example_spec, example_design, capsys, monkeypatch):
    pytest.importorskip("dask.distributed")
    import logging

    import dask.distributed

    def broken(*args, **kwargs):
        try:
            raise OSError("cannot bind")
        except OSError:
            logging.getLogger("distributed.scheduler").exception("a page of traceback")
        raise RuntimeError("Cluster failed to start: Scheduler failed to start.")

    monkeypatch.setattr(dask.distributed, "LocalCluster", broken)
    from cosim.campaign import run_campaign

    with pytest.raises(SimulationError, match="the local Dask cluster of 1 workers did not start"):
        run_campaign(example_spec, example_design, runs=10, samples=5, workers=1, processes=False, replay=False)
    assert "traceback" not in capsys.readouterr().err


def test_unguarded_script_with_workers_is_refused_in_one_line(tmp_path, design_file):
    pytest.importorskip("dask.distributed")
    script = tmp_path / "unguarded.py"
    script.write_text("from cosim.campaign import run_campaign\nfrom plant_fmu import default_spec\n"
                      "from regulator_fmu import load_design\n"
                      f"run_campaign(default_spec(), load_design({str(design_file)!r}), runs=10, samples=5, "
                      "workers=1, replay=False)\n")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    assert "SimulationError: a campaign with worker processes was started from the top level" in r.stderr
    assert 'if __name__ == "__main__":' in r.stderr and "bootstrapping" not in r.stderr


def test_scheduler_killed_mid_run_is_one_line(example_spec, example_design, capfd):
    pytest.importorskip("dask.distributed")
    import socket
    import time

    from cosim.campaign import run_campaign

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                              "--port", str(port), "--no-dashboard"], **quiet)
    work = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                             "--no-dashboard"], **quiet)
    try:
        from dask.distributed import Client

        with Client(address, timeout=60) as c:
            c.wait_for_workers(1, timeout=60)

        def kill(done, total):
            if sched.poll() is None:
                sched.kill()
                sched.wait()

        capfd.readouterr()
        t0 = time.monotonic()
        with pytest.raises(SimulationError, match="the Dask cluster failed") as info:
            run_campaign(example_spec, example_design, runs=20000, samples=50, block_runs=500, chunk_runs=500,
                         scheduler=address, progress=kill, replay=False, search_iterations=0)
        assert time.monotonic() - t0 < 30 and "\n" not in str(info.value)
        assert "Traceback" not in capfd.readouterr().err
    finally:
        for proc in (work, sched):
            proc.kill()
            proc.wait()


def test_many_modes_are_grouped_by_sort_with_the_same_numbers(monkeypatch):
    import cosim.reference.batch as batch

    spec = random_solvable_spec(4, 2, 2, 12, seed=8)
    design = _random_design(spec, 3, seed=9)
    loop = ClosedLoop.from_design(spec, design)
    rng = np.random.default_rng(3)
    z0 = rng.uniform(-1, 1, (37, loop.d))
    sigma = rng.integers(1, spec.n_modes + 1, (37, 25))
    sigma[:, 4] = 5  # every run in one mode at one sample
    assert spec.n_modes > batch.FEW_MODES
    by_sort, _ = simulate_batch(loop, z0, sigma)
    monkeypatch.setattr(batch, "FEW_MODES", spec.n_modes)
    by_mask, _ = simulate_batch(loop, z0, sigma)
    assert np.array_equal(by_sort, by_mask)
    for r in (0, 36):
        ref = simulate_closed_loop(spec, design, sigma[r], *loop.split(z0[r]))
        np.testing.assert_allclose(by_sort[r], ref.e, rtol=0, atol=TOL * max(1.0, float(np.abs(ref.e).max())))
