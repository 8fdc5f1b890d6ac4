"""swreg's system.ssp in OpenModelica's OMSimulator (v3.0.0.post111), driven as a new user would: no step given.

The build is found through ``SWREG_OMSIMULATOR`` (a folder with ``install/bin/OMSimulator`` and ``pypkg/``, as
``.ci/run`` exports it), else unpacked once per session from ``../shared/tools/omsimulator/*.tar.xz``; the tests
skip with a reason when neither is there or the build does not run on this machine.

Targets (issue 14, part 4): the CLI and the Python API reproduce ``results.csv`` to 1e-9 (OMSimulator writes 12
significant digits) with no error line and no spurious algebraic loop.
"""

import csv
import os
import subprocess
import sys
import tarfile
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cosim.master import cosimulate
from cosim.workflows import export_fmus

ROOT = Path(__file__).resolve().parents[2]
SHARED_BUILDS = ROOT.parent / "shared" / "tools" / "omsimulator"
TOL = 1e-9  # OMSimulator's CSV carries 12 significant digits
#: result columns compared with swreg's results.csv: swreg name -> OMSimulator component.variable
COLUMNS = {"sigma": "switching.sigma", **{f"e[{j}]": f"plant.e[{j}]" for j in (1, 2)},
           **{f"y[{j}]": f"plant.y[{j}]" for j in (1, 2)}, **{f"r[{j}]": f"plant.r[{j}]" for j in (1, 2)},
           **{f"u[{j}]": f"regulator.u[{j}]" for j in (1, 2, 3)}}


@pytest.fixture(scope="session")
def omsimulator(tmp_path_factory):
    """The folder of an OMSimulator build (``install/bin/OMSimulator``, ``pypkg/``), or a skip saying why."""
    given = os.environ.get("SWREG_OMSIMULATOR")
    if given:
        root = Path(given)
    else:
        archives = sorted(SHARED_BUILDS.glob("*.tar.xz"))
        if not archives:
            pytest.skip(f"needs an OMSimulator build: set SWREG_OMSIMULATOR or provide {SHARED_BUILDS}/*.tar.xz")
        root = tmp_path_factory.mktemp("omsimulator")
        with tarfile.open(archives[-1]) as tar:
            tar.extractall(root, filter="data")  # 0.6-2 s on this machine
    exe = root / "install" / "bin" / "OMSimulator"
    if not exe.is_file() or not (root / "pypkg" / "OMSimulator").is_dir():
        pytest.skip(f"{root} holds no OMSimulator build (install/bin/OMSimulator and pypkg/OMSimulator)")
    r = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=60)
    if r.returncode != 0:
        pytest.skip(f"the OMSimulator build in {root} does not run here: {(r.stderr or r.stdout).strip()[:200]}")
    return root


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def case(request, tmp_path_factory, example_spec, example_design):
    """system.ssp of the example and swreg's results.csv for it (as ``swreg reproduce`` writes them)."""
    from plant_fmu import FMUError
    from plant_fmu.fmi.native import find_compiler

    try:
        find_compiler()
    except FMUError:
        pytest.skip("the native backend needs a C compiler")
    out = tmp_path_factory.mktemp(f"omsimulator_fmi{request.param}")
    fmus = export_fmus(example_design, example_spec, out, fmi_version=request.param)
    results = cosimulate(fmus["plant.fmu"], fmus["regulator.fmu"], example_spec.experiment.sigma)
    results.to_csv(out / "results.csv")
    return {"ssp": fmus["system.ssp"], "results": out / "results.csv", "Ts": example_spec.sampling_time,
            "fmi_version": request.param}


def _run(cmd, cwd):
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=300)
    return r.returncode, r.stdout + r.stderr


def _run_api(omsimulator, ssp, csv_path, step=None):
    """The Python API as a user calls it, in a fresh interpreter (libOMSimulator keeps global state)."""
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(omsimulator / "pypkg")!r})
        from OMSimulator import SSP
        inst = SSP({str(ssp)!r}).instantiate()
        inst.setResultFile({str(csv_path)!r})
        inst.setStopTime(10.0)
        {"" if step is None else f"inst.setFixedStepSize({step!r})"}
        inst.initialize()
        inst.simulate()
        inst.terminate()
        inst.delete()
    """)
    return _run([sys.executable, "-c", script], csv_path.parent)


def _read_oms_csv(path):
    """OMSimulator's CSV: a quoted header, then ``", "``-separated numbers. Returns (names, rows)."""
    with open(path, newline="") as f:
        table = list(csv.reader(f, skipinitialspace=True))
    return [h.strip() for h in table[0]], np.array([[float(v) for v in row] for row in table[1:]])


