"""The master's shape: FMI 2.0 and FMI 3.0 instances are siblings with the same verbs, context managers that free
everything (also on error), and the loops come from one table keyed by (FMI version, coupling)."""

import dataclasses
import inspect
import itertools
import os
import tempfile
import zipfile

import numpy as np
import pytest

from cosim.master import (COUPLINGS, FMI2Instance, FMI3Instance, FMUInstance, Instance, cosimulate, is_swreg_fmu,
                          switching_table)
from cosim.master.instance import INSTANCES, instance_class
from cosim.master.loops import LOOPS
from cosim.reference.couplings import jacobi_transfer_model
from plant_fmu import FMUError, SimulationError
from plant_fmu.fmi.describe import describe_fmu
from plant_fmu.models.plant import build_plant_fmu
from plant_fmu.models.switching import build_switching_fmu
from regulator_fmu.models.regulator import build_regulator_fmu

VERSIONS = {2: FMI2Instance, 3: FMI3Instance}
VERBS = ("open", "enter_initialization", "exit_initialization", "initialize", "get_real", "set_real", "get_int",
         "set_int", "do_step", "refs", "expect", "count", "messages", "close", "__enter__", "__exit__")
VERSION_VERBS = ("get_real", "set_real", "get_int", "set_int", "do_step", "_instantiate", "_enter_initialization")


pytestmark = pytest.mark.compiler  # FMI 3.0 FMUs are native: they need a C compiler


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, example_spec, example_design):
    """``{fmi_version: (plant, regulator, switching)}``, native FMUs of the worked example."""
    out = {}
    for v in VERSIONS:
        d = tmp_path_factory.mktemp(f"fmi{v}")
        out[v] = (build_plant_fmu(example_spec, d / "plant.fmu", fmi_version=v),
                  build_regulator_fmu(example_design, d / "regulator.fmu", fmi_version=v),
                  build_switching_fmu(example_spec.experiment.sigma, example_spec.sampling_time, d / "switching.fmu",
                                      example_spec.n_modes, fmi_version=v))
    return out


@pytest.fixture
def tempdir(tmp_path, monkeypatch):
    """Where fmpy extracts FMUs during the test (``tempfile.mkdtemp``), to see that nothing is left."""
    where = tmp_path / "extracted"
    where.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(where))
    return where


# --- siblings with the same verbs --------------------------------------------------------------------------------

def test_fmi_versions_are_siblings_on_one_base():
    assert FMI2Instance.__bases__ == (Instance,) and FMI3Instance.__bases__ == (Instance,)
    assert not issubclass(FMI2Instance, FMI3Instance) and not issubclass(FMI3Instance, FMI2Instance)
    assert INSTANCES == {"2.0": FMI2Instance, "3.0": FMI3Instance}
    assert FMUInstance is FMI2Instance  # the name of earlier releases
    for cls in (FMI2Instance, FMI3Instance):
        assert all(callable(getattr(cls, verb)) for verb in VERBS)
        # each version writes its own FMI calls under the same names; the base has none
        assert all(verb in vars(cls) for verb in VERSION_VERBS), cls
        assert all(inspect.signature(getattr(cls, verb)) == inspect.signature(getattr(Instance, verb))
                   for verb in VERBS + VERSION_VERBS)
    with pytest.raises(NotImplementedError):
        Instance("x.fmu", "x").get_real(["e[1]"])


