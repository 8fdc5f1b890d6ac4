"""FMI 3.0 FMUs (native backend, Event Mode) and the master's couplings: exact / jacobi, FMI 2.0 / FMI 3.0."""

import shutil
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from helpers.fmi import fmi_status, logged
from cosim import simulate_closed_loop
from cosim.master import ExactCouplingWarning, cosimulate
from cosim.master import FMI3Instance as FMU3Instance
from cosim.reference.couplings import jacobi_transfer_model, step_mode_open_loop
from plant_fmu import FMUError, SimulationError
from plant_fmu.models.plant import build_plant_fmu
from plant_fmu.models.switching import build_switching_fmu
from regulator_fmu.models.regulator import build_regulator_fmu

TOL = 1e-12


@pytest.fixture(scope="module", autouse=True)
def _compiler():
    from plant_fmu.fmi.native import find_compiler

    try:
        find_compiler()
    except FMUError:
        pytest.skip("FMI 3.0 FMUs are native: they need a C compiler")


@pytest.fixture(scope="module")
def fmus3(tmp_path_factory, example_spec, example_design):
    d = tmp_path_factory.mktemp("fmi3")
    plant = build_plant_fmu(example_spec, d / "plant.fmu", fmi_version=3)
    reg = build_regulator_fmu(example_design, d / "regulator.fmu", fmi_version=3)
    sw = build_switching_fmu(example_spec.experiment.sigma, example_spec.sampling_time, d / "switching.fmu",
                             example_spec.n_modes, fmi_version=3)
    return plant, reg, sw


@pytest.fixture(scope="module")
def fmus2(tmp_path_factory, example_spec, example_design):
    d = tmp_path_factory.mktemp("fmi2")
    return (build_plant_fmu(example_spec, d / "plant.fmu"), build_regulator_fmu(example_design, d / "regulator.fmu"))




def _open(path, name="x", event_mode=True, parameters=None):
    return FMU3Instance(Path(path), name).open(event_mode=event_mode).initialize(0.0, parameters)


# --- the FMUs ------------------------------------------------------------------------------------

def test_model_description(fmus3):
    from fmpy import read_model_description

    md = read_model_description(str(fmus3[0]))
    assert md.fmiVersion == "3.0" and md.coSimulation.hasEventMode
    cs = md.coSimulation
    assert not cs.canReturnEarlyAfterIntermediateUpdate and not cs.providesIntermediateUpdate
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and not cs.canBeInstantiatedOnlyOncePerProcess
    types = {v.name: (v.type, v.causality) for v in md.modelVariables}
    assert types["sigma"] == ("Int32", "input") and types["u[1]"] == ("Float64", "input")
    assert types["e[2]"] == ("Float64", "output") and types["time"] == ("Float64", "independent")
    assert types["x0[6]"] == ("Float64", "parameter") and types["Ts"] == ("Float64", "calculatedParameter")
    assert types["sigma_when_unset"] == ("Int32", "parameter")
    deps = {o.variable.name: [d.name for d in o.dependencies] for o in md.outputs}
    assert deps["e[1]"] == ["sigma"]
    assert {u.variable.name for u in md.initialUnknowns} == {f"{g}[{j}]" for g in "eyr" for j in (1, 2)} | {"Ts"}
    de = md.defaultExperiment
    assert float(de.stepSize) == 0.1 and float(de.stopTime) == pytest.approx(10.0) and float(de.startTime) == 0.0
    vrs = [v.valueReference for v in md.modelVariables]
    assert len(set(vrs)) == len(vrs)
    with zipfile.ZipFile(fmus3[0]) as z:
        names = set(z.namelist())
    assert "binaries/x86_64-linux/swreg_plant.so" in names
    assert {f"sources/{n}" for n in ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h",
                                      "fmi3_glue.c", "buildDescription.xml")} <= names


def test_pythonfmu_cannot_write_fmi3(tmp_path, example_spec):
    with pytest.raises(FMUError, match="native backend only"):
        build_plant_fmu(example_spec, tmp_path / "p.fmu", backend="pythonfmu", fmi_version=3)
    with pytest.raises(FMUError, match="unknown FMI version"):
        build_plant_fmu(example_spec, tmp_path / "p.fmu", fmi_version=4)
    assert not (tmp_path / "p.fmu").exists()


