"""All-or-nothing output: plant_fmu.files (check every target first, commit by rename, the usual mode)."""

import pytest

from plant_fmu.errors import OutputError
from plant_fmu.files import atomic_write, check_targets, file_mode, staged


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
