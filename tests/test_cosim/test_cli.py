"""The command line: exit codes, one-line errors, outputs checked before any work, help and progress."""

import io
import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import SHORT_SIGMA
from cosim import read_csv
from cosim.cli import HELP_DEFAULT_ALPHA, TerminalProgress, build_parser, main
from helpers.cli import cli_commands, run_cli
from helpers.cli import run_swreg as run
from helpers.systems import different_steady_states
from plant_fmu import errors as exc_module
from plant_fmu.signals import fmu_mode_count


def test_synthesize_writes_the_design(tmp_path):
    r = run("synthesize", "-o", tmp_path / "design.json")
    assert r.returncode == 0, r.stderr
    assert "condition (i)" in r.stdout and "solvable" in r.stdout.splitlines()
    assert (tmp_path / "design.json").is_file()


def test_verify_json(design_file):
    r = run("verify", design_file, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["certified"] is True
    assert isinstance(out["jsr_lower"], float) and isinstance(out["jsr_upper"], float)
    assert out["jsr_lower"] <= out["jsr_upper"] < 1
    assert all(isinstance(k, int) and k in (1, 2) for k in out["witness"])
    assert out["structural_residual"] < 1e-10


def test_verify_with_spec_and_minimal_design(tmp_path, design_file, example_path):
    full = json.loads(design_file.read_text())
    minimal = {"sampling_time_s": 0.1, "modes": {k: {m: v[m] for m in ("N", "M", "L", "K")}
                                                 for k, v in full["modes"].items()}}
    path = tmp_path / "minimal.json"
    path.write_text(json.dumps(minimal))
    r = run("verify", example_path, path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("CERTIFIED")


def test_refuses_to_overwrite(design_file):
    before = design_file.read_text()
    r = run("synthesize", "-o", design_file)
    assert r.returncode != 0 and "exists already" in r.stderr
    assert design_file.read_text() == before


def test_bad_spec_is_one_line(tmp_path):
    spec = tmp_path / "bad.json"
    spec.write_text(json.dumps({"sampling_time_s": 0.1, "modes": {"1": {"A": [[1.0]], "B": [[1.0], [2.0]],
                                                                       "C": [[1.0]], "Ag": [[1.0]], "Eg": [[1.0]]}}}))
    r = run("synthesize", spec, "-o", tmp_path / "d.json")
    assert r.returncode == 2
    assert r.stderr.strip() == "swreg: error: matrix B of mode 1 has 2 rows; expected 1"
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "d.json").exists()


def test_not_solvable_exit_code(tmp_path):
    spec = tmp_path / "unsolvable.json"
    spec.write_text(json.dumps(different_steady_states(0).to_dict()))
    r = run("synthesize", spec, "-o", tmp_path / "d.json")
    assert r.returncode == 1
    assert "not solvable" in r.stderr and "regulator equations" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_missing_design(tmp_path):
    r = run("verify", tmp_path / "nope.json")
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("depth", ["0", "-3"])
def test_verify_rejects_bad_depth(design_file, depth):
    r = run("verify", design_file, "--depth", depth)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip() == f"swreg: error: the JSR depth must be a positive integer; got {depth}"


def test_verify_depth_is_time_bounded(design_file):
    r = run("verify", design_file, "--depth", "40", "--jsr-seconds", "0.01")  # words up to 40 need years
    assert r.returncode == 0, r.stderr
    assert "of the requested 40: the time budget ran out" in r.stdout


@pytest.mark.parametrize("lam,code", [(0.99999, 0), (1 - 1e-7, 1)])
def test_synthesize_and_verify_agree_near_the_boundary(tmp_path, lam, code):
    from helpers.systems import near_boundary_spec

    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(near_boundary_spec(lam).to_dict()))
    r = run("synthesize", spec, "-o", tmp_path / "d.json")
    assert r.returncode == code, r.stderr
    if code:
        assert "rates within 1e-06 of 1 are not certified" in r.stderr and not (tmp_path / "d.json").exists()
        return
    assert "loop certified" in r.stdout
    v = run("verify", spec, tmp_path / "d.json")
    assert v.returncode == 0 and v.stdout.startswith("CERTIFIED"), v.stdout


# --- in this process: outputs and inputs checked before any work --------------------------------------------------

def test_cli_refuses_a_huge_samples_at_once(short_fmus, capsys):
    code, out, err = run_cli("simulate", short_fmus["plant.fmu"], short_fmus["regulator.fmu"], "--sigma",
                             "schedule:0=1", "--samples", 10 ** 12, capsys=capsys)
    assert code == 2 and "samples need about" in err and "MemoryError" not in err and out == ""


