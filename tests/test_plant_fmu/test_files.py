"""plant_fmu.files and plant_fmu.inputs: special files, output folders claimed and swapped in whole, strict JSON."""

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from plant_fmu import files
from plant_fmu.errors import OutputError, SpecError
from plant_fmu.files import (OutputFolder, atomic_write, check_out_dir, check_target, check_targets, file_mode,
                             force_hint, staged)
from plant_fmu.inputs import MAX_INT_DIGITS, check_input, read_json
from plant_fmu.signals import _cgroup_left, available_memory, memory_limits

NAMES = ("a.txt", "b.txt")


def _leftovers(folder):
    return sorted(p.name for p in Path(folder).iterdir() if p.name.startswith(".swreg"))


# --- special files --------------------------------------------------------------------------------------------

def test_force_never_replaces_a_fifo_or_a_device(tmp_path):
    fifo = tmp_path / "myfifo"
    os.mkfifo(fifo)
    for target in (fifo, Path("/dev/null")):
        with pytest.raises(OutputError) as info:
            check_target(target, force=True)
        assert str(info.value).count(";") == 1 and "swreg replaces only regular files" in str(info.value)
    assert "named pipe" in _message(lambda: check_target(fifo, force=True))
    assert "character device" in _message(lambda: check_target("/dev/null", force=True))
    with pytest.raises(OutputError, match="named pipe"):
        files.atomic_write(fifo, "x", force=True)
    assert fifo.is_fifo()  # still the FIFO
    regular = tmp_path / "r.txt"
    regular.write_text("old")
    files.atomic_write(regular, "new", force=True)  # a regular file is still replaced
    assert regular.read_text() == "new"


def _message(call):
    with pytest.raises(OutputError) as info:
        call()
    return str(info.value)


def test_a_folder_or_a_pipe_given_as_input_is_named_as_what_it_is(tmp_path):
    os.mkfifo(tmp_path / "pipe")
    (tmp_path / "dir").mkdir()
    assert _message(lambda: check_input(tmp_path / "pipe", "spec file")).endswith("is a named pipe (FIFO), not a file")
    assert _message(lambda: check_input(tmp_path / "dir", "FMU file")).endswith("is a folder, not a file")
    assert _message(lambda: check_input(tmp_path / "none", "spec file")).endswith("does not exist")


def test_one_sentence_for_a_problem_shared_by_every_output(tmp_path):
    targets = [tmp_path / "missing" / f"f{k}.txt" for k in range(8)]
    msg = _message(lambda: check_targets(targets))
    assert msg == f"folder {tmp_path / 'missing'} does not exist"  # once, not 8 times


def test_empty_output_names_are_refused(tmp_path):
    assert _message(lambda: check_target("")) == "an output file name is empty"
    assert _message(lambda: check_out_dir("")) == "the output folder name is empty"


def test_refusals_name_overwrite_in_the_api_and_force_on_the_command_line(tmp_path):
    (tmp_path / "a.txt").write_text("x")
    assert "(use overwrite=True)" in _message(lambda: check_target(tmp_path / "a.txt"))
    old = force_hint()
    try:
        force_hint("--force")
        assert "(use --force)" in _message(lambda: check_target(tmp_path / "a.txt"))
    finally:
        force_hint(old)


# --- output folders ------------------------------------------------------------------------------------------

def test_a_new_output_folder_appears_whole_with_the_usual_mode(tmp_path):
    out = tmp_path / "new" / "out"
    with OutputFolder(out, NAMES) as folder:
        for name in NAMES:
            folder[name].write_text(name)
        assert not out.exists() or not any(out.iterdir())  # nothing visible before the end
    assert sorted(p.name for p in out.iterdir()) == list(NAMES)
    assert out.stat().st_mode & 0o777 == 0o777 & ~_umask()  # as mkdir makes it (mkdtemp would give 0700)
    assert all((out / n).stat().st_mode & 0o777 == file_mode() for n in NAMES)
    assert _leftovers(tmp_path / "new") == []


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_failure_leaves_no_folder_and_no_staging(tmp_path):
    out = tmp_path / "new" / "out"
    with pytest.raises(RuntimeError), OutputFolder(out, NAMES) as folder:
        folder["a.txt"].write_text("a")
        raise RuntimeError("half-way")
    assert not (tmp_path / "new").exists()  # the folders this run created are gone too
    with pytest.raises(OutputError, match="not written: .*b.txt"), OutputFolder(out, NAMES) as folder:
        folder["a.txt"].write_text("a")
    assert not (tmp_path / "new").exists()


def test_a_second_writer_of_the_same_folder_fails_at_once(tmp_path):
    out = tmp_path / "out"
    with OutputFolder(out, NAMES) as first:
        # another process (a second swreg run) cannot claim it
        code = (f"from plant_fmu.files import OutputFolder\nwith OutputFolder({str(out)!r}, ('c.txt',)) as f:\n"
                "    pass\n")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
        assert r.returncode != 0
        assert f"output folder {out} is in use by another swreg run" in r.stderr
        for name in NAMES:
            first[name].write_text("first")
    assert sorted(p.name for p in out.iterdir()) == list(NAMES)