# --- the master: exact (Event Mode) and jacobi, FMI 3.0 and FMI 2.0 -------------------------------

@pytest.mark.parametrize("version", [2, 3])
def test_jacobi_master_equals_its_transfer_model(fmus2, fmus3, example_spec, example_design, version):
    rng = np.random.default_rng(5 + version)
    sigma = rng.integers(1, 3, size=90)
    x0, xg0, xr0 = rng.standard_normal(6), rng.standard_normal(4), rng.standard_normal(10)
    fmus = fmus2 if version == 2 else fmus3
    res = cosimulate(fmus[0], fmus[1], sigma, x0=x0, xg0=xg0, xr0=xr0, coupling="jacobi")
    model = jacobi_transfer_model(example_spec, example_design, sigma, x0, xg0, xr0)
    # relative to the size of the signals: under this fast random switching the lagged loop does not
    # regulate, and its values grow to tens (the paper's loop's certificate does not cover it)
    scale = max(1.0, *(np.abs(getattr(model, g)).max() for g in ("e", "y", "r", "u")))
    assert res.max_abs_difference(model) < TOL * scale
    # and it is not the paper's loop: it lags one sample at the switches
    ref = simulate_closed_loop(example_spec, example_design, sigma, x0, xg0, xr0)
    assert res.max_abs_difference(ref) > 1e-6


def test_fmi2_exact_with_swreg_fmus_equals_numpy_without_warning(fmus2, example_spec, example_design):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = cosimulate(*fmus2, example_spec.experiment.sigma, coupling="exact")
    assert res.max_abs_difference(simulate_closed_loop(example_spec, example_design)) < TOL


def _as_foreign(path, dest):
    """A copy of a swreg FMU whose modelDescription names another generation tool."""
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'generationTool="swreg ', b'generationTool="other ')
            zout.writestr(item, data)
    return dest


def test_fmi2_exact_warns_for_foreign_fmus_and_jacobi_does_not(fmus2, tmp_path, example_spec):
    foreign = _as_foreign(fmus2[1], tmp_path / "foreign.fmu")
    with pytest.warns(ExactCouplingWarning, match="foreign.fmu is not swreg's"):
        cosimulate(fmus2[0], foreign, example_spec.experiment.sigma[:5])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cosimulate(fmus2[0], foreign, example_spec.experiment.sigma[:5], coupling="jacobi")


def test_master_refuses_mixed_versions_and_unknown_coupling(fmus2, fmus3):
    with pytest.raises(SimulationError, match="same FMI version"):
        cosimulate(fmus2[0], fmus3[1], [1, 1])
    with pytest.raises(SimulationError, match="unknown coupling"):
        cosimulate(*fmus3[:2], [1, 1], coupling="gauss-seidel")


def test_event_mode_calling_sequence_is_the_standard_one(fmus3, example_spec, monkeypatch):
    """The FMI 3.0 calls of two samples, in order, through fmpy's wrappers (no fast path): each sample enters
    Event Mode (after initialization it is in it), sets sigma, exchanges e and u, updates the discrete states,
    enters Step Mode and steps; no get follows a set in Step Mode."""
    plant = _open(fmus3[0], "plant")
    reg = _open(fmus3[1], "regulator")
    calls = []
    try:
        for inst in (plant, reg):
            for name in ("enterEventMode", "setInt32", "getFloat64", "setFloat64", "updateDiscreteStates",
                         "enterStepMode", "doStep"):
                original = getattr(inst.fmu, name)

                def wrapped(*args, _o=original, _n=name, _w=inst.name):
                    calls.append((_w, _n))
                    return _o(*args)

                setattr(inst.fmu, name, wrapped)
        e_vr, u_vr = plant.refs(["e[1]", "e[2]"]), plant.refs(["u[1]", "u[2]", "u[3]"])
        for k, s in enumerate([1, 2]):
            if k:
                plant.fmu.enterEventMode()
                reg.fmu.enterEventMode()
            plant.fmu.setInt32(plant.refs(["sigma"]), [s])
            reg.fmu.setInt32(reg.refs(["sigma"]), [s])
            e = plant.fmu.getFloat64(e_vr)
            reg.fmu.setFloat64(reg.refs(["e[1]", "e[2]"]), e)
            u = reg.fmu.getFloat64(reg.refs(["u[1]", "u[2]", "u[3]"]))
            plant.fmu.setFloat64(u_vr, u)
            for f in (plant.fmu, reg.fmu):
                assert f.updateDiscreteStates()[0] is False  # no further event iteration
            for f in (plant.fmu, reg.fmu):
                f.enterStepMode()
            for f in (plant.fmu, reg.fmu):
                assert f.doStep(0.1 * k, 0.1) == (False, False, False, pytest.approx(0.1 * (k + 1)))
        # in Step Mode nothing was set and then read: sets and gets are all between enterEventMode and
        # enterStepMode
        mode = {"plant": "event", "regulator": "event"}
        for who, name in calls:
            if name == "enterStepMode":
                mode[who] = "step"
            elif name == "enterEventMode":
                mode[who] = "event"
            elif name in ("setInt32", "getFloat64", "setFloat64", "updateDiscreteStates"):
                assert mode[who] == "event", (who, name)
        assert not plant.messages() and not reg.messages()
    finally:
        reg.close()
        plant.close()


