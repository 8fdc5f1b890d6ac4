"""The plant and regulator FMUs: validity, semantics, faults, several instances, self-containment."""

import json
import os
import shutil
import subprocess
import sys
import textwrap
import venv
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from helpers.fmi import fmi_status, logged
from cosim import simulate_closed_loop
from cosim.master import FMUInstance, cosimulate
from cosim.master import FMI3Instance as FMU3Instance
from plant_fmu import FMUError, SimulationError
from plant_fmu.models.plant import build_plant_fmu
from plant_fmu.models.switching import build_switching_fmu
from regulator_fmu.models.regulator import build_regulator_fmu


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, example_spec, example_design, backend):
    d = tmp_path_factory.mktemp(f"fmus_{backend}")
    plant = build_plant_fmu(example_spec, d / "plant.fmu", backend=backend)
    reg = build_regulator_fmu(example_design, d / "regulator.fmu", backend=backend)
    return plant, reg




def test_model_description(fmus):
    from fmpy import read_model_description

    md = read_model_description(str(fmus[0]))
    names = [v.name for v in md.modelVariables]
    assert names[:4] == ["u[1]", "u[2]", "u[3]", "sigma"]
    assert {"e[1]", "e[2]", "y[1]", "r[2]", "x0[6]", "xg0[4]", "Ts"} <= set(names)
    assert all(v.description for v in md.modelVariables)
    sigma = next(v for v in md.modelVariables if v.name == "sigma")
    assert sigma.type == "Integer" and sigma.variability == "discrete"
    assert float(md.defaultExperiment.stepSize) == 0.1 and float(md.defaultExperiment.stopTime) == pytest.approx(10.0)
    deps = {o.variable.name: [d.name for d in o.dependencies] for o in md.outputs}
    assert deps["e[1]"] == ["sigma"]  # no feedthrough from u
    md_r = read_model_description(str(fmus[1]))
    deps = {o.variable.name: [d.name for d in o.dependencies] for o in md_r.outputs}
    assert deps["u[1]"] == ["sigma"]  # K = 0: u depends on the state and sigma only


def test_refuses_to_overwrite(fmus, example_spec):
    before = fmus[0].read_bytes()
    with pytest.raises(FMUError, match="exists already"):
        build_plant_fmu(example_spec, fmus[0])
    assert fmus[0].read_bytes() == before


def _initialized(path, name="x"):
    return FMUInstance(path, name).open().initialize()


def test_master_interface_errors(tmp_path, fmus):
    with pytest.raises(FMUError, match="does not exist"):
        cosimulate(tmp_path / "none.fmu", fmus[1], [1])
    with pytest.raises(SimulationError, match="does not have the plant interface"):
        cosimulate(fmus[1], fmus[0], [1])


# --- one suite for FMI 2.0 and 3.0 and both backends: the step, sigma and FMU-state semantics --------------

#: (FMI version, backend) of every FMU flavour; pythonfmu writes FMI 2.0 only, so there is no (3, "pythonfmu")
KINDS = [(2, "native"), (2, "pythonfmu"), (3, "native")]


@dataclass(frozen=True)
class Kind:
    """One FMU flavour and the statuses its backend can give (pythonfmu: a step is OK or Discard, a set OK)."""

    version: int
    backend: str
    plant: Path
    reg: Path
    switching: Path

    @property
    def refused_step(self):
        return 3 if self.backend == "native" else 2

    @property
    def refused_set(self):
        return 3 if self.backend == "native" else 0


@pytest.fixture(scope="module", params=KINDS, ids=lambda k: f"fmi{k[0]}-{k[1]}")
def kind(request, tmp_path_factory, example_spec, example_design):
    version, backend = request.param
    if backend == "native":
        from plant_fmu.fmi.native import find_compiler

        try:
            find_compiler()
        except FMUError:
            pytest.skip("the native backend needs a C compiler")
    d = tmp_path_factory.mktemp(f"kind_{version}_{backend}")
    opts = {"backend": backend, "fmi_version": version}
    return Kind(version, backend, build_plant_fmu(example_spec, d / "plant.fmu", **opts),
                build_regulator_fmu(example_design, d / "regulator.fmu", **opts),
                build_switching_fmu(example_spec.experiment.sigma, example_spec.sampling_time, d / "switching.fmu",
                                    example_spec.n_modes, **opts))


class Driver:
    """One initialized instance of an FMU of any flavour, with the verbs the tests need (statuses, not raises)."""

    def __init__(self, kind, path, name="x", event_mode=False, parameters=None, integers=None):
        self.kind, self.v3 = kind, kind.version == 3
        self.event_mode = self.v3 and event_mode
        if self.v3:
            self.inst = FMU3Instance(Path(path), name).open(event_mode=event_mode)
        else:
            self.inst = FMUInstance(path, name).open()
        f = self.fmu = self.inst.fmu
        self._set_int, self._get_int = (f.setInt32, f.getInt32) if self.v3 else (f.setInteger, f.getInteger)
        self._set_real, self._get_real = (f.setFloat64, f.getFloat64) if self.v3 else (f.setReal, f.getReal)
        self.inst.enter_initialization(0.0, parameters)
        self.init_status = self.set_int(list(integers), list(integers.values())) if integers else 0
        self.inst.exit_initialization()

    def set_int(self, names, values):
        return fmi_status(self._set_int, self.inst.refs(names), values)

    def set_real(self, names, values):
        return fmi_status(self._set_real, self.inst.refs(names), values)

    def get_int(self, names):
        return self._get_int(self.inst.refs(names))

    def get_real(self, names):
        return self._get_real(self.inst.refs(names))

    def step(self, t, h):
        return fmi_status(self.fmu.doStep, t, h)

    def raw_step(self, t, h):
        """The status of one doStep, whatever it is (fmpy raises only above Warning)."""
        from ctypes import byref, c_bool, c_double, c_int

        if not self.v3:
            return self.fmu.dll.fmi2DoStep(self.fmu.component, c_double(t), c_double(h), c_int(1))
        flags, last = [c_bool() for _ in range(3)], c_double()
        return self.fmu.dll.fmi3DoStep(self.fmu.component, c_double(t), c_double(h), c_bool(True),
                                       *(byref(b) for b in flags), byref(last))

    def enter_step_mode(self):
        if self.event_mode:
            self.fmu.enterStepMode()

    def get_state(self):
        return self.fmu.getFMUState() if self.v3 else self.fmu.getFMUstate()

    def set_state(self, state):
        return fmi_status(self.fmu.setFMUState if self.v3 else self.fmu.setFMUstate, state)

    def free_state(self, state):
        (self.fmu.freeFMUState if self.v3 else self.fmu.freeFMUstate)(state)

    def serialize(self, state):
        return bytes((self.fmu.serializeFMUState if self.v3 else self.fmu.serializeFMUstate)(state))

    def deserialize(self, blob):
        """``(status, state)``"""
        try:
            return 0, (self.fmu.deserializeFMUState if self.v3 else self.fmu.deSerializeFMUstate)(blob)
        except Exception as exc:  # noqa: BLE001 - FMICallException, with its status
            return getattr(exc, "status", -1), None

    def reset_and_initialize(self):
        self.fmu.reset()
        if self.v3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def logged(self, status, text):
        return logged(self.inst, status, text)

    def close(self):
        self.inst.close()


