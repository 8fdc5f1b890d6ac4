"""Issue 10: bounded work, honest failures, nothing half-written (one test or more per item)."""

import ast
import copy
import io
import itertools
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim import Results, read_csv, simulate_closed_loop
from cosim.cli import HELP_DEFAULT_ALPHA, TerminalProgress, build_parser, main
from cosim.workflows import PHASES, export_fmus, reproduce
from plant_fmu import errors as exc_module
from plant_fmu import spec_from_dict
from plant_fmu.errors import OutputError, SpecError, SpecTypeError, SwregError
from plant_fmu.files import atomic_write, check_targets, file_mode, staged
from plant_fmu.signals import (
    as_sigma,
    check_samples,
    fmu_mode_count,
    parse_sigma_text,
    result_bytes,
)

ROOT = Path(__file__).resolve().parents[1]
SIGMA = [2] * 12 + [1] * 8  # not the example's signal


def cli(*args, capsys=None):
    """Run the command line in this process; returns (code, stdout, stderr)."""
    out = io.StringIO()
    code = main([str(a) for a in args], out=out)
    err = capsys.readouterr().err if capsys is not None else ""
    return code, out.getvalue(), err


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, example_spec, example_design):
    """plant.fmu, regulator.fmu, switching.fmu and system.ssp exported with a 20-sample signal."""
    return export_fmus(example_design, example_spec, tmp_path_factory.mktemp("fmus") / "out", sigma=SIGMA)


@pytest.fixture()
def raw(example_json):
    d = copy.deepcopy(example_json)
    d.pop("published")
    return d


# --- work without bounds -------------------------------------------------------------------------------

def test_samples_are_checked_against_memory_up_front():
    with pytest.raises(SpecError, match="samples need about .* GB of memory .* use fewer samples"):
        check_samples(10 ** 12)
    with pytest.raises(SpecError, match="this machine has"):
        check_samples(1000, result_bytes(1, 2, 3), memory=10_000)
    assert check_samples(1000, memory=10 ** 9) == 1000
    with pytest.raises(SpecError, match="samples need about"):  # refused before the schedule is expanded
        parse_sigma_text("schedule:0=1", samples=10 ** 12)
    with pytest.raises(SpecError, match="samples need about"):
        parse_sigma_text("1x1000000000000")


def test_cli_refuses_a_huge_samples_at_once(fmus, capsys):
    code, out, err = cli("simulate", fmus["plant.fmu"], fmus["regulator.fmu"], "--sigma", "schedule:0=1",
                         "--samples", 10 ** 12, capsys=capsys)
    assert code == 2 and "samples need about" in err and "MemoryError" not in err and out == ""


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


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_terminal_progress_draws_phase_and_elapsed_time_after_two_seconds():
    now = [0.0]
    term = FakeTerminal()
    bar = TerminalProgress(term, delay=2.0, clock=lambda: now[0])
    bar("synthesizing", 0.0)
    assert term.getvalue() == ""  # quick runs show nothing
    now[0] = 3.25
    bar.draw()
    assert "swreg: synthesizing (3.2 s)" in term.getvalue()
    bar("co-simulating", 3.3)
    assert term.getvalue().endswith("swreg: co-simulating (3.2 s)")
    bar.__exit__(None, None, None)
    assert term.getvalue().endswith("\r\x1b[K")  # the line is cleared at the end
    plain = io.StringIO()  # not a terminal: nothing, ever
    bar = TerminalProgress(plain, delay=0.0, clock=lambda: 10.0)
    bar("synthesizing")
    assert plain.getvalue() == ""


# --- errors that hide or mislead -----------------------------------------------------------------------

def test_precise_schedule_error_is_kept(capsys):
    with pytest.raises(SpecError, match="starts at sample 200, past the last sample 99"):
        parse_sigma_text("schedule:0=1,200=2", samples=100)
    code, _, err = cli("reproduce", "-o", "unused", "--sigma", "schedule:0=1,200=2", "--samples", 100, capsys=capsys)
    assert code == 2
    assert err.strip() == "swreg: error: sigma schedule entry 2 starts at sample 200, past the last sample 99"
    with pytest.raises(SpecError, match="mode 'two' is not an integer"):
        parse_sigma_text("1,two")
    with pytest.raises(SpecError, match="--samples must be a positive integer; got 0"):
        parse_sigma_text("schedule:0=1", samples=0)