# --- faults ---------------------------------------------------------------------------------------

def test_fault_wrong_state_and_not_settable_are_error(fmus3):
    inst = _open(fmus3[0])
    try:
        f = inst.fmu
        assert fmi_status(f.doStep, 0.0, 0.1) == 3  # in Event Mode
        assert logged(inst, "ERROR", "fmi3DoStep is not allowed in the state Event Mode (call fmi3EnterStepMode")
        assert fmi_status(f.setFloat64, inst.refs(["x0[1]"]), [3.0]) == 3
        assert logged(inst, "ERROR", "x0[1] is a fixed parameter")
        assert fmi_status(f.setFloat64, inst.refs(["e[1]"]), [3.0]) == 3
        assert logged(inst, "ERROR", "e[1] is an output and cannot be set")
        assert fmi_status(f.setFloat64, [inst.vr["time"]], [3.0]) == 3
        assert fmi_status(f.getFloat64, [999]) == 3
        assert fmi_status(f.enterEventMode) == 3  # already in Event Mode
        f.enterStepMode()
        assert fmi_status(f.updateDiscreteStates) == 3  # only in Event Mode
        f.doStep(0.0, 0.1)  # the instance is still usable
        assert f.getFloat64([inst.vr["time"]]) == [pytest.approx(0.1)]
    finally:
        inst.close()
    inst = _open(fmus3[0], event_mode=False)
    try:
        assert fmi_status(inst.fmu.enterEventMode) == 3
        assert logged(inst, "ERROR", "eventModeUsed = false")
    finally:
        inst.close()


def test_fault_bad_parameters_and_step_past_stop_time(fmus3):
    inst = FMU3Instance(Path(fmus3[1]), "r").open(event_mode=False)
    try:
        f = inst.fmu
        f.enterInitializationMode(startTime=0.0, stopTime=0.25)
        assert fmi_status(f.setFloat64, inst.refs(["xr0[3]"]), [float("inf")]) == 3
        assert logged(inst, "ERROR", "initial states must be finite")
        assert fmi_status(f.setInt32, inst.refs(["sigma_when_unset"]), [5]) == 3
        assert logged(inst, "ERROR", "sigma_when_unset = 5 is outside 0..2")
        f.exitInitializationMode()
        f.doStep(0.0, 0.2)
        assert fmi_status(f.doStep, 0.2, 0.1) == 3
        assert logged(inst, "ERROR", "goes past the stop time")
        f.reset()  # FMI 3.0: after fmi3Error the instance can be reset
        f.enterInitializationMode(startTime=0.0)
        f.exitInitializationMode()
        f.doStep(0.0, 0.3)
    finally:
        inst.close()