def test_force_into_an_existing_folder_keeps_its_identity_and_the_users_files(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    (out / "sub").mkdir()
    (out / "a.txt").write_text("old a")
    inode = out.stat().st_ino
    with pytest.raises(OutputError, match="not empty"):
        OutputFolder(out, NAMES)
    with OutputFolder(out, NAMES, force=True) as folder:
        for name in NAMES:
            folder[name].write_text("new " + name)
    assert out.stat().st_ino == inode
    assert (out / "mine.txt").read_text() == "keep me" and (out / "sub").is_dir()
    assert (out / "a.txt").read_text() == "new a.txt" and (out / "b.txt").read_text() == "new b.txt"
    assert _leftovers(out) == [] and _leftovers(tmp_path) == []


def test_force_refuses_to_replace_a_non_regular_file_of_its_own_name(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / "a.txt")
    with pytest.raises(OutputError, match="a.txt is a named pipe"):
        OutputFolder(out, NAMES, force=True)


def test_a_rename_failing_half_way_puts_the_old_files_back(tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.txt").write_text("old a")
    (out / "b.txt").write_text("old b")
    real = os.replace
    calls = []

    def failing(src, dst):
        calls.append(dst)
        if Path(dst).name == "b.txt":
            raise OSError(errno.EIO, "I/O error", str(dst))
        return real(src, dst)

    monkeypatch.setattr(files.os, "replace", failing)
    with pytest.raises(OutputError, match=r"cannot write .*out: I/O error"), \
            OutputFolder(out, NAMES, force=True) as folder:
        for name in NAMES:
            folder[name].write_text("new")
    monkeypatch.undo()
    assert (out / "a.txt").read_text() == "old a" and (out / "b.txt").read_text() == "old b"
    assert _leftovers(out) == []


def test_disk_full_names_the_target_not_the_staging_path(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(OutputError) as info, OutputFolder(out, NAMES) as folder:
        raise OSError(errno.ENOSPC, "No space left on device", str(folder["b.txt"]))
    assert str(info.value) == f"cannot write {out / 'b.txt'}: No space left on device"
    # a file written through atomic_write by a function that fails the same way
    def full(tmp):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp))

    msg = _message(lambda: files.atomic_write(tmp_path / "r.csv", full))
    assert msg == f"cannot write {tmp_path / 'r.csv'}: No space left on device" and ".swreg" not in msg
    assert _leftovers(tmp_path) == []


# --- JSON ------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("text,expected", [
    ('{"a": 1, "b": {"c": 2, "c": 3}}', "the key 'c' appears twice in one object"),
    ("[" + "1" * (MAX_INT_DIGITS + 1) + "]", f"an integer of {MAX_INT_DIGITS + 1} digits is too large"),
    ("[" + "1" * 5000 + "]", "an integer of 5000 digits is too large"),
    ("[" * 100000 + "]" * 100000, "is nested too deeply"),
    ('{"x": NaN}', "NaN is not a JSON number"),
    ('{"x": -Infinity}', "-Infinity is not a JSON number"),
    ('{"x": ', "is not valid JSON"),
])
def test_read_json_refuses_in_one_line(tmp_path, text, expected):
    path = tmp_path / "f.json"
    path.write_text(text)
    with pytest.raises(SpecError) as info:
        read_json(path, "spec file", SpecError)
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_read_json_reads_what_json_reads(tmp_path):
    data = {"a": [1, 2.5, -3], "b": {"c": None, "d": "x"}, "e": 10 ** 300}
    (tmp_path / "f.json").write_text(json.dumps(data))
    assert read_json(tmp_path / "f.json", "spec file") == data
    (tmp_path / "bad.json").write_bytes(b'{"a": "\xff"}')
    assert "not UTF-8" in _message(lambda: read_json(tmp_path / "bad.json", "spec file"))


# --- memory ----------------------------------------------------------------------------------------------------

def test_cgroup_limits_v2_and_v1(tmp_path):
    v2 = tmp_path / "v2"
    (v2 / "app" / "job").mkdir(parents=True)
    (v2 / "app" / "memory.max").write_text("3000000000\n")
    (v2 / "app" / "memory.current").write_text("1000000000\n")
    (v2 / "app" / "job" / "memory.max").write_text("max\n")
    (v2 / "app" / "job" / "memory.current").write_text("500000000\n")
    (tmp_path / "cg2").write_text("0::/app/job\n")
    assert _cgroup_left(tmp_path / "cg2", v2) == 2_000_000_000  # the parent's limit binds
    v1 = tmp_path / "v1" / "memory" / "grp"
    v1.mkdir(parents=True)
    (v1 / "memory.limit_in_bytes").write_text("1000000000\n")
    (v1 / "memory.usage_in_bytes").write_text("400000000\n")
    (tmp_path / "cg1").write_text("5:cpu:/\n4:memory:/grp\n")
    assert _cgroup_left(tmp_path / "cg1", tmp_path / "v1") == 600_000_000
    (tmp_path / "cg0").write_text("4:memory:/none\n")
    assert _cgroup_left(tmp_path / "cg0", tmp_path / "v1") is None


def test_available_memory_honours_ulimit_v():
    code = ("import resource; resource.setrlimit(resource.RLIMIT_AS, (2 * 1024 ** 3, resource.RLIM_INFINITY)); "
            "from plant_fmu.signals import memory_limits, available_memory; "
            "m = memory_limits(); print(next(iter(m)), m['ulimit -v'] == available_memory(), m['ulimit -v'], sep='|')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    which, same, left = r.stdout.strip().split("|")
    assert which == "ulimit -v" and same == "True" and 0 < int(left) < 2 * 1024 ** 3



def test_available_memory_is_the_tightest_limit(monkeypatch):
    from plant_fmu import signals

    monkeypatch.setattr(signals, "_free_ram", lambda: 8 << 30)
    monkeypatch.setattr(signals, "_address_space_left", lambda: None)
    monkeypatch.setattr(signals, "_cgroup_left", lambda: 3 << 30)
    assert memory_limits() == {"cgroup limit": 3 << 30, "free memory": 8 << 30}
    assert available_memory() == 3 << 30
    monkeypatch.setattr(signals, "_cgroup_left", lambda: None)
    monkeypatch.setattr(signals, "_free_ram", lambda: None)
    assert memory_limits() == {} and available_memory() is None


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