def test_simulate_checks_sigma_against_the_fmus_modes_before_starting(short_fmus, tmp_path, capsys):
    assert fmu_mode_count(short_fmus["plant.fmu"]) == 2 and fmu_mode_count(short_fmus["regulator.fmu"]) == 2
    code, out, err = run_cli("simulate", short_fmus["plant.fmu"], short_fmus["regulator.fmu"], "--sigma", "1,3",
                             "-o", tmp_path / "r.csv", capsys=capsys)
    assert code == 2 and err.strip() == "swreg: error: sigma at sample 1 is 3, outside the modes 1..2 of plant.fmu"
    assert out == "" and not (tmp_path / "r.csv").exists()


def test_simulate_uses_the_exported_sigma_and_says_so(short_fmus, tmp_path, capsys):
    from cosim.master import switching_table

    np.testing.assert_array_equal(switching_table(short_fmus["switching.fmu"]), SHORT_SIGMA)
    code, out, err = run_cli("simulate", short_fmus["plant.fmu"], short_fmus["regulator.fmu"], "-o",
                             tmp_path / "r.csv", capsys=capsys)
    assert code == 0, err
    assert f"sigma: the table of {short_fmus['switching.fmu']} (20 samples)" in out
    assert read_csv(tmp_path / "r.csv").sigma.tolist() == SHORT_SIGMA


def test_simulate_without_a_signal_is_refused(short_fmus, tmp_path, capsys):
    lone = tmp_path / "lone"
    lone.mkdir()
    for name in ("plant.fmu", "regulator.fmu"):
        (lone / name).write_bytes(Path(short_fmus[name]).read_bytes())
    code, _, err = run_cli("simulate", lone / "plant.fmu", lone / "regulator.fmu", capsys=capsys)
    assert code == 2 and "no switching signal: give --sigma" in err
    code, _, err = run_cli("simulate", short_fmus["plant.fmu"], short_fmus["regulator.fmu"], "--samples", 30,
                           capsys=capsys)
    assert code == 2 and "--samples needs --sigma" in err
    code, _, err = run_cli("simulate", short_fmus["plant.fmu"], short_fmus["regulator.fmu"], "--sigma", "",
                           capsys=capsys)
    assert code == 2 and "--sigma is empty" in err


def test_simulate_checks_every_output_before_writing_any(short_fmus, tmp_path, capsys):
    csv = tmp_path / "f.csv"
    csv.write_text("keep me")
    code, out, err = run_cli("simulate", short_fmus["plant.fmu"], short_fmus["regulator.fmu"], "--force", "-o", csv,
                             "--plot", tmp_path / "x.txt", capsys=capsys)
    assert code == 2 and "x.txt: the file name must end in .png" in err and out == ""
    assert csv.read_text() == "keep me"
    png = tmp_path / "e.png"
    png.write_text("mine")
    code, _, err = run_cli("simulate", short_fmus["plant.fmu"], short_fmus["regulator.fmu"], "--plot", png,
                           capsys=capsys)
    assert code == 2 and "e.png exists already" in err and png.read_text() == "mine"


def test_synthesize_checks_the_output_before_computing(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    code, out, err = run_cli("synthesize", "-o", tmp_path / "file" / "d.json", capsys=capsys)
    assert code == 2 and out == ""  # no solvability report: nothing was computed
    assert err.strip() == f"swreg: error: {tmp_path / 'file'} is not a folder"
    code, out, err = run_cli("synthesize", "-o", tmp_path / "missing" / "d.json", capsys=capsys)
    assert code == 2 and out == "" and "does not exist" in err and ".tmp" not in err


# --- Ctrl-C and internal errors: one line (the doctor command stands for any command) -------------------------------

def test_ctrl_c_is_one_line(monkeypatch, capsys):
    import cosim.doctor

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cosim.doctor, "doctor_report", interrupted)
    code, _, err = run_cli("doctor", capsys=capsys)
    assert code == 130 and err.strip() == "swreg: interrupted"