def test_simulate_checks_sigma_against_the_fmus_modes_before_starting(fmus, tmp_path, capsys):
    assert fmu_mode_count(fmus["plant.fmu"]) == 2 and fmu_mode_count(fmus["regulator.fmu"]) == 2
    code, out, err = cli("simulate", fmus["plant.fmu"], fmus["regulator.fmu"], "--sigma", "1,3",
                         "-o", tmp_path / "r.csv", capsys=capsys)
    assert code == 2 and err.strip() == "swreg: error: sigma at sample 1 is 3, outside the modes 1..2 of plant.fmu"
    assert out == "" and not (tmp_path / "r.csv").exists()


def test_simulate_uses_the_exported_sigma_and_says_so(fmus, tmp_path, capsys):
    from cosim.master import switching_table

    np.testing.assert_array_equal(switching_table(fmus["switching.fmu"]), SIGMA)
    code, out, err = cli("simulate", fmus["plant.fmu"], fmus["regulator.fmu"], "-o", tmp_path / "r.csv",
                         capsys=capsys)
    assert code == 0, err
    assert f"sigma: the table of {fmus['switching.fmu']} (20 samples)" in out
    assert read_csv(tmp_path / "r.csv").sigma.tolist() == SIGMA


def test_simulate_without_a_signal_is_refused(fmus, tmp_path, capsys):
    lone = tmp_path / "lone"
    lone.mkdir()
    for name in ("plant.fmu", "regulator.fmu"):
        (lone / name).write_bytes(Path(fmus[name]).read_bytes())
    code, _, err = cli("simulate", lone / "plant.fmu", lone / "regulator.fmu", capsys=capsys)
    assert code == 2 and "no switching signal: give --sigma" in err
    code, _, err = cli("simulate", fmus["plant.fmu"], fmus["regulator.fmu"], "--samples", 30, capsys=capsys)
    assert code == 2 and "--samples needs --sigma" in err
    code, _, err = cli("simulate", fmus["plant.fmu"], fmus["regulator.fmu"], "--sigma", "", capsys=capsys)
    assert code == 2 and "--sigma is empty" in err


@pytest.mark.parametrize("value, message", [
    ("0.6", "has a non-number entry at row 1, column 2: the string '0.6' (numbers must not be quoted)"),
    (True, "has a non-number entry at row 1, column 2: the boolean true"),
    (None, "has a non-number entry at row 1, column 2: null"),
])
def test_spec_numbers_are_strict(raw, value, message):
    raw["modes"]["1"]["A"][0][1] = value
    with pytest.raises(SpecTypeError) as info:
        spec_from_dict(raw)
    assert str(info.value) == "matrix A of mode 1 " + message


def test_spec_vectors_are_strict(raw):
    raw["experiment"]["initial_state"] = {"x0": [0, 0, None, 0, 0, 0]}
    with pytest.raises(SpecTypeError, match="vector x0 has a non-number entry at position 3: null"):
        spec_from_dict(raw)
    raw["experiment"]["initial_state"] = {"x0": [0, 0, 0, 0, 0, "1"]}
    with pytest.raises(SpecTypeError, match="the string '1'"):
        spec_from_dict(raw)


def test_wrong_rows_of_C_in_mode_2_blame_C(raw):
    raw["modes"]["2"]["C"] = raw["modes"]["2"]["C"][:1]
    with pytest.raises(SpecError) as info:
        spec_from_dict(raw)
    assert str(info.value).startswith("matrix C of mode 2 has 1 rows; expected 2 as in mode 1")


def test_ctrl_c_is_one_line(monkeypatch, capsys):
    import cosim.cli

    def interrupted(args, out):
        raise KeyboardInterrupt

    parser = cosim.cli.build_parser()
    monkeypatch.setattr(cosim.cli, "build_parser", lambda: parser)
    parser._subparsers._group_actions[0].choices["doctor"].set_defaults(func=interrupted)
    code, _, err = cli("doctor", capsys=capsys)
    assert code == 130 and err.strip() == "swreg: interrupted"