@pytest.mark.parametrize("version", sorted(VERSIONS))
def test_same_verbs_drive_either_version_to_the_numpy_model(fmus, version, example_spec, example_design, tempdir):
    """A Jacobi loop written once with the instance verbs (no FMI version in it) gives the numpy model's numbers
    on both FMI versions."""
    rng = np.random.default_rng(17)
    K = 40
    sigma = rng.integers(1, example_spec.n_modes + 1, size=K)
    x0, xg0, xr0 = rng.normal(size=example_spec.n), rng.normal(size=example_spec.ng), rng.normal(
        size=example_design.nr)
    plant_fmu, reg_fmu, _ = fmus[version]
    with VERSIONS[version](plant_fmu, "plant").open() as plant, VERSIONS[version](reg_fmu, "regulator").open() as reg:
        assert plant.fmi_version == f"{version}.0" and not plant.event_mode
        e_names, u_names = plant.groups["e"], plant.groups["u"]
        plant.enter_initialization(0.0, {**{f"x0[{j + 1}]": v for j, v in enumerate(x0)},
                                          **{f"xg0[{j + 1}]": v for j, v in enumerate(xg0)}})
        reg.enter_initialization(0.0, {f"xr0[{j + 1}]": v for j, v in enumerate(xr0)})
        for inst in (plant, reg):
            inst.set_int(["sigma"], [sigma[0]])
        reg.set_real(e_names, plant.get_real(e_names))
        plant.set_real(u_names, reg.get_real(u_names))
        h = plant.get_real(["Ts"])[0]
        plant.exit_initialization()
        reg.exit_initialization()
        e = np.empty((K, len(e_names)))
        for k in range(K):
            e[k] = plant.get_real(e_names)
            u = reg.get_real(u_names)
            for inst in (plant, reg):
                inst.set_int(["sigma"], [sigma[k]])
            reg.set_real(e_names, e[k])
            plant.set_real(u_names, u)
            plant.do_step(k * h, h)
            reg.do_step(k * h, h)
        assert plant.get_int(["sigma"]) == [sigma[-1]]
        assert not plant.messages() and not reg.messages()
    model = jacobi_transfer_model(example_spec, example_design, sigma, x0, xg0, xr0)
    scale = max(1.0, float(np.max(np.abs(model.e))))
    assert np.max(np.abs(e - model.e)) < 1e-12 * scale
    assert list(tempdir.iterdir()) == []


# --- context managers free everything, also on error ----------------------------------------------------------

@pytest.mark.parametrize("version", sorted(VERSIONS))
def test_context_manager_frees_instance_and_folder_on_error(fmus, version, tempdir):
    with pytest.raises(RuntimeError, match="boom"):
        with VERSIONS[version](fmus[version][0], "plant").open() as inst:
            inst.initialize(0.0)
            folder = inst.unzipdir
            assert folder is not None and (tempdir / folder).is_dir()
            raise RuntimeError("boom")
    assert inst.unzipdir is None and list(tempdir.iterdir()) == []
    inst.close()  # closing twice is harmless


def test_refused_open_leaves_no_folder(fmus, tempdir):
    with pytest.raises(SimulationError, match="has no Event Mode"):  # FMI 2.0 co-simulation has none
        FMI2Instance(fmus[2][0], "plant").open(event_mode=True)
    with pytest.raises(FMUError, match="is not an FMI 3.0 co-simulation FMU"):
        FMI3Instance(fmus[2][0], "plant").open()
    with pytest.raises(FMUError, match="is not an FMI 2.0 co-simulation FMU"):
        FMI2Instance(fmus[3][0], "plant").open()
    assert list(tempdir.iterdir()) == []


@pytest.mark.parametrize("version", sorted(VERSIONS))
def test_failed_instantiation_removes_the_extracted_folder(fmus, version, tmp_path, tempdir):
    """The library cannot be loaded (after extraction): the error propagates, the folder is gone."""
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(fmus[version][0]) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            zout.writestr(item, b"not a shared library" if item.filename.startswith("binaries/") else data)
    cwd = os.getcwd()
    with pytest.raises(FMUError, match="broken.fmu cannot be instantiated: Failed to load shared library"):
        VERSIONS[version](broken, "plant").open()
    assert list(tempdir.iterdir()) == [] and os.getcwd() == cwd  # fmpy had moved into the library's folder
    with pytest.raises(FMUError, match="broken.fmu cannot be instantiated"):
        cosimulate(broken, fmus[version][1], [1, 1], progress=False)
    assert list(tempdir.iterdir()) == []