def test_ctrl_c_inside_an_fmu_is_reported_as_an_interruption(monkeypatch, capsys):
    """pythonfmu turns a KeyboardInterrupt inside the FMU into fmi2Fatal; the CLI still says 'interrupted'."""
    import cosim.doctor
    from plant_fmu.errors import SimulationError

    def fmu_swallows_ctrl_c():
        try:
            signal.raise_signal(signal.SIGINT)  # a real Ctrl-C, answered by the handler main installed
        except KeyboardInterrupt:
            raise SimulationError("co-simulation failed at sample 9853: fmi2SetInteger failed (fatal)") from None

    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # so that main installs its handler
    monkeypatch.setattr(cosim.doctor, "doctor_report", fmu_swallows_ctrl_c)
    monkeypatch.delenv("SWREG_DEBUG", raising=False)
    code, _, err = run_cli("doctor", capsys=capsys)
    assert code == 130 and err.strip() == "swreg: interrupted"


def test_internal_errors_are_one_line_unless_debugging(monkeypatch, capsys):
    import cosim.doctor

    def broken():
        raise RuntimeError("boom")

    monkeypatch.setattr(cosim.doctor, "doctor_report", broken)
    monkeypatch.delenv("SWREG_DEBUG", raising=False)
    code, _, err = run_cli("doctor", capsys=capsys)
    assert code == 3 and err.strip() == ("swreg: internal error (RuntimeError): boom; rerun with SWREG_DEBUG=1 "
                                         "for details")
    monkeypatch.setenv("SWREG_DEBUG", "1")
    assert exc_module.debug_enabled()
    with pytest.raises(RuntimeError, match="boom"):
        run_cli("doctor")


# --- help, version, progress ---------------------------------------------------------------------------------------