def test_ctrl_c_inside_an_fmu_is_reported_as_an_interruption(monkeypatch, capsys):
    """pythonfmu turns a KeyboardInterrupt inside the FMU into fmi2Fatal; the CLI still says 'interrupted'."""
    import cosim.cli
    from plant_fmu.errors import SimulationError

    def fmu_swallows_ctrl_c(args, out):
        try:
            cosim.cli._Interrupt.handler(2, None)  # what Ctrl-C runs
        except KeyboardInterrupt:
            raise SimulationError("co-simulation failed at sample 9853: fmi2SetInteger failed (fatal)") from None

    parser = cosim.cli.build_parser()
    monkeypatch.setattr(cosim.cli, "build_parser", lambda: parser)
    parser._subparsers._group_actions[0].choices["doctor"].set_defaults(func=fmu_swallows_ctrl_c)
    monkeypatch.delenv("SWREG_DEBUG", raising=False)
    code, _, err = cli("doctor", capsys=capsys)
    assert code == 130 and err.strip() == "swreg: interrupted"


def test_startup_imports_only_the_standard_library():
    """Ctrl-C during start-up lands in main's handler: importing the CLI loads no numpy, fmpy or cvxpy."""
    code = ("import sys; import cosim.cli; "
            "print(sorted(m for m in ('numpy', 'cvxpy', 'fmpy', 'matplotlib') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


# --- files ---------------------------------------------------------------------------------------------

def test_export_with_a_bad_sigma_leaves_nothing(tmp_path, example_spec, example_design):
    with pytest.raises(SpecError, match="sigma at sample 1 is 3, outside the modes 1..2"):
        export_fmus(example_design, example_spec, tmp_path / "out", sigma=[1, 3])
    assert not (tmp_path / "out").exists()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "regulator.fmu").write_text("mine")
    with pytest.raises(OutputError, match="regulator.fmu exists already"):
        export_fmus(example_design, example_spec, tmp_path / "out", sigma=[1, 2])
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["regulator.fmu"]


def test_simulate_checks_every_output_before_writing_any(fmus, tmp_path, capsys):
    csv = tmp_path / "f.csv"
    csv.write_text("keep me")
    code, out, err = cli("simulate", fmus["plant.fmu"], fmus["regulator.fmu"], "--force", "-o", csv,
                         "--plot", tmp_path / "x.txt", capsys=capsys)
    assert code == 2 and "x.txt: the file name must end in .png" in err and out == ""
    assert csv.read_text() == "keep me"
    png = tmp_path / "e.png"
    png.write_text("mine")
    code, _, err = cli("simulate", fmus["plant.fmu"], fmus["regulator.fmu"], "--plot", png, capsys=capsys)
    assert code == 2 and "e.png exists already" in err and png.read_text() == "mine"


def test_synthesize_checks_the_output_before_computing(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    code, out, err = cli("synthesize", "-o", tmp_path / "file" / "d.json", capsys=capsys)
    assert code == 2 and out == ""  # no solvability report: nothing was computed
    assert err.strip() == f"swreg: error: {tmp_path / 'file'} is not a folder"
    code, out, err = cli("synthesize", "-o", tmp_path / "missing" / "d.json", capsys=capsys)
    assert code == 2 and out == "" and "does not exist" in err and ".tmp" not in err


def test_file_helper_validates_all_targets_and_writes_atomically(tmp_path):
    a, b, c = tmp_path / "a.txt", tmp_path / "b.png", tmp_path / "c.txt"
    a.write_text("old")
    with pytest.raises(OutputError) as info:
        check_targets([a, (b, ".csv"), (tmp_path / "no" / "c", None), a])
    msg = str(info.value)
    assert "a.txt exists already" in msg and "must end in .csv" in msg and "does not exist" in msg
    assert "given as two outputs" in msg
    with pytest.raises(RuntimeError), staged([a, c], force=True) as stage:
        stage[a].write_text("new")
        raise RuntimeError("the build fails half-way")
    assert a.read_text() == "old" and not c.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]  # no staging folder left
    with staged([a, c], force=True) as stage:
        stage[a].write_text("new")
        stage[c].write_text("C")
    assert a.read_text() == "new" and c.read_text() == "C"
    atomic_write(tmp_path / "d.json", "{}")
    for p in (a, c, tmp_path / "d.json"):
        assert p.stat().st_mode & 0o777 == file_mode()
    with pytest.raises(OutputError, match="exists already"):
        atomic_write(tmp_path / "d.json", "[]")