def _check_reproduces(path, results_csv, Ts):
    """OMSimulator's rows equal results.csv: at each sample time t_k (its last row there, after the connections
    moved values) and, when it steps between samples, at every communication point in between (the values of
    sample k held up to t_{k+1})."""
    ref = np.genfromtxt(results_csv, delimiter=",", names=True, deletechars="")
    names, rows = _read_oms_csv(path)
    K = len(ref)
    assert rows[-1, 0] == pytest.approx(K * Ts, abs=1e-9), f"the run stopped at t = {rows[-1, 0]}"
    on_grid = np.abs(rows[:, 0] / Ts - np.rint(rows[:, 0] / Ts)) < 1e-9
    assert set(np.rint(rows[on_grid, 0] / Ts).astype(int)) >= set(range(K + 1)), "a sample time has no row"
    k = np.floor(rows[:, 0] / Ts + 1e-9).astype(int)
    last = {t: i for i, t in enumerate(rows[:, 0])}  # the last row of every communication point
    idx = np.array([i for i in last.values() if k[i] < K])
    assert len(set(k[idx])) == K
    for ours, theirs in COLUMNS.items():
        col = next(i for i, n in enumerate(names) if n.endswith("." + theirs))
        np.testing.assert_allclose(rows[idx, col], ref[ours][k[idx]], rtol=0, atol=TOL, err_msg=ours)


def _problem_lines(log, fmi_version):
    """Every error line, failed SSD validation (the Python API validates the SSD against its SSP 1.0 schemas and
    warns) and algebraic-loop report in OMSimulator's output.

    OMSimulator logs the loops of its initialization graph before the line ``Result file: ...`` and those of its
    simulation graph after it.  For FMI 3.0 it reads ``<InitialUnknowns>`` (the FMI 2.0 name) where FMI 3.0 writes
    ``<InitialUnknown>`` (src/OMSimulatorLib/Values.cpp), so it makes every initial unknown depend on every
    input and reports a spurious initialization loop of plant and regulator: that one is OMSimulator's bug and
    is let through; a loop in the simulation graph never is.
    """
    lines = log.splitlines()
    start = next((i for i, line in enumerate(lines) if "Result file:" in line), 0)
    return [line for i, line in enumerate(lines)
            if line.startswith("error:") or "Failed to validate" in line
            or ("Alg. loop" in line and (i > start or fmi_version == 2))]


def test_cli_as_shipped(omsimulator, case, tmp_path):
    """``OMSimulator system.ssp --stopTime=10 --resultFile=r.csv``: the step comes from the SSD's OpenModelica
    annotation. Needs the FMUs' sliver fix (the master's 100th step of 0.1 ends 2e-14 s short of 10, and today
    every FMU refuses the last step of 2e-14 s with an error line) and, for FMI 3, value references equal to the
    variables' 1-based positions (OMSimulator reads the dependencies as 1-based indices; with today's
    value references it reports a spurious algebraic loop in its simulation graph)."""
    exe = omsimulator / "install" / "bin" / "OMSimulator"
    rc, log = _run([str(exe), str(case["ssp"]), "--stopTime=10", "--resultFile=r.csv"], tmp_path)
    assert rc == 0, log
    _check_reproduces(tmp_path / "r.csv", case["results"], case["Ts"])
    assert _problem_lines(log, case["fmi_version"]) == [], log


def test_api_as_shipped(omsimulator, case, tmp_path):
    """SSP(...).instantiate(), setStopTime(10), initialize(), simulate(), no setFixedStepSize."""
    rc, log = _run_api(omsimulator, case["ssp"], tmp_path / "r.csv")
    assert rc == 0, log
    _check_reproduces(tmp_path / "r.csv", case["results"], case["Ts"])
    assert _problem_lines(log, case["fmi_version"]) == [], log


def test_api_with_the_step_given(omsimulator, case, tmp_path):
    """The README's workaround for this build: ``setFixedStepSize(Ts)`` after instantiate(). Needs the same FMU
    fixes as the CLI (the sliver, and for FMI 3 the value references)."""
    rc, log = _run_api(omsimulator, case["ssp"], tmp_path / "r.csv", step=case["Ts"])
    assert rc == 0, log
    _check_reproduces(tmp_path / "r.csv", case["results"], case["Ts"])
    assert _problem_lines(log, case["fmi_version"]) == [], log