def test_version_and_one_output_spelling(capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip().startswith("swreg 0.")
    parser = build_parser()
    for argv in (["synthesize", "-o", "x"], ["synthesize", "--out", "x"], ["reproduce", "--out", "x"],
                 ["export", "d.json", "--out", "x"], ["simulate", "p.fmu", "r.fmu", "--out", "x"]):
        args = parser.parse_args(argv)
        assert "x" in (getattr(args, "out", None), getattr(args, "output", None))
    names = cli_commands(capsys)
    assert {"synthesize", "verify", "reproduce", "export", "simulate", "doctor"} <= set(names)
    for name in names:
        with pytest.raises(SystemExit):
            main([name, "--help"])
        help_text = capsys.readouterr().out
        assert "examples:" in help_text, name
        assert "--output" not in help_text, name


def test_help_default_alpha_is_the_synthesis_default():
    from regulator_fmu.synthesis import DEFAULT_ALPHA

    assert HELP_DEFAULT_ALPHA == DEFAULT_ALPHA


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


# --- issue 16: bad input is exit 2 with one line, never an internal error (exit 3) -------------------------------

def _spec_text(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def spec_text(example_path):
    return example_path.read_text()


@pytest.mark.parametrize("name,mutate,expected", [
    ("big401", lambda t: t.replace('"A": [', '"A": [[' + "1" * 401 + "],", 1), "an integer of 401 digits"),
    ("big5000", lambda t: t.replace('"A": [', '"A": [[' + "1" * 5000 + "],", 1), "an integer of 5000 digits"),
    ("deep", lambda t: "[" * 100000 + "]" * 100000, "is nested too deeply"),
    ("ts", lambda t: t.replace('"sampling_time_s": 0.1', '"sampling_time_s": 1e307', 1),
     "last longer than a float can hold"),
    ("nan", lambda t: t.replace('"published": {', '"published": {"bad": NaN, ', 1), "NaN is not a JSON number"),
    ("dup", lambda t: t.replace('"sampling_time_s"', '"sampling_time_s": 1, "sampling_time_s"', 1),
     "the key 'sampling_time_s' appears twice in one object"),
])
def test_bad_spec_files_are_exit_2(tmp_path, spec_text, name, mutate, expected):
    text = mutate(spec_text)
    assert text != spec_text
    r = run("synthesize", _spec_text(tmp_path, f"{name}.json", text), "-o", tmp_path / "d.json")
    assert r.returncode == 2 and r.stdout == "", r.stderr
    assert r.stderr.count("\n") == 1 and expected in r.stderr and "internal error" not in r.stderr


def test_bad_design_files_are_exit_2(tmp_path, design_file):
    d = json.loads(design_file.read_text())
    d["modes"]["1"]["K"][0][0] = 1e300
    (tmp_path / "big.json").write_text(json.dumps(d))
    r = run("verify", tmp_path / "big.json")
    assert r.returncode == 2 and "entries beyond 1e+15 in magnitude are refused" in r.stderr
    d = json.loads(design_file.read_text())
    d["version"] = 99
    (tmp_path / "v99.json").write_text(json.dumps(d))
    r = run("verify", tmp_path / "v99.json")
    assert r.returncode == 2 and "has version 99; this swreg reads version 1 design files" in r.stderr


@pytest.mark.parametrize("value", ["-1", "nan", "inf"])
def test_jsr_seconds_must_be_positive_and_finite(design_file, value):
    r = run("verify", design_file, f"--jsr-seconds={value}")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip() == f"swreg: error: --jsr-seconds must be a positive finite number of seconds; got " \
                               f"{float(value)!r}"


def test_bad_blas_thread_count_and_empty_output_are_one_line(tmp_path, design_file):
    import os

    env = dict(os.environ, SWREG_BLAS_THREADS="many")
    r = subprocess.run([sys.executable, "-m", "cosim", "verify", str(design_file)], capture_output=True, text=True,
                       env=env, timeout=600)
    assert r.returncode == 2 and r.stderr.strip() == ("swreg: error: SWREG_BLAS_THREADS must be a number of threads "
                                                      "(0 leaves BLAS alone); got 'many'")
    for args in (("synthesize", "-o", ""), ("simulate", "p.fmu", "r.fmu", "-o", "")):
        r = run(*args, cwd=tmp_path)
        assert r.returncode == 2 and r.stderr.strip() == "swreg: error: an output file name is empty"
    r = run("export", design_file, "-o", "", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.strip() == "swreg: error: the output folder name is empty"
    assert list(tmp_path.iterdir()) == []


def test_force_never_replaces_a_fifo_and_inputs_are_named_as_what_they_are(tmp_path):
    import os

    os.mkfifo(tmp_path / "myfifo")
    r = run("synthesize", "-o", tmp_path / "myfifo", "--force")
    assert r.returncode == 2 and r.stderr.strip() == (f"swreg: error: {tmp_path / 'myfifo'} is a named pipe (FIFO); "
                                                      "swreg replaces only regular files, even with --force")
    assert (tmp_path / "myfifo").is_fifo()
    r = run("synthesize", tmp_path / "myfifo", "-o", tmp_path / "d.json")
    assert r.returncode == 2 and "is a named pipe (FIFO), not a file" in r.stderr
    r = run("simulate", tmp_path, tmp_path / "myfifo")
    assert r.returncode == 2 and r.stderr.strip() == f"swreg: error: FMU file {tmp_path} is a folder, not a file"


def test_a_second_export_into_a_folder_in_use_fails_at_once(tmp_path, design_file):
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom plant_fmu.files import OutputFolder\n"
                               f"with OutputFolder({str(out)!r}, ('x',)) as f:\n    print('claimed', flush=True)\n"
                               "    sys.stdin.readline()\n    f['x'].write_text('x')\n"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "claimed"
        r = run("export", design_file, "-o", out)
        assert r.returncode == 2 and r.stderr.strip() == (f"swreg: error: output folder {out} is in use by another "
                                                          "swreg run; wait for it to end or choose another folder")
    finally:
        holder.communicate("go\n", timeout=60)
    assert holder.returncode == 0 and sorted(p.name for p in out.iterdir()) == ["x"]


def test_doctor_fails_when_the_default_backend_cannot_build(monkeypatch, capsys):
    # no cross toolchain (zig would build every platform, the host's too) and a C compiler that is not there
    monkeypatch.setattr("plant_fmu.fmi.native.find_cross_compiler", lambda: None)
    monkeypatch.setenv("CC", "/nonexistent/cc")
    code, out, _ = run_cli("doctor", capsys=capsys)
    assert code == 1
    assert "# problem: the default backend cannot build FMUs: the C compiler CC='/nonexistent/cc' was not found" \
        in out


def test_the_parser_is_built_from_one_table_of_commands(capsys):
    from cosim.cli import COMMANDS, build_parser

    parser = build_parser()
    names = [name for name, *_ in COMMANDS]
    assert names == ["synthesize", "verify", "reproduce", "export", "simulate", "doctor"]
    for name, _, examples, arguments, _ in COMMANDS:
        with pytest.raises(SystemExit):
            parser.parse_args([name, "--help"])
        text = capsys.readouterr().out
        assert "examples:" in text and all(e in text for e in examples)
        for flags, _ in arguments:
            assert flags[0] in text or flags[0] in ("spec", "files", "design", "plant", "regulator")
    args = parser.parse_args(["reproduce", "-o", "x", "--fmi-version", "3", "--xg0", "1,2"])
    assert (args.out, args.fmi_version, args.xg0, args.backend) == ("x", 3, [1.0, 2.0], "native")
