"""reproduce and export_fmus end to end: every file written, nothing half-written, the summary."""

import csv
import itertools
import json
import subprocess
import sys
import os
from pathlib import Path

import numpy as np
import pytest

from cosim import read_csv, simulate_closed_loop
from cosim.cli import parse_sigma_text
from cosim.workflows import OUTPUT_FILES, PHASES, export_fmus, reproduce
from helpers.cli import run_swreg as swreg
from plant_fmu import SwregError
from plant_fmu.errors import OutputError, SpecError
from plant_fmu.files import file_mode


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro") / "out"
    r = swreg("reproduce", "--out", out)
    assert r.returncode == 0, r.stderr
    return out, r.stdout


def test_reproduce_writes_everything(reproduced, example_spec, example_design):
    out, stdout = reproduced
    for name in OUTPUT_FILES:
        assert (out / name).is_file(), name
    assert "certificate: certified (" in stdout and "condition (i)" in stdout
    with (out / "results.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time", "sigma", "e[1]", "e[2]", "y[1]", "y[2]", "r[1]", "r[2]", "u[1]", "u[2]", "u[3]"]
    assert len(rows) == 101
    res = read_csv(out / "results.csv")
    np.testing.assert_allclose(res.time, 0.1 * np.arange(100), rtol=0, atol=1e-12)
    assert list(res.sigma[[0, 29, 30, 69, 70, 99]]) == [1, 1, 2, 2, 1, 1]
    # the CSV equals an independent numpy simulation of the design written next to it
    from regulator_fmu import load_design

    design = load_design(out / "design.json")
    ref = simulate_closed_loop(design.spec, design)
    assert res.max_abs_difference(ref) < 1e-12
    assert np.abs(res.e[-1]).max() < 1e-6 * np.abs(res.e[0]).max()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["verification"]["certified"] and summary["cosim_vs_numpy_max_deviation"] < 1e-12
    assert (out / "error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_reproduce_refuses_existing_folder(reproduced):
    out, _ = reproduced
    before = (out / "results.csv").read_text()
    r = swreg("reproduce", "--out", out)
    assert r.returncode == 2 and "not empty" in r.stderr
    assert (out / "results.csv").read_text() == before


def test_reproduce_force_keeps_other_files(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    res = reproduce(out, overwrite=True, xg0=[2.0, 0.0, 1.0, 0.0], progress=False)
    assert (out / "mine.txt").read_text() == "keep me"
    assert res.deviation < 1e-12
    np.testing.assert_array_equal(res.results.r[0], [2.0, 1.0])  # the initial state given here was used
    assert not [p for p in out.iterdir() if p.name.startswith(".swreg-")]  # no staging left behind


def test_reproduce_initial_state_options(tmp_path):
    r = swreg("reproduce", "--out", tmp_path / "o", "--xg0", "0,0.1,0,0", "--x0", "1,0,0,0,0,0")
    assert r.returncode == 0, r.stderr
    res = read_csv(tmp_path / "o" / "results.csv")
    assert res.r[0].tolist() == [0.0, 0.0] and res.r[1].tolist() == pytest.approx([0.1, 0.0])
    r = swreg("reproduce", "--out", tmp_path / "p", "--xg0", "1,2")
    assert r.returncode == 2 and "vector xg0 has 2 entries; expected 4" in r.stderr


def test_export_and_simulate(tmp_path, reproduced):
    out, _ = reproduced
    r = swreg("export", out / "design.json", "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    r = swreg("simulate", tmp_path / "plant.fmu", tmp_path / "regulator.fmu", "--sigma", "1x30,2x40,1x30",
              "-o", tmp_path / "sim.csv")
    assert r.returncode == 0, r.stderr
    assert read_csv(tmp_path / "sim.csv").max_abs_difference(read_csv(out / "results.csv")) == 0.0
    r = swreg("simulate", tmp_path / "plant.fmu", tmp_path / "regulator.fmu", "-o", tmp_path / "sim.csv")
    assert r.returncode == 2 and "exists already" in r.stderr
    r = swreg("simulate", tmp_path / "plant.fmu", tmp_path / "regulator.fmu", "--sigma", "1,2,5")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == "swreg: error: sigma at sample 2 is 5, outside the modes 1..2 of plant.fmu"
    r = swreg("export", out / "design.json", "--out", tmp_path)
    assert r.returncode == 2 and "exists already" in r.stderr


def test_sigma_text_forms():
    assert parse_sigma_text("1,2,2") == [1, 2, 2]
    assert parse_sigma_text("1x2,2x1") == [1, 1, 2]
    assert parse_sigma_text("schedule:0=1,2=2", samples=4) == [1, 1, 2, 2]
    with pytest.raises(SwregError, match="needs --samples"):
        parse_sigma_text("schedule:0=1")
    with pytest.raises(SwregError, match="cannot read"):
        parse_sigma_text("one,two")


def test_reproduce_reports_its_phases(tmp_path, monkeypatch):
    seen = []
    import cosim.master

    def fake_cosimulate(*args, **kwargs):
        raise KeyboardInterrupt  # stop after the phases before the co-simulation; nothing may be left

    monkeypatch.setattr(cosim.master, "cosimulate", fake_cosimulate)
    with pytest.raises(KeyboardInterrupt):
        reproduce(tmp_path / "o", progress=lambda phase, elapsed: seen.append((phase, elapsed)))
    assert [p for p, _ in seen] == list(PHASES[:PHASES.index("co-simulating") + 1])
    assert all(b >= a >= 0 for (_, a), (_, b) in itertools.pairwise(seen))
    assert not (tmp_path / "o").exists()  # the staging folder and the folder created for it are gone


def test_export_with_a_bad_sigma_leaves_nothing(tmp_path, example_spec, example_design):
    with pytest.raises(SpecError, match="sigma at sample 1 is 3, outside the modes 1..2"):
        export_fmus(example_design, example_spec, tmp_path / "out", sigma=[1, 3])
    assert not (tmp_path / "out").exists()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "regulator.fmu").write_text("mine")
    with pytest.raises(OutputError, match="regulator.fmu exists already"):
        export_fmus(example_design, example_spec, tmp_path / "out", sigma=[1, 2])
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["regulator.fmu"]


def test_exported_files_have_the_usual_mode(short_fmus):
    modes = {name: Path(p).stat().st_mode & 0o777 for name, p in short_fmus.items()}
    assert modes == {name: file_mode() for name in short_fmus}  # system.ssp was 0600
    assert os.umask(os.umask(0)) != 0o022 or file_mode() == 0o644


def test_summary_has_version_sampling_time_and_sigma(tmp_path, monkeypatch):
    """summary.json names swreg's version, Ts and σ (checked on a short run of the example)."""
    from plant_fmu import __version__

    res = reproduce(tmp_path / "o", sigma="1x5,2x5", progress=False)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["swreg_version"] == __version__
    assert summary["sampling_time_s"] == 0.1 and summary["samples"] == 10
    assert summary["sigma"] == {"per_sample": [1] * 5 + [2] * 5}
    assert res.deviation < 1e-12


# --- issue 16: output folders, SIGTERM, messages, the API ---------------------------------------------------------

def test_sigterm_during_reproduce_leaves_nothing(tmp_path):
    """SIGTERM is handled like Ctrl-C: no output folder, no staging folder, one line, exit 143."""
    import signal
    import time

    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "reproduce", "-o", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    # wait until the run has claimed its folder and staging began (the state that was left behind before)
    while not [p for p in tmp_path.iterdir() if p.name.startswith(".swreg-out-")] and proc.poll() is None \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be terminated"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143 and err.strip() == "swreg: terminated"
    assert list(tmp_path.iterdir()) == []


def test_disk_full_while_writing_names_the_target(tmp_path, monkeypatch):
    import errno

    from cosim.results import Results
    from plant_fmu.errors import OutputError

    def full(self, path):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(Results, "_write_csv", full)
    out = tmp_path / "out"
    with pytest.raises(OutputError) as info:
        reproduce(out, sigma="1x5,2x5", progress=False)
    assert str(info.value) == f"cannot write {out / 'results.csv'}: No space left on device"
    assert list(tmp_path.iterdir()) == []


def test_api_refusals_say_overwrite_true(tmp_path, example_spec, example_design):
    from cosim.workflows import export_fmus
    from plant_fmu.errors import OutputError

    (tmp_path / "plant.fmu").write_text("mine")
    with pytest.raises(OutputError, match=r"plant.fmu exists already; not overwriting it \(use overwrite=True\)$"):
        export_fmus(example_design, example_spec, tmp_path)
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "x").write_text("")
    with pytest.raises(OutputError, match=r"not empty; not overwriting it \(use overwrite=True to replace"):
        reproduce(tmp_path / "o", progress=False)


