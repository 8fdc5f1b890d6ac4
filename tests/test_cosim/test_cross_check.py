"""The FMI Cross-Check layout (cosim.interop.cross_check): fmpy's validator, fmpy reproducing the references."""

import subprocess
import sys

import numpy as np
import pytest

from cosim.interop.cross_check import REPRODUCIBLE, cross_check_tables, fmu_platforms, write_cross_check
from cosim.reference.couplings import step_mode_open_loop
from cosim.reference.loop import simulate_closed_loop
from plant_fmu import OutputError

HOST = {"2.0": "linux64", "3.0": "x86_64-linux"}  # the platform folders that run here


@pytest.fixture(scope="module")
def layout(tmp_path_factory, example_spec, example_design):
    from plant_fmu import FMUError
    from plant_fmu.fmi.native import find_compiler

    try:
        find_compiler()
    except FMUError:
        pytest.skip("the native backend needs a C compiler")
    dest = tmp_path_factory.mktemp("xc")
    return dest, write_cross_check(example_design, example_spec, dest)


def _files(folder):
    model = folder.name
    return {s: folder / f"{model}{s}" for s in (".fmu", "_in.csv", "_ref.csv", "_ref.opt")}


def test_fmpy_validator_reports_no_problem(layout):
    from fmpy.cross_check.validate_vendor_repo import validate_repo, validate_test_fmu

    dest, folders = layout
    fmu_count, result_count, problems = validate_repo(str(dest))
    assert problems == [] and result_count == 0
    assert fmu_count == len(folders) >= 4  # plant and regulator, FMI 2.0 and 3.0, every platform
    # validate_repo checks only FMI 1.0/2.0 and its six platform names: apply its per-FMU check to every folder
    assert {str(f): validate_test_fmu(str(f)) for f in folders} == {str(f): [] for f in folders}
    for folder in folders:
        platform = folder.parts[-4]
        files = _files(folder)
        assert all(p.is_file() for p in files.values()) and (folder / "ReadMe.md").is_file()
        assert platform in fmu_platforms(files[".fmu"])
        assert folder.parts[-5:-3] == ("cs", platform) and folder.parts[-3] == "swreg"
    assert {(f.parts[-6], f.parts[-4]) for f in folders} >= set(HOST.items())


def test_the_reference_rows(example_spec, example_design):
    """The inputs are the closed loop's; a row equals the closed loop except at the switching instants, where the
    importer still holds the previous mode (the example's modes share C and Eg, so there only the regulator's
    rows differ)."""
    sigma = example_spec.experiment.sigma
    tables = cross_check_tables(example_spec, example_design, sigma)
    loop = simulate_closed_loop(example_spec, example_design, sigma)
    switches = np.flatnonzero(np.diff(sigma)) + 1  # 30 and 70
    (in_names, inputs), (ref_names, ref) = tables["plant"]
    assert in_names == ["time", "u[1]", "u[2]", "u[3]", "sigma"] and ref_names[0] == "time"
    np.testing.assert_array_equal(inputs[:, 1:4], loop.u)
    assert all(np.array_equal(mo.C, example_spec.modes[0].C) and np.array_equal(mo.Eg, example_spec.modes[0].Eg)
               for mo in example_spec.modes)
    np.testing.assert_allclose(ref[:, 1:], np.hstack([loop.e, loop.y, loop.r]), rtol=0, atol=1e-12)
    (in_names, inputs), (ref_names, ref) = tables["regulator"]
    K = len(ref)
    assert in_names == ["time", "e[1]", "e[2]", "sigma"] and ref_names == ["time", "u[1]", "u[2]", "u[3]"]
    np.testing.assert_array_equal(inputs[:, 1:3], loop.e[:K])
    inside = switches[switches < K]
    assert len(inside) >= 1
    same = np.setdiff1d(np.arange(K), inside)
    np.testing.assert_allclose(ref[same, 1:], loop.u[same], rtol=0, atol=1e-12)
    assert np.all(np.abs(ref[inside, 1:] - loop.u[inside]).max(axis=1) > 1e-6)
    d, k = example_design, inside[0]  # the row at a switch: L of the previous mode, the previous sample's state
    xr = np.zeros(d.nr)
    for j in range(k):
        xr = d.N[sigma[j] - 1] @ xr + d.M[sigma[j] - 1] @ loop.e[j]
    np.testing.assert_allclose(ref[k, 1:], d.L[sigma[k - 1] - 1] @ xr + d.K[sigma[k - 1] - 1] @ loop.e[k - 1],
                               rtol=0, atol=1e-12)