def test_wrong_token_fails_instantiation_with_a_log(fmus3, tmp_path):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(fmus3[0]))
    log = []
    f = FMU3Slave(guid="{not-this-fmu}", unzipDirectory=extract(str(fmus3[0]), str(tmp_path / "x")),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bad")
    with pytest.raises(Exception, match="Failed to instantiate"):
        f.instantiate(loggingOn=True, logMessage=lambda env, status, cat, msg: log.append((status, msg.decode())))
    assert log and log[0][0] == 3 and "does not match this FMU" in log[0][1]


def test_logging_off_means_no_log_calls(fmus3):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(fmus3[0]))
    log = []
    f = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(fmus3[0])), modelIdentifier="swreg_plant",
                  instanceName="quiet")
    f.instantiate(loggingOn=False, logMessage=lambda *a: log.append(a))
    try:
        f.enterInitializationMode()
        f.exitInitializationMode()
        assert fmi_status(f.doStep, 0.0, 0.15) == 3
        assert log == []  # FMI 3.0: with loggingOn = false the FMU must not call logMessage
        f.setDebugLogging(True, ["logStatusWarning"])
        assert fmi_status(f.doStep, 0.0, 0.15) == 3
        assert log == []  # the category of the refusal (logStatusError) is still off
        f.setDebugLogging(True, ["logStatusError"])
        assert fmi_status(f.doStep, 0.0, 0.15) == 3
        assert len(log) == 1 and log[0][2] == b"logStatusError"
    finally:
        f.terminate()
        f.freeInstance()
        shutil.rmtree(f.unzipDirectory, ignore_errors=True)


# --- FMU state, instances, switching FMU ----------------------------------------------------------

def test_many_instances_of_two_designs_interleaved_in_event_mode(tmp_path, example_spec, example_design):
    from helpers.systems import random_solvable_spec
    from regulator_fmu import synthesize

    other = random_solvable_spec(4, 2, 1, 3, seed=3)
    other_design = synthesize(other)
    pairs = {id(example_spec): (build_plant_fmu(example_spec, tmp_path / "p1.fmu", fmi_version=3),
                                build_regulator_fmu(example_design, tmp_path / "r1.fmu", fmi_version=3)),
             id(other): (build_plant_fmu(other, tmp_path / "p2.fmu", fmi_version=3),
                         build_regulator_fmu(other_design, tmp_path / "r2.fmu", fmi_version=3))}
    rng = np.random.default_rng(2)
    runs, K = [], 30
    try:
        for idx, (spec, design) in enumerate([(example_spec, example_design), (other, other_design)] * 4):
            x0 = rng.standard_normal(spec.n)
            plant, reg = pairs[id(spec)]
            p = _open(plant, f"p{idx}", parameters={f"x0[{j + 1}]": v for j, v in enumerate(x0)})
            r = _open(reg, f"r{idx}")
            runs.append((spec, design, p, r, x0, rng.integers(1, spec.n_modes + 1, size=K), []))
        for k in range(K):
            for _, _, p, r, _, sigma, got in runs:
                if k:
                    p.fmu.enterEventMode()
                    r.fmu.enterEventMode()
                s = [int(sigma[k])]
                p.fmu.setInt32(p.refs(["sigma"]), s)
                r.fmu.setInt32(r.refs(["sigma"]), s)
                e = p.fmu.getFloat64(p.refs(p.groups["e"]))
                r.fmu.setFloat64(r.refs(r.groups["e"]), e)
                p.fmu.setFloat64(p.refs(p.groups["u"]), r.fmu.getFloat64(r.refs(r.groups["u"])))
                got.append(e)
                for f in (p.fmu, r.fmu):
                    f.updateDiscreteStates()
                    f.enterStepMode()
                    f.doStep(0.1 * k, 0.1)
    finally:
        for _, _, p, r, *_ in runs:
            p.close()
            r.close()
    for spec, design, _, _, x0, sigma, got in runs:
        ref = simulate_closed_loop(spec, design, sigma, x0=x0)
        np.testing.assert_allclose(np.array(got), ref.e, rtol=0, atol=TOL)


