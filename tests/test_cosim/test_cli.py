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