@pytest.mark.parametrize("version", sorted(VERSIONS))
def test_cosimulate_frees_everything_when_an_fmu_fails(fmus, version, tempdir):
    with pytest.raises(SimulationError, match="co-simulation failed at sample 2"):
        cosimulate(*fmus[version][:2], [1, 1, 3, 1], progress=False)
    assert list(tempdir.iterdir()) == []


# --- one table of (FMI version, coupling) ---------------------------------------------------------------------

def test_loops_table_covers_every_version_and_coupling():
    assert set(LOOPS) == set(itertools.product(INSTANCES, COUPLINGS))
    for (version, coupling), entry in LOOPS.items():
        assert entry.instance is INSTANCES[version]
        assert callable(getattr(entry.loop, entry.method))
        assert entry.initial_exchange == (coupling == "jacobi")
    # only the FMI 2.0 exact loop leaves the standard; only FMI 3.0 exact needs Event Mode
    assert [k for k, e in LOOPS.items() if e.outside_standard] == [("2.0", "exact")]
    assert [k for k, e in LOOPS.items() if e.event_mode] == [("3.0", "exact")]


@pytest.mark.parametrize("function", [cosimulate, switching_table])
def test_no_fmi_version_test_in_the_entry_points(function):
    source = inspect.getsource(function)
    assert '"2.0"' not in source and '"3.0"' not in source and "fmi_version ==" not in source


@pytest.mark.parametrize("version", sorted(VERSIONS))
def test_switching_table_reads_either_version(fmus, version, example_spec, tempdir):
    assert switching_table(fmus[version][2]).tolist() == list(example_spec.experiment.sigma)
    assert list(tempdir.iterdir()) == []


def test_other_fmi_versions_get_one_line(fmus):
    d = dataclasses.replace(describe_fmu(fmus[2][0]), fmi_version="1.0")
    with pytest.raises(FMUError, match="is an FMI 1.0 FMU; the master runs FMI 2.0 and 3.0"):
        instance_class(d)


# --- cosimulate's parameters ------------------------------------------------------------------------------------

def test_initial_states_are_named_keywords(fmus, example_spec):
    with pytest.raises(SimulationError, match="unknown initial state xq0; expected x0, xg0, xr0"):
        cosimulate(*fmus[3][:2], [1, 1], xq0=[0.0])
    with pytest.raises(TypeError):
        cosimulate(*fmus[3][:2], [1, 1], np.zeros(example_spec.n))  # x0 is not positional
    with pytest.raises(SimulationError, match="x0 has 2 entries"):
        cosimulate(*fmus[3][:2], [1, 1], x0=[0.0, 0.0])
    with pytest.raises(SimulationError, match="fmi_call_logger is supported for FMI 2.0 FMUs with coupling='exact'"):
        cosimulate(*fmus[3][:2], [1, 1], fmi_call_logger=print)


def test_is_swreg_fmu_takes_a_path_a_description_or_fmpys_model_description(fmus):
    from fmpy import read_model_description

    path = fmus[3][0]
    assert is_swreg_fmu(path) and is_swreg_fmu(str(path)) and is_swreg_fmu(describe_fmu(path))
    assert is_swreg_fmu(read_model_description(str(path)))
    assert not is_swreg_fmu(dataclasses.replace(describe_fmu(path), generation_tool="OtherTool 1.0"))


def test_cosimulate_takes_every_form_of_sigma(short_fmus):
    """The master's parse_sigma now goes through as_sigma too (it failed on a "samples" key before)."""
    from cosim.master import cosimulate

    res = cosimulate(short_fmus["plant.fmu"], short_fmus["regulator.fmu"], {"per_sample": [1, 1, 2], "samples": 3},
                     progress=False)
    assert res.sigma.tolist() == [1, 1, 2]
