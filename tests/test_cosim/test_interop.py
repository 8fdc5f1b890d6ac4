"""swreg's FMUs outside swreg's master: switching.fmu, SSP, libcosim, fmutool, fmpy's SSP engine, a C host."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim import simulate_closed_loop
from cosim.master import cosimulate
from helpers.fmi import open_instance
from plant_fmu.models.switching import build_switching_fmu

EXPECTED_CONNECTIONS = ({("switching", "sigma", "plant", "sigma"), ("switching", "sigma", "regulator", "sigma")}
                        | {("plant", f"e[{j}]", "regulator", f"e[{j}]") for j in (1, 2)}
                        | {("regulator", f"u[{j}]", "plant", f"u[{j}]") for j in (1, 2, 3)})


@pytest.fixture(scope="module")
def exported(example_fmus, backend):
    return example_fmus(backend)


def test_switching_fmu(tmp_path, backend):
    from fmpy.fmi1 import FMICallException
    from fmpy.validation import validate_fmu

    path = build_switching_fmu({"schedule": [[0, 2], [3, 1]], "samples": 5}, 0.1, tmp_path / "switching.fmu", 2,
                               backend=backend)
    assert validate_fmu(str(path)) == []
    with open_instance(path, "sw") as inst:
        f = inst.fmu
        seen = []
        for k in range(7):
            seen.append(f.getInteger(inst.refs(["sigma"]))[0])
            f.doStep(0.1 * k, 0.1)
        assert seen == [2, 2, 2, 1, 1, 1, 1]  # the last mode is held after the table
        with pytest.raises(FMICallException):
            f.doStep(0.7, 0.05)
        assert any("not a positive multiple" in msg for _, msg in inst.log)


def test_ssd_validates_and_reads_back(exported):
    from fmpy.ssp.ssd import read_ssd
    from pyssp_standard.ssp import SSP

    ssd = read_ssd(str(exported["system.ssp"]), validate=True)  # against the SSP 1.0 schema fmpy ships
    assert sorted(c.name for c in ssd.system.elements) == ["plant", "regulator", "switching"]
    with SSP(str(exported["system.ssp"]), mode="r") as ssp:
        assert sorted(ssp.resources) == ["plant.fmu", "regulator.fmu", "switching.fmu"]
        with ssp.system_structure as sd:
            got = {(c["source"], c["signal"], c["target"], c["receiver"]) for c in
                   (c.as_dict() for c in sd.connections())}
            assert got == EXPECTED_CONNECTIONS
            assert sd.default_experiment.start_time == 0.0 and sd.default_experiment.stop_time == pytest.approx(10.0)
    import zipfile

    text = zipfile.ZipFile(exported["system.ssp"]).read("SystemStructure.ssd").decode()
    assert 'baseStepSize="0.1"' in text and 'name="xg0[2]"' in text and 'value="0.1"' in text
    assert '<ssc:Annotation type="org.openmodelica">' in text and 'stepSize="0.1"' in text  # OMSimulator's


def test_fmutool_reports_all_three_compliant(exported):
    tool = shutil.which("fmutool") or str(Path(sys.executable).parent / "fmutool")
    for name in ("plant.fmu", "regulator.fmu", "switching.fmu"):
        r = subprocess.run([tool, "-input", str(exported[name]), "-check"], capture_output=True, text=True,
                           timeout=300)
        out = r.stdout + r.stderr
        assert r.returncode == 0, out
        assert "seems to be compliant with FMI-2.0" in out and "No semantic error" in out, out


# tests marked libcosim are skipped by conftest.py when libcosimpy is missing (importorskip of
# cosim.interop.libcosim always succeeded: the module imports libcosimpy lazily)

def test_libcosim_tests_skip_without_libcosimpy(tmp_path):
    """With libcosimpy unimportable, the libcosim tests are skipped, not failed."""
    blocker = tmp_path / "block" / "libcosimpy"
    blocker.mkdir(parents=True)
    (blocker / "__init__.py").write_text("raise ImportError('libcosimpy blocked for this test')\n")
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "block"))
    root = Path(__file__).resolve().parents[2]
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "libcosim",
                        "tests/test_cosim/test_interop.py"], capture_output=True, text=True, cwd=root, env=env,
                       check=False, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert re.search(r"\b[1-9]\d* skipped", r.stdout) and "passed" not in r.stdout and "failed" not in r.stdout, \
        r.stdout


@pytest.mark.libcosim
def test_libcosim_runs_the_ssp_as_its_transfer_model_says(exported, example_spec, example_design):
    from cosim.interop.libcosim import libcosim_transfer_model, run_ssp_libcosim

    sigma = example_spec.experiment.sigma
    got = run_ssp_libcosim(exported["system.ssp"], 100, p=2, m=3)
    model = libcosim_transfer_model(example_spec, example_design, sigma)
    np.testing.assert_allclose(got.time, 0.1 * np.arange(100), atol=1e-12)
    assert list(got.sigma) == list(sigma)
    assert got.max_abs_difference(model) < 1e-12
    # the difference to swreg's master is real and sits at the switching instants
    ref = simulate_closed_loop(example_spec, example_design)
    diff = np.abs(got.u - ref.u).max(axis=1)
    assert diff[30] > 1e-6 and diff[70] > 1e-6 and np.all(diff[:30] < 1e-12)
    assert np.abs(got.e[-1]).max() < 1e-5  # the loop still regulates


@pytest.mark.libcosim
@pytest.mark.parametrize("mode", [1, 2])
def test_libcosim_equals_master_without_switching(example_fmus, mode, backend):
    from cosim.interop.libcosim import run_fmus_libcosim

    sigma = [mode] * 60
    fmus = example_fmus(backend, sigma=sigma)
    got = run_fmus_libcosim(fmus["plant.fmu"], fmus["regulator.fmu"], fmus["switching.fmu"], 60, 0.1, 2, 3)
    master = cosimulate(fmus["plant.fmu"], fmus["regulator.fmu"], sigma)
    assert got.max_abs_difference(master) < 1e-12


@pytest.mark.libcosim
def test_libcosim_one_by_one_with_initial_states(example_fmus, example_spec, example_design, backend):
    from cosim.interop.libcosim import libcosim_transfer_model, run_fmus_libcosim

    rng = np.random.default_rng(4)
    sigma = rng.integers(1, 3, size=80).tolist()
    x0, xg0, xr0 = rng.standard_normal(6), rng.standard_normal(4), rng.standard_normal(10)
    fmus = example_fmus(backend, sigma=sigma)
    got = run_fmus_libcosim(fmus["plant.fmu"], fmus["regulator.fmu"], fmus["switching.fmu"], 80, 0.1, 2, 3,
                            x0=x0, xg0=xg0, xr0=xr0)
    model = libcosim_transfer_model(example_spec, example_design, sigma, x0, xg0, xr0)
    assert got.max_abs_difference(model) < 1e-12


def test_fmpy_ssp_engine_needs_sigma_when_unset(exported, monkeypatch, backend):
    """fmpy's simulate_ssp starts every connection at 0 and transfers values only after a step, so the
    plant's first step gets sigma = 0: refused by default (issue 3's fault semantics)."""
    import fmpy.ssp.simulation as fs

    calls = []
    original = fs.set_value

    def recording(component, name, value):
        calls.append((component.name, name, value))
        return original(component, name, value)

    monkeypatch.setattr(fs, "set_value", recording)
    with pytest.raises(Exception, match=f"fmi2DoStep failed with status {3 if backend == 'native' else 2}"):
        fs.simulate_ssp(str(exported["system.ssp"]), stop_time=10.0, step_size=0.1)
    assert [v for c, n, v in calls if c == "plant" and n == "sigma"] == [0.0]


def test_fmpy_ssp_engine_runs_the_experiment(exported, example_spec, example_design):
    """With sigma_when_unset = sigma(0), fmpy's SSP engine runs system.ssp; its rows (values after the
    step at t_k, i.e. at t_{k+1}) equal a numpy model of its transfer to 1e-12."""
    from fmpy.ssp.simulation import simulate_ssp

    from cosim.interop.libcosim import libcosim_transfer_model
    from cosim.interop.ssp import fmpy_parameter_set

    sigma = example_spec.experiment.sigma
    rows = simulate_ssp(str(exported["system.ssp"]), stop_time=10.0, step_size=0.1,
                        parameter_set=fmpy_parameter_set(int(sigma[0])))
    e = np.column_stack([rows["plant.e[1]"], rows["plant.e[2]"]])
    model = libcosim_transfer_model(example_spec, example_design, np.append(sigma, sigma[-1]), zero_start=True)
    K = len(sigma)
    np.testing.assert_allclose(e[:K], model.e[1:K + 1], rtol=0, atol=1e-12)
    assert list(rows["switching.sigma"][:K - 1]) == list(sigma[1:])
    assert np.abs(e[K - 1]).max() < 1e-5  # it regulates, one measurement late at the start


def test_doctor_lines():
    r = subprocess.run([sys.executable, "-m", "cosim", "doctor"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    keys = [line.split("=")[0] for line in r.stdout.splitlines() if line.startswith("export ")]
    assert keys == ["export LD_PRELOAD", "export PYTHONHOME", "export PYTHONPATH"]


def _c_host(tmp_path):
    from cosim.interop.c_host import HOST_SOURCE
    from plant_fmu.fmi.native import find_compiler

    exe = tmp_path / "swreg_fmi_host"
    subprocess.run(find_compiler() + ["-O2", "-Wall", "-Wextra", "-Werror", "-o", str(exe), str(HOST_SOURCE), "-ldl"],
                   check=True, capture_output=True, text=True, timeout=300)
    return exe


@pytest.mark.compiler
def test_c_host_equals_master(tmp_path, exported, example_spec, backend):
    """The C host on native FMUs runs with an empty environment (env -i); pythonfmu FMUs need the doctor's lines."""
    from cosim.interop.c_host import write_host_config
    from cosim.doctor import host_environment

    exe = _c_host(tmp_path)
    sigma = example_spec.experiment.sigma
    cfg = write_host_config(exported["plant.fmu"], exported["regulator.fmu"], sigma, tmp_path)
    if backend == "native":
        cmd, env = ["env", "-i", str(exe), str(cfg)], None
    else:
        env, problems = host_environment()
        assert not problems
        env["PATH"] = os.environ.get("PATH", "/usr/bin:/bin")  # nothing else from this process
        cmd = [str(exe), str(cfg)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    rows = np.array([[float(v) for v in line.split()] for line in r.stdout.strip().splitlines()])
    assert rows.shape == (100, 3) and list(rows[:, 0]) == list(range(100))
    master = cosimulate(exported["plant.fmu"], exported["regulator.fmu"], sigma)
    np.testing.assert_allclose(rows[:, 1:], master.e, rtol=0, atol=1e-12)


@pytest.mark.compiler
@pytest.mark.pythonfmu
def test_c_host_cannot_load_pythonfmu_fmus_without_python(tmp_path, example_fmus, example_spec):
    """What issue 7 measured, kept as a check that the README's advice is still needed: a pythonfmu FMU does not load
    in a host with an empty environment, and the host says why instead of crashing."""
    from cosim.interop.c_host import write_host_config

    exported = example_fmus("pythonfmu")

    exe = _c_host(tmp_path)
    cfg = write_host_config(exported["plant.fmu"], exported["regulator.fmu"], example_spec.experiment.sigma,
                            tmp_path)
    r = subprocess.run(["env", "-i", str(exe), str(cfg)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "cannot load the FMU binary" in r.stderr and "swreg doctor" in r.stderr