def test_every_error_is_importable_from_each_layer():
    import cosim
    import plant_fmu
    import regulator_fmu
    from plant_fmu import errors

    classes = [name for name in errors.__all__ if isinstance(getattr(errors, name), type)]
    assert len(classes) == 12 and all(getattr(plant_fmu, name) is getattr(errors, name) for name in classes)
    for name in ("DesignError", "NotSolvableError", "SolverError", "LMISizeError", "ConfigError",
                 "ParameterTypeError"):
        assert getattr(regulator_fmu, name) is getattr(errors, name)
    for name in ("SwregError", "FMUError", "SimulationError", "OutputError", "ConfigError", "ParameterTypeError"):
        assert getattr(cosim, name) is getattr(errors, name)


def test_workflows_take_at_most_ten_parameters_and_fmu_options():
    import inspect

    from cosim.workflows import FMUOptions, export_fmus

    assert len(inspect.signature(reproduce).parameters) <= 10
    assert len(inspect.signature(export_fmus).parameters) <= 10
    assert FMUOptions() == FMUOptions("native", 2)


def test_reproduce_claims_its_folder_before_any_work(tmp_path):
    """A second run on a folder in use fails at once: before the synthesis, not after it."""
    from plant_fmu.errors import OutputError

    phases = []
    out = tmp_path / "out"
    code = (f"import sys\nfrom plant_fmu.files import OutputFolder\nwith OutputFolder({str(out)!r}, ('x',)) as f:\n"
            "    print('claimed', flush=True)\n    sys.stdin.readline()\n    f['x'].write_text('x')\n")
    holder = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "claimed"
        with pytest.raises(OutputError, match="is in use by another swreg run"):
            reproduce(out, progress=lambda phase, t: phases.append(phase))
        assert phases == []
    finally:
        holder.communicate("go\n", timeout=60)
    assert sorted(p.name for p in out.iterdir()) == ["x"]