@pytest.fixture
def drive(kind):
    """``drive(which, **kw)``: a :class:`Driver` of the plant (0), regulator (1) or switching FMU (2); closed after."""
    opened = []

    def make(which, **kw):
        opened.append(Driver(kind, (kind.plant, kind.reg, kind.switching)[which], **kw))
        return opened[-1]

    yield make
    for d in opened:
        d.close()


def test_fmpy_validate_finds_no_problems(kind):
    from fmpy.validation import validate_fmu

    for path in (kind.plant, kind.reg, kind.switching):
        assert validate_fmu(str(path)) == []


def test_cosimulation_equals_numpy(kind, example_spec, example_design):
    """The master's exact loop (FMI 3.0: in Event Mode) reproduces the numpy loop."""
    res = cosimulate(kind.plant, kind.reg, example_spec.experiment.sigma)
    ref = simulate_closed_loop(example_spec, example_design)
    assert len(res) == 100 and res.time[-1] == pytest.approx(9.9, abs=1e-12)
    assert res.max_abs_difference(ref) < 1e-12
    assert np.abs(res.e[-1]).max() < 1e-6


def test_cosimulation_random_signal_and_states(kind, example_spec, example_design):
    rng = np.random.default_rng(7 + kind.version)
    sigma = rng.integers(1, 3, size=150)
    x0, xg0, xr0 = rng.standard_normal(6), rng.standard_normal(4), rng.standard_normal(10)
    res = cosimulate(kind.plant, kind.reg, sigma, x0=x0, xg0=xg0, xr0=xr0)
    ref = simulate_closed_loop(example_spec, example_design, sigma, x0, xg0, xr0)
    assert res.max_abs_difference(ref) < 1e-12


