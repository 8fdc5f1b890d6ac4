import json
import subprocess
import sys

import pytest

from helpers.systems import different_steady_states


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def design_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    r = run("synthesize", "-o", d / "design.json")
    assert r.returncode == 0, r.stderr
    assert "condition (i)" in r.stdout and "solvable" in r.stdout
    return d / "design.json"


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
    assert "CERTIFIED" in r.stdout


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
    r = run("verify", design_file, "--depth", "40", "--jsr-seconds", "0.5")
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


def test_doctor_fails_when_the_default_backend_cannot_build():
    import os

    env = dict(os.environ, CC="/nonexistent/cc")
    r = subprocess.run([sys.executable, "-m", "cosim", "doctor"], capture_output=True, text=True, env=env,
                       timeout=120)
    assert r.returncode == 1
    assert "# problem: the default backend cannot build FMUs: the C compiler CC='/nonexistent/cc' was not found" \
        in r.stdout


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