def test_value_references_are_positions_and_sample_held_outputs_are_continuous(fmus3):
    """FMI 3.0 value references equal the 1-based positions in ModelVariables (time included), so that a reading
    of ``dependencies`` as 1-based indices (OMSimulator's) agrees; Float64 outputs, which change at every
    fmi3DoStep, are continuous (FMI 3.0.2: a discrete variable "may only change in Event Mode" when Event Mode is
    used); the Int32 sigma stays discrete."""
    from fmpy import read_model_description

    for path in fmus3:
        md = read_model_description(str(path))
        assert [v.valueReference for v in md.modelVariables] == list(range(1, len(md.modelVariables) + 1))
        assert md.modelVariables[0].name == "time"
        for v in md.modelVariables:
            if v.causality == "output":
                assert v.variability == ("continuous" if v.type == "Float64" else "discrete"), v.name
        position = {v.name: k + 1 for k, v in enumerate(md.modelVariables)}
        for o in md.outputs:
            assert o.variable.valueReference == position[o.variable.name]
            assert [d.valueReference for d in o.dependencies] == [position[d.name] for d in o.dependencies]


def test_switching_fmu_in_event_mode_changes_sigma_in_event_mode_only(fmus3, example_spec):
    """With eventModeUsed, the discrete output sigma keeps its value across fmi3DoStep; the step answers
    eventHandlingNeeded = true, and fmi3UpdateDiscreteStates in Event Mode publishes the new value."""
    inst = _open(fmus3[2], event_mode=True)
    try:
        f, ref = inst.fmu, inst.refs(["sigma"])
        sigma = list(example_spec.experiment.sigma)
        seen, events = [f.getInt32(ref)[0]], []
        f.enterStepMode()
        for k in range(len(sigma) + 2):
            held = f.getInt32(ref)[0]
            event = f.doStep(0.1 * k, 0.1)[0]
            assert f.getInt32(ref)[0] == held  # no change in Step Mode
            if event:
                events.append(k + 1)
                f.enterEventMode()
                f.updateDiscreteStates()
                f.enterStepMode()
            seen.append(f.getInt32(ref)[0])
        changes = [k for k in range(1, len(sigma)) if sigma[k] != sigma[k - 1]]
        assert events == changes and seen[:len(sigma)] == sigma
        assert not [m for s, m in inst.log if s != "OK"]
    finally:
        inst.close()


def test_steps_between_samples_in_event_mode_publish_at_the_step_that_reaches_the_sample(fmus3, example_spec):
    """With steps_between_samples = 1 and eventModeUsed, steps of 0.03 s keep sigma unchanged in Step Mode too;
    the first step that reaches a switching instant answers eventHandlingNeeded = true, Event Mode publishes the
    new value there, and lastSuccessfulTime is t + h."""
    h = 0.03
    inst = FMU3Instance(Path(fmus3[2]), "x").open(event_mode=True).enter_initialization(0.0)
    try:
        f, ref = inst.fmu, inst.refs(["sigma"])
        f.setInt32(inst.refs(["steps_between_samples"]), [1])
        inst.exit_initialization()
        sigma = list(example_spec.experiment.sigma)
        f.enterStepMode()
        events = []
        for n in range(int(round(9.9 / h))):
            held = f.getInt32(ref)[0]
            event, _, early, last = f.doStep(n * h, h)
            assert f.getInt32(ref)[0] == held and not early and last == n * h + h
            if event:
                events.append(n)
                f.enterEventMode()
                f.updateDiscreteStates()
                f.enterStepMode()
                assert f.getInt32(ref)[0] == sigma[int(np.floor((n + 1) * h / 0.1 + 1e-9))]
        changes = [k for k in range(1, len(sigma)) if sigma[k] != sigma[k - 1]]
        # the step n reaches sample k when n h < k Ts <= (n + 1) h
        assert events == [int(np.ceil(k * 0.1 / h - 1e-9)) - 1 for k in changes]
        assert not [m for s, m in inst.log if s != "OK"]
    finally:
        inst.close()


def test_switching_fmu(fmus3, example_spec):
    inst = _open(fmus3[2], event_mode=False)
    try:
        seen = []
        for k in range(103):
            seen.append(inst.fmu.getInt32(inst.refs(["sigma"]))[0])
            inst.fmu.doStep(0.1 * k, 0.1)
        assert seen == list(example_spec.experiment.sigma) + [example_spec.experiment.sigma[-1]] * 3
    finally:
        inst.close()


# --- an FMI 3.0 importer that is not ours: fmpy's simulate_fmu -------------------------------------