def _simulate(folder, stop=None, table=None):
    from fmpy import simulate_fmu
    from fmpy.util import read_csv, read_ref_opt_file

    files = _files(folder)
    opt = read_ref_opt_file(str(files["_ref.opt"]))
    ref = read_csv(str(files["_ref.csv"]))
    rows = simulate_fmu(str(files[".fmu"]), start_time=opt["StartTime"],
                        stop_time=opt["StopTime"] if stop is None else stop, step_size=opt["StepSize"],
                        output_interval=opt["OutputIntervalLength"],
                        input=read_csv(str(files["_in.csv"])) if table is None else table,
                        output=list(ref.dtype.names[1:]))
    return rows, ref


def test_fmpy_reproduces_every_reference(layout):
    """fmpy's simulate_fmu, driven by _in.csv with the settings of _ref.opt, gives _ref.csv: the plant to 1e-12
    over the whole experiment, the regulator to REPRODUCIBLE of its largest output over its table."""
    _, folders = layout
    host = [f for f in folders if HOST[f.parts[-6]] == f.parts[-4]]
    assert len(host) == 4
    for folder in host:
        rows, ref = _simulate(folder)
        names = ref.dtype.names[1:]
        assert len(rows) == len(ref)
        np.testing.assert_allclose(rows["time"], ref["time"], rtol=0, atol=1e-12)
        got, want = (np.column_stack([r[n] for n in names]) for r in (rows, ref))
        tol = 1e-12 if folder.name.endswith("_plant") else REPRODUCIBLE * np.abs(want).max()
        np.testing.assert_allclose(got, want, rtol=0, atol=tol, err_msg=str(folder))
    assert len(_simulate(next(f for f in host if f.name.endswith("_plant")))[1]) == 100


def test_the_regulator_table_stops_where_rounding_would_take_over(layout, example_spec, example_design):
    """Driven alone, the regulator (spectral radius of N_i about 1.5) amplifies rounding: the table stops
    before the experiment's end, and past that point fmpy's run leaves the REPRODUCIBLE band of the reference."""
    _, folders = layout
    folder = next(f for f in folders if f.name.endswith("_regulator") and f.parts[-4] == "linux64")
    sigma = example_spec.experiment.sigma
    K = len(_simulate(folder)[1])
    assert 10 < K < len(sigma)
    assert max(np.abs(np.linalg.eigvals(N)).max() for N in example_design.N) > 1.2
    loop = simulate_closed_loop(example_spec, example_design, sigma)
    table = np.zeros(len(sigma), dtype=[("time", float), ("e[1]", float), ("e[2]", float), ("sigma", np.int32)])
    table["time"], table["e[1]"], table["e[2]"], table["sigma"] = loop.time, loop.e[:, 0], loop.e[:, 1], sigma
    rows, _ = _simulate(folder, stop=(len(sigma) - 1) * example_spec.sampling_time, table=table)
    d = example_design
    model = step_mode_open_loop(sigma, loop.e, np.zeros(d.nr), lambda i, xr, e: d.L[i - 1] @ xr + d.K[i - 1] @ e,
                                lambda i, xr, e: d.N[i - 1] @ xr + d.M[i - 1] @ e)
    got = np.column_stack([rows[f"u[{j}]"] for j in (1, 2, 3)])
    deviation = np.abs(got - model).max(axis=1) / np.abs(model[:K]).max()
    assert deviation[:K].max() < REPRODUCIBLE < deviation[K:].max()


def test_too_long_an_experiment_is_refused_before_any_build(tmp_path, example_spec, example_design):
    with pytest.raises(OutputError, match="1 MB"):
        write_cross_check(example_design, example_spec, tmp_path / "xc", sigma=[1] * 6000 + [2] * 6000)
    assert not (tmp_path / "xc").exists()


def test_cli_export_cross_check(tmp_path, layout, example_design):
    """``swreg export --cross-check DIR``: the layout of that FMI version; an existing layout is refused before
    the export writes anything, and --force replaces it."""
    design = tmp_path / "design.json"
    example_design.save(design)

    def export(out, *extra):
        return subprocess.run([sys.executable, "-m", "cosim", "export", str(design), "-o", str(tmp_path / out),
                               "--cross-check", str(tmp_path / "xc"), *extra], capture_output=True, text=True,
                              timeout=600)

    r = export("a", "--fmi-version", "3")
    assert r.returncode == 0, r.stderr
    assert sorted(p.parts[-6] for p in (tmp_path / "xc").glob("fmus/*/cs/*/swreg/*/*")) == ["3.0", "3.0"]
    r = export("b", "--fmi-version", "3")
    assert r.returncode == 2 and "exists; not overwriting it" in r.stderr and not (tmp_path / "b").exists()
    r = export("b", "--fmi-version", "3", "--force")
    assert r.returncode == 0, r.stderr