def test_native_binary_is_portable_and_sources_are_pedantic_clean(kind, tmp_path):
    """The binary needs libc (and libm) only and exports only FMI functions; every C file of sources/ (what
    native.py compiles) builds again under -Wpedantic -Werror."""
    if kind.backend != "native":
        pytest.skip("native backend only")
    import zipfile

    from plant_fmu.fmi.native import compile_flags, find_compiler

    nm, readelf = shutil.which("nm"), shutil.which("readelf")
    platform = "linux64" if kind.version == 2 else "x86_64-linux"
    for path in (kind.plant, kind.reg, kind.switching):
        src = tmp_path / path.stem
        with zipfile.ZipFile(path) as z:
            z.extractall(src)
        listed = {e.get("name") for e in ET.parse(src / "sources" / "buildDescription.xml").iter("SourceFile")}
        assert listed == {p.name for p in (src / "sources").glob("*.c")} >= {"swreg_instance.c", "model_data.c"}
        files = sorted(str(f) for f in (src / "sources").glob("*.c"))
        r = subprocess.run(find_compiler() + compile_flags() + ["-Wpedantic", "-Werror", "-I", str(src / "sources"),
                                                                "-o", str(tmp_path / "x.so")] + files + ["-lm"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        if not nm or not readelf:
            continue
        so = next((src / "binaries" / platform).glob("*.so"))
        undefined = subprocess.run([nm, "-D", "--undefined-only", str(so)], capture_output=True, text=True,
                                   check=True).stdout
        assert "Py" not in undefined and "python" not in undefined.lower()
        needed = [line.split("[")[1].rstrip("]") for line in subprocess.run(
            [readelf, "-d", str(so)], capture_output=True, text=True, check=True).stdout.splitlines()
            if "(NEEDED)" in line]
        assert set(needed) <= {"libc.so.6", "libm.so.6"}, needed
        defined = subprocess.run([nm, "-D", "--defined-only", str(so)], capture_output=True, text=True,
                                 check=True).stdout.split()
        assert f"fmi{kind.version}DoStep" in defined
        assert not [s for s in defined if s.startswith(("swreg_", "model_"))]  # the core and the model are hidden


BAD_STEPS = [0.15, 0.0, -0.1, float("nan"), float("inf"), -float("inf"), 1e300, (1e7 + 1) * 0.1, (1e12 - 1) * 0.1]


@pytest.mark.parametrize("h", BAD_STEPS)
@pytest.mark.parametrize("which", [0, 1])
def test_a_step_that_can_never_succeed_is_an_error(kind, drive, which, h):
    """FMI 2.0.5 fmi2DoStep: Error when the step "could not be carried out at all" (FMI 3.0.2: an illegal argument
    is fmi3Error), so that fmpy and fmusim stop; logged; the instance stays usable."""
    d = drive(which)
    for _ in range(3):
        assert d.step(0.0, h) == kind.refused_step
    assert d.logged("ERROR", "step refused")
    if 1e6 < h < 1e200:
        assert d.logged("ERROR", "more than the 10000000 samples one step may advance")
    assert d.step(0.0, 0.1) == 0
    assert d.get_real(["Ts"]) == [0.1]


@pytest.mark.parametrize("which", [0, 1])
def test_a_sliver_that_ends_on_the_grid_is_an_ok_no_op(kind, drive, which, example_spec):
    """A master that adds 0.1 a hundred times asks for a last step of about 2e-14 s: an OK no-op, and the run
    equals the one of a master that computes t = k h, bit for bit."""
    out = "e[1]" if which == 0 else "u[1]"
    a, b = drive(which, name="a"), drive(which, name="b")
    t, got, want = 0.0, [], []
    for k in range(100):
        assert a.step(t, 0.1) == 0 and b.step(0.1 * k, 0.1) == 0
        t += 0.1
        got.append(a.get_real([out]))
        want.append(b.get_real([out]))
    assert 0 < 10.0 - t < 1e-13
    assert a.step(t, 10.0 - t) == 0 and a.get_real([out]) == got[-1]  # nothing computed
    assert a.step(10.0, 0.1) == 0 and b.step(10.0, 0.1) == 0  # and the master ends on the grid
    assert got + [a.get_real([out])] == want + [b.get_real([out])]
    assert not [m for s, m in a.inst.log if s != "OK"]


def _loop_at(drivers, h, n_steps):
    """A Jacobi master at a fixed step ``h`` (``t = n h``) over switching, plant and regulator: at each communication
    point sigma, then e, then u move; returns ``[(t, e, u)]`` after each exchange."""
    sw, p, r = drivers
    rows = []
    for n in range(n_steps + 1):
        t = n * h
        sigma = sw.get_int(["sigma"])
        assert p.set_int(["sigma"], sigma) == 0 and r.set_int(["sigma"], sigma) == 0
        e = p.get_real(["e[1]", "e[2]"])
        assert r.set_real(["e[1]", "e[2]"], e) == 0
        u = r.get_real(["u[1]", "u[2]", "u[3]"])
        assert p.set_real(["u[1]", "u[2]", "u[3]"], u) == 0
        rows.append((t, e, u))
        if n < n_steps:
            assert [d.step(t, h) for d in drivers] == [0, 0, 0], t
    return rows


@pytest.mark.parametrize("h", [0.01, 0.03, 0.1])
def test_steps_between_samples_run_the_sampled_loop_exactly(kind, drive, example_spec, example_design, h):
    """With steps_between_samples = 1 (what system.ssp sets) a master stepping at 0.01 s or 0.03 s, which never
    or rarely lands on the grid, runs the loop of the numpy simulation: at every communication point the outputs
    are those of the last sample instant at or before it, to 1e-12, and no line is logged."""
    drivers = [drive(w, name=f"w{w}", integers={"steps_between_samples": 1}) for w in (2, 0, 1)]
    assert [d.init_status for d in drivers] == [0, 0, 0]
    n_steps = int(round(9.9 / h))
    rows = _loop_at(drivers, h, n_steps)
    ref = simulate_closed_loop(example_spec, example_design)
    for t, e, u in rows:
        k = int(np.floor(t / 0.1 + 1e-9))
        np.testing.assert_allclose(e, ref.e[k], rtol=0, atol=1e-12, err_msg=f"e at t = {t}")
        np.testing.assert_allclose(u, ref.u[k], rtol=0, atol=1e-12, err_msg=f"u at t = {t}")
    assert int(np.floor(rows[-1][0] / 0.1 + 1e-9)) == 99
    assert not [m for d in drivers for s, m in d.inst.log if s != "OK"]


@pytest.mark.parametrize("which", [0, 1, 2])
def test_steps_between_samples_default_refuses_and_bad_values_are_refused(kind, drive, which):
    """The FMUs on their own keep 0: a step off the grid is refused, with the message naming the parameter; a value
    other than 0 or 1 is refused at the set with a log line (pythonfmu: logged, the value ignored)."""
    d = drive(which)
    assert d.get_int(["steps_between_samples"]) == [0]
    assert d.step(0.0, 0.05) == kind.refused_step
    assert d.logged("ERROR", "only with the parameter steps_between_samples = 1")
    bad = drive(which, name="bad", integers={"steps_between_samples": 2})
    assert bad.init_status == kind.refused_set
    assert bad.logged("ERROR", "steps_between_samples = 2 is neither 0")
    assert bad.get_int(["steps_between_samples"]) == [0]


@pytest.mark.parametrize("which", [0, 1])
def test_steps_between_samples_still_check_the_start_and_the_regulator_still_warns(kind, drive, which):
    """Between samples a step must still start in the FMU's current sample interval; a step over two samples
    still makes the regulator warn (once)."""
    d = drive(which, integers={"steps_between_samples": 1})
    assert d.step(0.0, 0.05) == 0 and d.step(0.05, 0.07) == 0  # to 0.12: sample 1 reached
    assert d.step(0.25, 0.01) == kind.refused_step  # sample 2, but the FMU is at sample 1
    assert d.logged("ERROR", "up to the next sample")
    d.enter_step_mode()
    status = d.raw_step(0.12, 0.2)  # to 0.32: samples 2 and 3
    warning = 1 if kind.backend == "native" and which == 1 else 0
    assert status == warning
    assert bool([m for s, m in d.inst.log if s == "WARNING" and "a step of 2 samples" in m]) == (which == 1)


def test_multi_sample_steps_plant_exact_regulator_warns_once(kind, drive, example_spec):
    """One step of 3 Ts = three samples with u and sigma held (exact for the sampled plant, no message); a
    regulator stepped at k Ts, k >= 2, answers with a warning and logs once what it does."""
    p = drive(0)
    u = [0.3, -0.2, 0.1]
    p.enter_step_mode()
    assert p.set_real(["u[1]", "u[2]", "u[3]"], u) == 0 and p.set_int(["sigma"], [2]) == 0
    assert p.raw_step(0.0, 0.3) == 0
    mo = example_spec.mode(2)
    x, xg = example_spec.initial_state()[:2]
    for _ in range(3):
        x, xg = mo.A @ x + mo.B @ np.array(u), mo.Ag @ xg
    np.testing.assert_allclose(p.get_real(["e[1]", "e[2]"]), mo.Eg @ xg - mo.C @ x, rtol=0, atol=1e-13)
    assert not [m for s, m in p.inst.log if s != "OK"]
    r = drive(1)
    r.enter_step_mode()
    warning = 1 if kind.backend == "native" else 0  # pythonfmu gives a step OK or Discard only
    assert [r.raw_step(0.2 * k, 0.2) for k in range(3)] == [warning] * 3
    notes = [m for s, m in r.inst.log if s == "WARNING"]
    assert len(notes) == 1 and "a step of 2 samples" in notes[0] and "another controller than the certified" in \
        notes[0]


@pytest.mark.parametrize("which", [0, 1])
def test_sigma_outside_the_modes(kind, drive, which):
    """sigma = 9 (outside 0..N) is refused where the backend can refuse a set; sigma = 0 with sigma_when_unset
    off names no mode: the outputs read 0 (finite) with a warning, and the step is refused.  FMI 3.0: in Event
    Mode, where inputs are set and outputs read."""
    d = drive(which, event_mode=kind.version == 3)
    outs = ["e[1]", "e[2]", "y[1]"] if which == 0 else ["u[1]", "u[2]", "u[3]"]
    before = d.get_real(outs)
    assert d.set_int(["sigma"], [9]) == kind.refused_set
    assert d.logged("ERROR", "sigma = 9 is outside 0..2")
    if kind.backend == "native":
        assert d.get_int(["sigma"]) == [1] and d.get_real(outs) == before
    assert d.set_int(["sigma"], [0]) == 0
    assert d.get_real(outs) == [0.0] * 3
    assert d.logged("WARNING", "no mode is in force")
    d.enter_step_mode()
    assert d.step(0.0, 0.1) == kind.refused_step
    assert d.logged("ERROR", "step refused")
    assert d.set_int(["sigma"], [1]) == 0 and d.step(0.0, 0.1) == 0
    assert np.all(np.isfinite(d.get_real(outs)))


@pytest.mark.parametrize("which,var", [(0, "u[2]"), (1, "e[1]")])
def test_a_nan_input_refuses_the_step(kind, drive, which, var):
    d = drive(which)
    d.set_real([var], [float("nan")])
    assert d.step(0.0, 0.1) == kind.refused_step
    assert d.logged("ERROR", f"non-finite input {var} = nan")
    d.set_real([var], [0.0])
    assert d.step(0.0, 0.1) == 0


def test_master_reports_fmu_messages(kind):
    with pytest.raises(SimulationError, match=r"at sample 2.*sigma = 3 is outside 0\.\.2"):
        cosimulate(kind.plant, kind.reg, [1, 1, 3, 1])


def test_reset_and_state(kind, drive):
    d = drive(0)
    d.enter_step_mode()
    e_ref = ["e[1]", "e[2]"]
    d.set_real(["u[1]"], [0.5])
    for k in range(5):
        d.step(0.1 * k, 0.1)
    state = d.get_state()
    blob = d.serialize(state)
    later = []
    for k in range(5, 9):
        d.step(0.1 * k, 0.1)
        later.append(d.get_real(e_ref))
    assert d.set_state(state) == 0
    again = []
    for k in range(5, 9):
        d.step(0.1 * k, 0.1)
        again.append(d.get_real(e_ref))
    assert again == later
    status, restored = d.deserialize(blob)
    assert status == 0 and d.set_state(restored) == 0
    d.step(0.5, 0.1)
    assert d.get_real(e_ref) == later[0]
    d.free_state(state)
    d.free_state(restored)
    d.reset_and_initialize()
    assert d.get_real(e_ref) == [1.0, -0.5]


HEADER = 80  # magic, size, GUID[64], checksum: then the payload (the model's values, its state, the counter)


def _forged(blob, offset, value, fmt="<d"):
    """``blob`` with the payload field at ``offset`` replaced and the checksum made valid again."""
    import struct

    raw = bytearray(blob)
    struct.pack_into(fmt, raw, offset, value)
    h = 14695981039346656037
    for byte in raw[HEADER:]:
        h = ((h ^ byte) * 1099511628211) % 2 ** 64
    struct.pack_into("<Q", raw, HEADER - 8, h)
    return bytes(raw)


@pytest.mark.parametrize("which", [0, 1, 2])
def test_corrupt_serialized_states_are_refused(kind, drive, which):
    """A checksum covers the payload, and every field of a deserialized state passes the checks of a set or of
    the initialization; anything else is an Error with a log line, the instance unchanged and usable (before:
    switching.fmu indexed outside its table, the plant answered NaN, NaN sigmas were cast to int)."""
    if kind.backend != "native":
        pytest.skip("pythonfmu serializes its own Python state (pickle); its checks are not swreg's")
    d = drive(which)
    from fmpy import read_model_description

    md = read_model_description(str(d.inst.path))
    n_vars = len(md.modelVariables) - (1 if d.v3 else 0)
    index = {v.name: v.valueReference - (2 if d.v3 else 0) for v in md.modelVariables if v.name != "time"}
    for k in range(3):
        d.step(0.1 * k, 0.1)
    out = "sigma" if which == 2 else ("e[1]" if which == 0 else "u[1]")
    read = d.get_int if which == 2 else d.get_real
    before = read([out])
    state = d.get_state()
    blob = d.serialize(state)
    flipped = bytearray(blob)
    flipped[HEADER + 3] ^= 0x10
    n_state = (len(blob) - HEADER) // 8  # an upper bound is enough to find the counter: it follows v and s
    samples_at = HEADER + 8 * (n_vars + {0: 10, 1: 10, 2: 1}[which])
    bad = [(bytes(flipped), "checksum mismatch"), (blob[:-1], "bytes, not"),
           (_forged(blob, samples_at, -5, "<q"), "sample counter"),
           (_forged(blob, samples_at, 2 ** 62, "<q"), "sample counter"),
           (_forged(blob, HEADER + 8 * n_vars, float("nan")), "internal state is not finite")]
    if which != 2:
        sigma_at = HEADER + 8 * index["sigma"]
        bad += [(_forged(blob, sigma_at, v), "outside 0..2") for v in (float("nan"), 1e300, 9.0, -1.0)]
        bad += [(_forged(blob, sigma_at, 1.5), "not an Integer value"),
                (_forged(blob, HEADER + 8 * index["sigma_when_unset"], 7.0), "sigma_when_unset = 7")]
    assert n_state > n_vars
    for corrupt, why in bad:
        status, got = d.deserialize(corrupt)
        assert status == 3 and got is None, why
        assert d.logged("ERROR", why), why
    assert read([out]) == before
    d.step(0.3, 0.1)
    status, good = d.deserialize(blob)
    assert status == 0 and d.set_state(good) == 0 and read([out]) == before
    d.free_state(good)
    d.free_state(state)


def test_fmpy_simulate_stops_at_once_on_a_step_it_cannot_take(kind, tmp_path):
    """fmpy simulate with an output interval that is not a multiple of Ts stops at its first step with the FMU's
    message (it retried the same step forever on fmi2Discard)."""
    if kind.backend != "native":
        pytest.skip("pythonfmu answers a refused step with fmi2Discard only, which fmpy retries")
    # FMI 3.0 logs only with logging on (fmpy's --debug-logging); FMI 2.0 logs errors always
    r = subprocess.run([sys.executable, "-m", "fmpy", "simulate", str(kind.plant), "--output-interval", "0.05",
                        "--output-file", str(tmp_path / "o.csv")] + (["--debug-logging"] if kind.version == 3 else []),
                       capture_output=True, text=True, timeout=120)
    out = r.stdout + r.stderr
    assert r.returncode != 0 and "is not a positive multiple of the sampling time Ts = 0.1 s" in out
    assert out.count("step refused") == 1


@pytest.mark.fmusim
def test_fmusim_stops_at_once_on_a_step_it_cannot_take_and_runs_a_valid_one(kind, tmp_path):
    """fmusim (Reference-FMUs) with an output interval of 0.05 s stops at its first step with the FMU's message
    and an error code (it retried fmi2Discard forever); at 0.1 s it runs to 10 s."""
    if kind.backend != "native":
        pytest.skip("pythonfmu answers a refused step with fmi2Discard only, which fmusim retries")
    exe = shutil.which("fmusim")
    for fmu in (kind.plant, kind.reg, kind.switching):
        r = subprocess.run([exe, "--logging-on", "--output-interval", "0.05", "--output-file", str(tmp_path / "o.csv"),
                            str(fmu)], capture_output=True, text=True, timeout=60)
        out = r.stdout + r.stderr
        assert r.returncode != 0 and "is not a positive multiple of the sampling time Ts = 0.1 s" in out, out
        assert out.count("step refused") == 1, out
        r = subprocess.run([exe, "--output-interval", "0.1", "--stop-time", "10", "--output-file",
                            str(tmp_path / "o.csv"), str(fmu)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stdout + r.stderr
        assert len((tmp_path / "o.csv").read_text().splitlines()) == 102  # the header and t = 0, 0.1, ..., 10


def test_two_plants_two_regulators_in_one_process(tmp_path, example_spec, example_design):
    """Independent instances, also of a second, different plant loaded in the same process."""
    from helpers.systems import random_solvable_spec
    from regulator_fmu import synthesize

    other = random_solvable_spec(4, 2, 1, 3, seed=3)
    other_design = synthesize(other)
    reg2 = build_regulator_fmu(other_design, tmp_path / "reg2.fmu")  # regulator first: order does not matter
    plant2 = build_plant_fmu(other, tmp_path / "plant2.fmu")
    plant1 = build_plant_fmu(example_spec, tmp_path / "plant1.fmu")
    reg1 = build_regulator_fmu(example_design, tmp_path / "reg1.fmu")
    rng = np.random.default_rng(1)
    runs = []
    for spec, design, plant, reg in ((example_spec, example_design, plant1, reg1),
                                     (other, other_design, plant2, reg2),
                                     (example_spec, example_design, plant1, reg1)):
        x0 = rng.standard_normal(spec.n)
        runs.append((spec, design, plant, reg, x0, rng.integers(1, spec.n_modes + 1, size=40)))
    # all six instances alive at once, stepped in an interleaved order
    insts = []
    try:
        for _, _, plant, reg, x0, _ in runs:
            r = _initialized(reg, f"r{len(insts)}")
            p = FMUInstance(plant, f"p{len(insts)}").open().initialize(
                0.0, {f"x0[{j + 1}]": v for j, v in enumerate(x0)})
            insts.append((p, r))
        outs = [[] for _ in runs]
        for k in range(40):
            for idx, ((spec, _, _, _, _, sigma), (p, r)) in enumerate(zip(runs, insts)):
                s = [int(sigma[k])]
                p.fmu.setInteger(p.refs(["sigma"]), s)
                r.fmu.setInteger(r.refs(["sigma"]), s)
                e = p.fmu.getReal(p.refs([f"e[{j + 1}]" for j in range(spec.p)]))
                r.fmu.setReal(r.refs([f"e[{j + 1}]" for j in range(spec.p)]), e)
                u = r.fmu.getReal(r.refs([f"u[{j + 1}]" for j in range(spec.m)]))
                p.fmu.setReal(p.refs([f"u[{j + 1}]" for j in range(spec.m)]), u)
                outs[idx].append(e)
                p.fmu.doStep(0.1 * k, 0.1)
                r.fmu.doStep(0.1 * k, 0.1)
    finally:
        for p, r in insts:
            p.close()
            r.close()
    for (spec, design, _, _, x0, sigma), got in zip(runs, outs):
        ref = simulate_closed_loop(spec, design, sigma, x0=x0)
        np.testing.assert_allclose(np.array(got), ref.e, rtol=0, atol=1e-12)


def test_fmpy_simulate_cli(fmus, tmp_path):
    r = subprocess.run([sys.executable, "-m", "fmpy", "simulate", str(fmus[0]), "--output-file",
                        str(tmp_path / "out.csv")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rows = (tmp_path / "out.csv").read_text().strip().splitlines()
    assert rows[0].startswith('"time","e[1]"') and len(rows) == 102  # header + t = 0 .. 10 s


ISOLATED = textwrap.dedent("""
    import importlib.util, json, sys
    for name in ("plant_fmu", "regulator_fmu", "cosim", "pythonfmu", "scipy", "cvxpy"):
        assert importlib.util.find_spec(name) is None, name + " must not be importable here"
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    def open_fmu(path, name):
        md = read_model_description(path)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        return f, vr

    sigma = json.loads(sys.argv[1])
    plant, pv = open_fmu("plant.fmu", "plant")
    reg, rv = open_fmu("regulator.fmu", "regulator")
    errors = []
    for k, s in enumerate(sigma):
        plant.setInteger([pv["sigma"]], [s])
        reg.setInteger([rv["sigma"]], [s])
        e = plant.getReal([pv["e[1]"], pv["e[2]"]])
        reg.setReal([rv["e[1]"], rv["e[2]"]], e)
        u = reg.getReal([rv["u[1]"], rv["u[2]"], rv["u[3]"]])
        plant.setReal([pv["u[1]"], pv["u[2]"], pv["u[3]"]], u)
        errors.append(e)
        plant.doStep(0.1 * k, 0.1)
        reg.doStep(0.1 * k, 0.1)
    for f in (plant, reg):
        f.terminate()
        f.freeInstance()
    print(json.dumps(errors), flush=True)
    if sys.argv[2] == "pythonfmu":
        # pythonfmu's C++ layer has a rare heap corruption at interpreter shutdown ("corrupted double-linked
        # list", seen once in about a hundred runs; issue 7): not what this test checks, so leave without it
        import os
        os._exit(0)
""")


def test_fmus_are_self_contained(tmp_path, fmus, example_spec, example_design, backend):
    """The FMUs copied to an empty folder, stepped in a fresh venv with only fmpy and numpy."""
    import fmpy
    import numpy

    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False, system_site_packages=False).create(env_dir)
    python = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    host = Path(numpy.__file__).resolve().parents[1]
    import attr
    import lxml

    for mod in (numpy, fmpy, lxml, attr):  # fmpy with its own dependencies, nothing else
        src = Path(mod.__file__).resolve().parent
        os.symlink(src, site / src.name)
    for extra in ("numpy.libs", "attrs"):
        if (host / extra).exists():
            os.symlink(host / extra, site / extra)
    work = tmp_path / "empty"
    work.mkdir()
    for path in fmus:
        shutil.copy2(path, work / path.name)
    sigma = example_spec.experiment.sigma.tolist()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    r = subprocess.run([str(python), "-I", "-c", ISOLATED, json.dumps(sigma), backend], cwd=work, capture_output=True,
                       text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    got = np.array(json.loads(r.stdout.strip().splitlines()[-1]))
    ref = simulate_closed_loop(example_spec, example_design)
    np.testing.assert_allclose(got, ref.e, rtol=0, atol=1e-12)


# --- faults of the FMI calling sequence and of parameters: logged, answered, never fatal -------------

#: what a refused set returns: the native FMUs answer fmi2Error; pythonfmu cannot return a status from a
#: Python setter (an exception would be fmi2Fatal), so its slaves log the error and ignore the value
REFUSED_SET = {"native": 3, "pythonfmu": 0}


@pytest.mark.parametrize("which", [0, 1])
def test_fault_step_before_initialization_and_after_terminate(fmus, which, backend):
    inst = FMUInstance(fmus[which], "early").open()
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        assert fmi_status(inst.fmu.doStep, 0.0, 0.1) >= 2
        assert any(s in ("ERROR", "DISCARD") and "fmi2ExitInitializationMode" in m for s, m in inst.log)
        inst.fmu.enterInitializationMode()
        inst.fmu.exitInitializationMode()
        inst.fmu.doStep(0.0, 0.1)
        inst.fmu.terminate()
        inst.log.clear()
        assert fmi_status(inst.fmu.doStep, 0.1, 0.1) in ((3,) if backend == "native" else (2, 3))
        assert any(s in ("ERROR", "DISCARD") and "fmi2Terminate" in m for s, m in inst.log)
    finally:
        inst.close()


@pytest.mark.parametrize("which,var", [(0, "Ts"), (0, "e[1]"), (1, "Ts"), (1, "u[2]")])
def test_fault_set_of_a_variable_that_is_not_settable(fmus, which, var, backend):
    inst = _initialized(fmus[which])
    try:
        before = inst.fmu.getReal(inst.refs([var]))
        assert fmi_status(inst.fmu.setReal, inst.refs([var]), [0.5]) == REFUSED_SET[backend]
        assert logged(inst, "ERROR", f"{var} is ")
        assert inst.fmu.getReal(inst.refs([var])) == before
        inst.fmu.doStep(0.0, 0.1)
    finally:
        inst.close()


@pytest.mark.parametrize("which,var", [(0, "x0[2]"), (0, "xg0[1]"), (1, "xr0[3]")])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_fault_non_finite_initial_state(fmus, which, var, bad, backend):
    inst = FMUInstance(fmus[which], "nan0").open()
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        assert fmi_status(inst.fmu.setReal, inst.refs([var]), [bad]) == REFUSED_SET[backend]
        assert logged(inst, "ERROR", "initial states must be finite")
        inst.fmu.exitInitializationMode()
        assert np.isfinite(inst.fmu.getReal(inst.refs([var]))[0])
        inst.fmu.doStep(0.0, 0.1)
    finally:
        inst.close()


@pytest.mark.parametrize("which", [0, 1])
def test_fault_sigma_when_unset_out_of_range(fmus, which, backend):
    inst = FMUInstance(fmus[which], "unset").open()
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
        ref = inst.refs(["sigma_when_unset"])
        assert fmi_status(inst.fmu.setInteger, ref, [5]) == REFUSED_SET[backend]
        assert logged(inst, "ERROR", "sigma_when_unset = 5 is outside 0..2")
        inst.fmu.setInteger(ref, [2])
        inst.fmu.exitInitializationMode()
        inst.fmu.setInteger(inst.refs(["sigma"]), [0])
        inst.fmu.doStep(0.0, 0.1)  # sigma = 0 runs in mode 2
    finally:
        inst.close()


def test_fault_parameter_set_after_initialization(fmus, backend):
    inst = _initialized(fmus[0])
    try:
        before = inst.fmu.getReal(inst.refs(["x0[1]"]))
        assert fmi_status(inst.fmu.setReal, inst.refs(["x0[1]"]), [3.0]) == REFUSED_SET[backend]
        assert logged(inst, "ERROR", "fixed parameter")
        assert inst.fmu.getReal(inst.refs(["x0[1]"])) == before
    finally:
        inst.close()


def test_status_queries(fmus, backend):
    """fmi2GetRealStatus(fmi2LastSuccessfulTime) and fmi2GetBooleanStatus(fmi2Terminated) answer with a value."""
    if backend == "pythonfmu":
        pytest.skip("pythonfmu's C++ layer answers OK without writing the value (not ours to fix)")
    from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated

    inst = _initialized(fmus[0])
    try:
        for k in range(3):
            inst.fmu.doStep(0.1 * k, 0.1)
        assert inst.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(0.3, abs=1e-15)
        assert inst.fmu.getBooleanStatus(fmi2Terminated) is False or inst.fmu.getBooleanStatus(fmi2Terminated) == 0
    finally:
        inst.close()


def test_fifty_instances_interleaved(tmp_path, example_spec, example_design, backend):
    """25 plants and 25 regulators alive at once, stepped interleaved, each equal to its numpy reference."""
    plant = build_plant_fmu(example_spec, tmp_path / "p.fmu", backend=backend)
    reg = build_regulator_fmu(example_design, tmp_path / "r.fmu", backend=backend)
    rng = np.random.default_rng(11)
    K, loops = 25, []
    try:
        for idx in range(25):
            x0, xg0, xr0 = rng.standard_normal(6), rng.standard_normal(4), rng.standard_normal(10)
            p = FMUInstance(plant, f"p{idx}").open().initialize(
                0.0, {**{f"x0[{j + 1}]": v for j, v in enumerate(x0)},
                      **{f"xg0[{j + 1}]": v for j, v in enumerate(xg0)}})
            r = FMUInstance(reg, f"r{idx}").open().initialize(0.0, {f"xr0[{j + 1}]": v for j, v in enumerate(xr0)})
            loops.append((p, r, rng.integers(1, 3, size=K), (x0, xg0, xr0), []))
        for k in range(K):
            for p, r, sigma, _, got in loops:
                s = [int(sigma[k])]
                p.fmu.setInteger(p.refs(["sigma"]), s)
                r.fmu.setInteger(r.refs(["sigma"]), s)
                e = p.fmu.getReal(p.refs(["e[1]", "e[2]"]))
                r.fmu.setReal(r.refs(["e[1]", "e[2]"]), e)
                p.fmu.setReal(p.refs(["u[1]", "u[2]", "u[3]"]), r.fmu.getReal(r.refs(["u[1]", "u[2]", "u[3]"])))
                got.append(e)
                p.fmu.doStep(0.1 * k, 0.1)
                r.fmu.doStep(0.1 * k, 0.1)
    finally:
        for p, r, *_ in loops:
            p.close()
            r.close()
    for _, _, sigma, (x0, xg0, xr0), got in loops:
        ref = simulate_closed_loop(example_spec, example_design, sigma, x0, xg0, xr0)
        np.testing.assert_allclose(np.array(got), ref.e, rtol=0, atol=1e-12)


# --- native only: what the binary needs, and a rebuild from sources ---------------------------------

def _native_only(backend):
    if backend != "native":
        pytest.skip("native backend only")


def test_native_rebuild_from_sources_with_fmpy(fmus, backend, tmp_path, example_spec, example_design, monkeypatch):
    """fmpy.build.build_platform_binary (CMake) rebuilds the binaries from sources/; same results."""
    _native_only(backend)
    import zipfile

    if shutil.which("cmake") is None and not (Path(sys.executable).parent / "cmake").exists():
        pytest.skip("needs cmake")
    from fmpy.build import build_platform_binary

    monkeypatch.setenv("PATH", str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""))
    rebuilt = []
    for path in fmus:
        unzip = tmp_path / f"{path.stem}_src"
        with zipfile.ZipFile(path) as z:
            z.extractall(unzip)
        so = next((unzip / "binaries" / "linux64").glob("*.so"))
        so.unlink()
        (tmp_path / f"{path.stem}_build").mkdir()
        build_platform_binary(unzip, build_dir=tmp_path / f"{path.stem}_build")
        assert so.is_file()
        out = tmp_path / f"{path.stem}_rebuilt.fmu"
        with zipfile.ZipFile(out, "w") as z:
            for f in sorted(unzip.rglob("*")):
                if f.is_file():
                    z.write(f, f.relative_to(unzip).as_posix())
        rebuilt.append(out)
    res = cosimulate(*rebuilt, example_spec.experiment.sigma)
    assert res.max_abs_difference(simulate_closed_loop(example_spec, example_design)) < 1e-12


def test_native_guid_derives_from_content(tmp_path, example_spec, backend):
    _native_only(backend)
    from fmpy import read_model_description

    a = build_plant_fmu(example_spec, tmp_path / "a.fmu")
    b = build_plant_fmu(example_spec, tmp_path / "b.fmu")
    c = build_plant_fmu(example_spec, tmp_path / "c.fmu", x0=np.ones(6))
    guids = [read_model_description(str(p)).guid for p in (a, b, c)]
    assert guids[0] == guids[1] != guids[2]


def test_no_compiler_is_a_one_line_error(tmp_path, example_spec, monkeypatch):
    from plant_fmu.fmi.native import find_compiler

    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(FMUError, match="--backend pythonfmu needs no compiler"):
        find_compiler()
    monkeypatch.delenv("CC")
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setattr("plant_fmu.fmi.native.find_cross_compiler", lambda: None)  # nor the cross toolchain
    with pytest.raises(FMUError, match="no C compiler found.*'--backend pythonfmu' needs none"):
        build_plant_fmu(example_spec, tmp_path / "p.fmu")
    assert not (tmp_path / "p.fmu").exists()


def test_fast_loop_equals_fmpy_wrappers_to_the_bit(fmus, example_spec):
    """The master's prepared-buffer loop and the same loop through fmpy's logging wrappers give identical bits,
    and the logged calls follow the documented order per sample."""
    rng = np.random.default_rng(5)
    sigma = rng.integers(1, 3, size=60)
    calls = []
    fast = cosimulate(*fmus, sigma)
    logged = cosimulate(*fmus, sigma, fmi_call_logger=calls.append)
    for col in ("time", "sigma", "e", "y", "r", "u"):
        assert np.array_equal(getattr(fast, col), getattr(logged, col)), col
    loop = [c.split("(")[0] for c in calls if c.split("(")[0] in ("fmi2SetInteger", "fmi2GetReal", "fmi2SetReal",
                                                                   "fmi2DoStep")]
    per_sample = ["fmi2SetInteger", "fmi2SetInteger", "fmi2GetReal", "fmi2SetReal", "fmi2GetReal", "fmi2SetReal",
                  "fmi2DoStep", "fmi2DoStep"]
    assert loop[-8 * 60:] == per_sample * 60


def test_pythonfmu_modules_are_versioned(tmp_path, example_spec, example_design, monkeypatch):
    """pythonfmu FMUs of two swreg versions share one process: each runs its own, versioned modules."""
    import plant_fmu
    from plant_fmu.fmi.pythonfmu_backend import module_names

    old = build_plant_fmu(example_spec, tmp_path / "old.fmu", backend="pythonfmu")
    monkeypatch.setattr(plant_fmu, "__version__", "9.9.9")
    assert module_names("plant") == ("swreg_v9_9_9_plant", "swreg_v9_9_9_base")
    new = build_plant_fmu(example_spec, tmp_path / "new.fmu", backend="pythonfmu")
    reg = build_regulator_fmu(example_design, tmp_path / "reg.fmu", backend="pythonfmu")
    monkeypatch.undo()
    ref = simulate_closed_loop(example_spec, example_design)
    for plant in (old, new):
        assert cosimulate(plant, reg, example_spec.experiment.sigma).max_abs_difference(ref) < 1e-12
    assert {"swreg_v9_9_9_plant", "swreg_v9_9_9_base", f"swreg_v{plant_fmu.__version__.replace('.', '_')}_plant"} \
        <= set(sys.modules)


@pytest.mark.parametrize("which", [0, 1])
def test_native_faults_from_a_c_host(fmus, which, backend, tmp_path):
    """tests/c/fault_host.c drives the native FMU through wrong calls and bad arguments (wrong GUID, calls in the
    wrong state, non-settable variables, bad step sizes, NaN, corrupt FMU states): each answered with the expected
    status and a logged message; under valgrind (when installed) with no memory error."""
    _native_only(backend)
    import zipfile

    from fmpy import read_model_description

    from plant_fmu.fmi.native import find_compiler

    unzip = tmp_path / "fmu"
    with zipfile.ZipFile(fmus[which]) as z:
        z.extractall(unzip)
    md = read_model_description(str(fmus[which]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    names = (("u[1]", "e[1]", "x0[1]", "Ts", "sigma") if which == 0 else ("e[1]", "u[1]", "xr0[1]", "Ts", "sigma"))
    exe = tmp_path / "fault_host"
    r = subprocess.run(find_compiler() + ["-Wall", "-Wextra", "-Werror", "-g", "-I", str(unzip / "sources"), "-o",
                                          str(exe), str(Path(__file__).parents[1] / "c" / "fault_host.c"), "-ldl", "-lm"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    cmd = [str(exe), str(unzip), md.coSimulation.modelIdentifier, md.guid] + [str(vr[n]) for n in names]
    if shutil.which("valgrind"):
        cmd = ["valgrind", "-q", "--error-exitcode=9"] + cmd
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count("\nok ") >= 45 and "FAIL" not in r.stdout and r.stdout.strip().endswith("0 failed")


def test_cli_backend_choices_are_the_backends(capsys):
    """The CLI spells the backends out (its start-up imports nothing of swreg); they must be the real ones."""
    from cosim.cli import build_parser
    from plant_fmu.fmi import BACKENDS, DEFAULT_BACKEND

    parser = build_parser()
    for cmd, positional in (("export", ["d.json", "-o", "x"]), ("reproduce", [])):
        assert parser.parse_args([cmd, *positional]).backend == DEFAULT_BACKEND
        for backend in BACKENDS:
            assert parser.parse_args([cmd, *positional, "--backend", backend]).backend == backend
        with pytest.raises(SystemExit):
            parser.parse_args([cmd, *positional, "--backend", "not-a-backend"])
        assert "invalid choice" in capsys.readouterr().err


def test_exact_coupling_does_not_warn_for_swreg_fmus(fmus):
    """Both backends' FMUs are recognised as swreg's (generationTool, or PythonFMU with author swreg)."""
    import warnings

    from fmpy import read_model_description

    from cosim.master import is_swreg_fmu

    assert all(is_swreg_fmu(read_model_description(str(path))) for path in fmus)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cosimulate(*fmus, [1, 2, 1], coupling="exact")