def test_exported_files_have_the_usual_mode(fmus):
    modes = {name: Path(p).stat().st_mode & 0o777 for name, p in fmus.items()}
    assert modes == {name: file_mode() for name in fmus}  # system.ssp was 0600
    assert os.umask(os.umask(0)) != 0o022 or file_mode() == 0o644


def test_csv_times_are_on_the_grid(tmp_path):
    K = 5
    res = Results(time=0.0 + np.arange(K) * 0.1, sigma=np.ones(K, dtype=int), e=np.zeros((K, 1)),
                  y=np.zeros((K, 1)), r=np.zeros((K, 1)), u=np.zeros((K, 1)))
    assert res.time[3] == 0.30000000000000004
    path = res.to_csv(tmp_path / "r.csv")
    assert [line.split(",")[0] for line in path.read_text().splitlines()[1:]] == ["0.0", "0.1", "0.2", "0.3", "0.4"]
    with pytest.raises(OutputError, match="exists already"):
        res.to_csv(path)


# --- command line and code health ----------------------------------------------------------------------

@pytest.mark.parametrize("argv", [["--help"], ["doctor"], ["simulate", "--help"], ["export", "--help"]])
def test_commands_without_lmis_do_not_import_cvxpy(argv):
    code = (f"import sys\nfrom cosim.cli import main\ntry:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
            "print('cvxpy' in sys.modules, file=sys.stderr)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=120)
    assert r.stderr.strip().splitlines()[-1] == "False", r.stderr


def test_simulate_and_export_do_not_import_cvxpy(fmus, tmp_path, example_design):
    design = example_design.save(tmp_path / "d.json")
    child = (f"import sys\nfrom cosim.cli import main\n"
             f"c1 = main(['simulate', {str(fmus['plant.fmu'])!r}, {str(fmus['regulator.fmu'])!r}, '--sigma', '1,2'])\n"
             f"c2 = main(['export', {str(design)!r}, '-o', {str(tmp_path / 'x')!r}, '--sigma', '1,2'])\n"
             "print(c1, c2, 'cvxpy' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, check=False, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "0 0 False", r.stdout + r.stderr


def test_version_and_one_output_spelling(capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip().startswith("swreg 0.")
    parser = build_parser()
    for argv in (["synthesize", "-o", "x"], ["synthesize", "--out", "x"], ["reproduce", "--out", "x"],
                 ["export", "d.json", "--out", "x"], ["simulate", "p.fmu", "r.fmu", "--out", "x"]):
        args = parser.parse_args(argv)
        assert "x" in (getattr(args, "out", None), getattr(args, "output", None))
    sub = parser._subparsers._group_actions[0].choices
    for name, p in sub.items():
        assert "examples:" in p.format_help(), name
        assert "--output" not in p.format_help(), name


def test_help_default_alpha_is_the_synthesis_default():
    from regulator_fmu.synthesis import DEFAULT_ALPHA

    assert HELP_DEFAULT_ALPHA == DEFAULT_ALPHA


def test_error_plot_has_a_sigma_strip_and_readable_labels():
    from matplotlib import pyplot as plt

    from cosim.plots import MAX_LABELLED_SWITCHES, error_figure

    def figure(sigma):
        K = len(sigma)
        res = Results(time=0.1 * np.arange(K), sigma=np.asarray(sigma), e=np.ones((K, 2)), y=np.zeros((K, 2)),
                      r=np.ones((K, 2)), u=np.zeros((K, 1)))
        return error_figure(res)

    fig = figure([1] * 30 + [2] * 40 + [1] * 30)
    try:
        ax, _, strip = fig.axes
        assert strip.get_ylabel() == "σ(t)"
        assert [t.get_text() for t in ax.texts] == ["σ → 2", "σ → 1"]
    finally:
        plt.close(fig)
    fig = figure(np.random.default_rng(0).integers(1, 3, size=400).tolist())
    try:
        ax = fig.axes[0]
        labels = [t.get_text() for t in ax.texts]
        assert len(labels) <= MAX_LABELLED_SWITCHES and labels[0].endswith("switches (see the σ strip)")
    finally:
        plt.close(fig)


def test_every_error_derives_from_swreg_error():
    for name in exc_module.__all__:
        obj = getattr(exc_module, name)
        if isinstance(obj, type):
            assert issubclass(obj, SwregError) and issubclass(obj, (ValueError, TypeError)) or obj is SwregError
    # no bare built-in exception is raised in plant_fmu or cosim (the FMU slaves are self-contained: they run
    # inside the FMUs without swreg, and report faults through the FMI logger)
    builtin = {"ValueError", "TypeError", "RuntimeError", "Exception", "KeyError", "IndexError"}
    for folder in ("plant_fmu", "cosim"):
        for path in (ROOT / folder).rglob("*.py"):
            if path.name == "slave.py":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call):
                    name = getattr(node.exc.func, "id", None)
                    assert name not in builtin, f"{path.name}:{node.lineno} raises {name}"


def test_internal_errors_are_one_line_unless_debugging(monkeypatch, capsys):
    import cosim.cli

    def broken(args, out):
        raise RuntimeError("boom")

    parser = cosim.cli.build_parser()
    monkeypatch.setattr(cosim.cli, "build_parser", lambda: parser)
    parser._subparsers._group_actions[0].choices["doctor"].set_defaults(func=broken)
    monkeypatch.delenv("SWREG_DEBUG", raising=False)
    code, _, err = cli("doctor", capsys=capsys)
    assert code == 3 and err.strip() == ("swreg: internal error (RuntimeError): boom; rerun with SWREG_DEBUG=1 "
                                         "for details")
    monkeypatch.setenv("SWREG_DEBUG", "1")
    assert exc_module.debug_enabled()
    with pytest.raises(RuntimeError, match="boom"):
        cli("doctor")


def test_one_function_for_every_form_of_sigma(example_spec, example_design):
    expected = [1, 1, 2]
    forms = [[1, 1, 2], (1, 1, 2), np.array([1, 1, 2]), {"per_sample": [1, 1, 2]},
             {"per_sample": [1, 1, 2], "samples": 3}, {"schedule": [[0, 1], [2, 2]], "samples": 3},
             "1,1,2", "1x2,2x1"]
    for form in forms:
        assert as_sigma(form, 2).tolist() == expected, form
    assert as_sigma("schedule:0=1,2=2", 2, samples=3).tolist() == expected
    assert as_sigma({"schedule": [[0, 1], [2, 2]]}, 2, samples=3).tolist() == expected
    with pytest.raises(SpecError, match="has 'samples' 4; samples is 3"):
        as_sigma({"per_sample": [1, 1, 2], "samples": 4}, samples=3)
    with pytest.raises(SpecError, match="'schedule' needs samples"):
        as_sigma({"schedule": [[0, 1]]})
    # the numpy simulation takes every form too (the master will, through the same function)
    res = simulate_closed_loop(example_spec, example_design, {"per_sample": [1, 1, 2], "samples": 3})
    assert res.sigma.tolist() == expected


def test_summary_has_version_sampling_time_and_sigma(tmp_path, monkeypatch):
    """summary.json names swreg's version, Ts and σ (checked on a short run of the example)."""
    from plant_fmu import __version__

    res = reproduce(tmp_path / "o", sigma="1x5,2x5", progress=False)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["swreg_version"] == __version__
    assert summary["sampling_time_s"] == 0.1 and summary["samples"] == 10
    assert summary["sigma"] == {"per_sample": [1] * 5 + [2] * 5}
    assert res.deviation < 1e-12


def test_libcosim_tests_skip_without_libcosimpy(tmp_path):
    """With libcosimpy unimportable, the libcosim tests are skipped, not failed."""
    blocker = tmp_path / "block" / "libcosimpy"
    blocker.mkdir(parents=True)
    (blocker / "__init__.py").write_text("raise ImportError('libcosimpy blocked for this test')\n")
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "block"))
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k", "libcosim",
                        "tests/test_cosim/test_interop.py"], capture_output=True, text=True, cwd=ROOT, env=env, check=False,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert re.search(r"\b[1-9]\d* skipped", r.stdout) and "passed" not in r.stdout and "failed" not in r.stdout, \
        r.stdout


def test_cosimulate_takes_every_form_of_sigma(fmus):
    """The master's parse_sigma now goes through as_sigma too (it failed on a "samples" key before)."""
    from cosim.master import cosimulate

    res = cosimulate(fmus["plant.fmu"], fmus["regulator.fmu"], {"per_sample": [1, 1, 2], "samples": 3},
                     progress=False)
    assert res.sigma.tolist() == [1, 1, 2]