def _regulator_table(example_spec, K, seed):
    rng = np.random.default_rng(seed)
    sigma = np.repeat(rng.integers(1, 3, size=K // 5), 5)[:K]
    e = rng.standard_normal((K, 2))
    table = np.zeros(K, dtype=[("time", float), ("e[1]", float), ("e[2]", float), ("sigma", np.int32)])
    table["time"] = example_spec.sampling_time * np.arange(K)
    table["e[1]"], table["e[2]"], table["sigma"] = e[:, 0], e[:, 1], sigma
    return sigma, e, table


@pytest.mark.parametrize("use_event_mode", [False, True])
def test_fmpy_simulate_fmu_on_the_regulator(fmus3, example_spec, example_design, use_event_mode):
    """fmpy's simulate_fmu drives the regulator from a table of e and sigma.  Without Event Mode
    (eventModeUsed = false, fmpy's default) it records after each step, with the inputs of the previous
    sample held: a sample late at the switches.  With use_event_mode it enters Event Mode where sigma
    changes; its last row per time is the paper's semantics (u(k) = L_sigma(k) xr(k))."""
    from fmpy import simulate_fmu

    K = 30
    sigma, e, table = _regulator_table(example_spec, K, seed=3)
    rows = simulate_fmu(str(fmus3[1]), stop_time=(K - 1) * 0.1, output_interval=0.1, input=table,
                        output=["u[1]", "u[2]", "u[3]"], use_event_mode=use_event_mode)
    t = rows["time"]
    last = np.array([np.flatnonzero(np.isclose(t, 0.1 * k))[-1] for k in range(K)])
    got = np.column_stack([rows[f"u[{j}]"] for j in (1, 2, 3)])[last]
    d = example_design
    model = step_mode_open_loop(sigma, e, np.zeros(d.nr),
                                output=lambda i, xr, ek: d.L[i - 1] @ xr + d.K[i - 1] @ ek,
                                step=lambda i, xr, ek: d.N[i - 1] @ xr + d.M[i - 1] @ ek,
                                event_mode=use_event_mode)
    # the regulator alone, driven by a random e, is not stable: compare relative to the signal's size
    np.testing.assert_allclose(got, model, rtol=0, atol=TOL * max(1.0, np.abs(model).max()))
    other = step_mode_open_loop(sigma, e, np.zeros(d.nr),
                                output=lambda i, xr, ek: d.L[i - 1] @ xr + d.K[i - 1] @ ek,
                                step=lambda i, xr, ek: d.N[i - 1] @ xr + d.M[i - 1] @ ek,
                                event_mode=not use_event_mode)
    assert np.abs(got - other).max() > 1e-6  # the two semantics differ at the switches


def test_fmpy_simulate_fmu_on_the_plant_default_inputs(fmus3, example_spec):
    """simulate_fmu on the plant alone (u = 0, sigma = 1): the open-loop response, one row per sample."""
    from fmpy import simulate_fmu

    rows = simulate_fmu(str(fmus3[0]), output=["e[1]", "e[2]"])
    assert len(rows) == 101
    x, xg, _ = example_spec.initial_state()
    mo = example_spec.mode(1)
    expected = []
    for _ in range(101):
        expected.append(mo.Eg @ xg - mo.C @ x)
        x, xg = mo.A @ x + mo.D @ xg, mo.Ag @ xg
    np.testing.assert_allclose(np.column_stack([rows["e[1]"], rows["e[2]"]]), expected, rtol=0, atol=1e-9)


# --- command line ---------------------------------------------------------------------------------

def _swreg(*args):
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


def test_cli_reproduce_fmi3_and_simulate_couplings(tmp_path, example_spec, example_design):
    out = tmp_path / "out"
    r = _swreg("reproduce", "--fmi-version", "3", "--out", out)
    assert r.returncode == 0, r.stderr
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["fmi_version"] == "3.0" and summary["cosim_vs_numpy_max_deviation"] <= TOL
    from fmpy import read_model_description

    for name in ("plant.fmu", "regulator.fmu", "switching.fmu"):
        assert read_model_description(str(out / name)).fmiVersion == "3.0"
    r = _swreg("simulate", out / "plant.fmu", out / "regulator.fmu", "--coupling", "jacobi", "-o", tmp_path / "j.csv")
    assert r.returncode == 0, r.stderr
    from cosim.results import read_csv

    model = jacobi_transfer_model(example_spec, example_design, example_spec.experiment.sigma)
    assert read_csv(tmp_path / "j.csv").max_abs_difference(model) < TOL
    r = _swreg("export", out / "design.json", "--out", tmp_path / "x", "--fmi-version", "3", "--backend", "pythonfmu")
    assert r.returncode == 2 and "native backend only" in r.stderr


# --- other tools ------------------------------------------------------------------------------------

def test_fmutool_reports_fmi3_compliance(fmus3):
    tool = shutil.which("fmutool") or str(Path(sys.executable).parent / "fmutool")
    if not Path(tool).exists() and shutil.which(tool) is None:
        pytest.skip("needs fmutool (fmu-manipulation-toolbox)")
    for path in fmus3:
        r = subprocess.run([tool, "-input", str(path), "-check"], capture_output=True, text=True, timeout=300)
        out = r.stdout + r.stderr
        assert r.returncode == 0, out
        assert "seems to be compliant with FMI-3.0" in out and "No semantic error" in out, out


@pytest.mark.libcosim
def test_libcosim_refuses_fmi3_fmus_instead_of_crashing(fmus3):
    """libcosimpy 0.0.6 cannot load FMI 3.0 FMUs ("Unsupported FMI version") and then dereferences the
    missing slave; swreg's engine refuses them with a one-line error first."""
    from cosim.interop.libcosim import run_fmus_libcosim

    with pytest.raises(SimulationError, match="libcosim runs FMI 1.0 and 2.0 FMUs only"):
        run_fmus_libcosim(*fmus3, 10, 0.1, 2, 3)


def test_event_mode_state_cannot_go_to_a_step_mode_only_instance(fmus3):
    a, b = _open(fmus3[1], "a"), _open(fmus3[1], "b", event_mode=False)
    try:
        state = a.fmu.getFMUState()  # taken in Event Mode
        assert fmi_status(b.fmu.setFMUState, state) == 3
        assert logged(b, "ERROR", "eventModeUsed = false")
        a.fmu.freeFMUState(state)
    finally:
        a.close()
        b.close()


def test_c_host_in_event_mode_equals_numpy(tmp_path, fmus3, example_spec, example_design, c_compiler):
    """cosim/host/swreg_fmi3_host.c: dlopen, the FMI 3.0 C API, Event Mode at every sample; no Python."""
    from cosim.interop.c_host import HOST3_SOURCE, write_host_config

    exe = tmp_path / "swreg_fmi3_host"
    subprocess.run([*c_compiler, "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(exe), str(HOST3_SOURCE), "-ldl"],
                   check=True, capture_output=True, text=True, timeout=300)
    rng = np.random.default_rng(9)
    sigma = rng.integers(1, 3, size=80)
    cfg = write_host_config(fmus3[0], fmus3[1], sigma, tmp_path)
    r = subprocess.run([str(exe), str(cfg)], capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"},
                       timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    rows = np.array([[float(v) for v in line.split()] for line in r.stdout.strip().splitlines()])
    assert rows.shape == (80, 3) and list(rows[:, 0]) == list(range(80))
    ref = simulate_closed_loop(example_spec, example_design, sigma)
    np.testing.assert_allclose(rows[:, 1:], ref.e, rtol=0, atol=TOL)


def test_fuzz_short_under_sanitizers(fmus2, fmus3, tmp_path):
    """benchmarks/fuzz_fmu.py, short (about 1e4 calls): the FMUs' sources under ASan and UBSan, random calls and
    mutated serialized states; no crash, no sanitizer report, no fmi*Fatal."""
    script = Path(__file__).parents[2] / "benchmarks" / "fuzz_fmu.py"
    fmus = [fmus2[0], fmus3[1], fmus3[2]]
    r = subprocess.run([sys.executable, str(script), "--calls", "10000", "--seeds", "1"] +
                       [f"--fmu={p}" for p in fmus], capture_output=True, text=True, timeout=600)
    if r.returncode == 77:
        pytest.skip("the C compiler has no sanitizer runtimes")
    assert r.returncode == 0, r.stdout + r.stderr
    total = r.stdout.strip().splitlines()[-1].split()
    assert total[0] == "total" and int(total[1]) >= 9999 and total[2:] == ["0", "0", "0"], r.stdout
