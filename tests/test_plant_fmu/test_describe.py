"""describe_fmu: the one reader of an FMU's modelDescription, checked against the XML read independently here."""

import dataclasses
import io
import json
import re
import subprocess
import sys
import zipfile
from xml.etree import ElementTree as ET

import pytest

from plant_fmu import FMUError
from plant_fmu.fmi.describe import FMUDescription, describe_fmu, written_by_swreg
from plant_fmu.models.plant import build_plant_fmu
from plant_fmu.models.switching import build_switching_fmu
from regulator_fmu.models.regulator import build_regulator_fmu


def _xml(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml")), z.namelist()


def _variables(root):
    """``{name: (vr, causality, type tag)}`` straight from the XML (FMI 2.0 ScalarVariable or FMI 3.0 elements)."""
    out = {}
    for v in root.find("ModelVariables"):
        tag = v[0].tag if v.tag == "ScalarVariable" else v.tag
        out[v.get("name")] = (int(v.get("valueReference")), v.get("causality", "local"), tag)
    return out


@pytest.fixture(scope="module")
def built(tmp_path_factory, backend, example_spec, example_design):
    """Plant, regulator and switching FMUs of each backend (FMI 2.0), and native FMI 3.0 ones."""
    out = {}
    versions = (2, 3) if backend == "native" else (2,)
    for v in versions:
        d = tmp_path_factory.mktemp(f"{backend}{v}")
        out[v] = {"plant": build_plant_fmu(example_spec, d / "plant.fmu", backend=backend, fmi_version=v),
                  "regulator": build_regulator_fmu(example_design, d / "regulator.fmu", backend=backend,
                                                   fmi_version=v),
                  "switching": build_switching_fmu(example_spec.experiment.sigma, example_spec.sampling_time,
                                                   d / "switching.fmu", example_spec.n_modes, backend=backend,
                                                   fmi_version=v)}
    return out


def test_description_matches_the_xml(built, backend, example_spec, example_design):
    for version, paths in built.items():
        for role, path in paths.items():
            d = describe_fmu(path)
            root, names = _xml(path)
            assert d.fmi_version == root.get("fmiVersion") == f"{version}.0"
            assert d.guid == root.get("guid" if version == 2 else "instantiationToken")
            assert d.model_identifier == root.find("CoSimulation").get("modelIdentifier") and d.co_simulation
            assert d.generation_tool == root.get("generationTool") and d.swreg
            assert {n: (v.value_reference, v.causality, v.type) for n, v in d.variables.items()} == _variables(root)
            assert list(d.variables) == list(_variables(root))  # declaration order
            assert d.step_size == d.ts == pytest.approx(example_spec.sampling_time, abs=0)
            assert d.has_event_mode == (version == 3)
            assert d.platforms and all(any(n.startswith(f"binaries/{p}/") for n in names) for p in d.platforms)
            assert d.has_sources == any(n.startswith("sources/") for n in names)
            assert d.path == str(path)
    sizes = {"plant": {"u": example_spec.m, "e": example_spec.p, "y": example_spec.p, "r": example_spec.p,
                       "x0": example_spec.n, "xg0": example_spec.ng, "sigma": 1},
             "regulator": {"e": example_spec.p, "u": example_spec.m, "xr0": example_design.nr, "sigma": 1},
             "switching": {"sigma": 1, "samples": 1}}
    for paths in built.values():
        for role, path in paths.items():
            d = describe_fmu(path)
            assert {g: len(d.groups.get(g, ())) for g in sizes[role]} == sizes[role]
            assert all(d.count(g) == k for g, k in sizes[role].items())
            assert d.variables["sigma"].causality == ("output" if role == "switching" else "input")
            assert d.n_modes == (None if role == "switching" else example_spec.n_modes)


def test_description_is_frozen_and_serializable(built):
    d = describe_fmu(built[2]["plant"])
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.guid = "x"
    with pytest.raises(TypeError):
        d.variables["e[1]"] = None
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.variables["e[1]"].value_reference = 0
    data = json.loads(json.dumps(d.to_dict()))
    assert data["fmi_version"] == "2.0" and data["swreg"] is True and data["n_modes"] == d.n_modes
    assert [v["name"] for v in data["variables"]] == list(d.variables)
    assert "FMI 2.0 Co-Simulation" in d.text() and "written by swreg" in d.text()


def test_reads_an_fmu_in_memory(built):
    path = built[2]["regulator"]
    d = describe_fmu(io.BytesIO(path.read_bytes()))
    assert d.path == "<memory>" and d.guid == describe_fmu(path).guid


def test_who_wrote_it():
    assert written_by_swreg("swreg 0.2.0", None) and written_by_swreg("swreg", "")
    assert written_by_swreg("PythonFMU 0.7.0", "swreg") and not written_by_swreg("PythonFMU 0.7.0", "someone")
    assert not written_by_swreg("swregister 1.0", None) and not written_by_swreg(None, None)


def _rewrite(src, dest, edit):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                data = edit(data)
            if data is not None:
                zout.writestr(item, data)
    return dest


def test_foreign_fmu_is_not_swregs(built, tmp_path):
    path = _rewrite(built[2]["plant"], tmp_path / "other.fmu",
                    lambda xml: re.sub(rb'generationTool="[^"]*"', b'generationTool="OtherTool 1.0"', xml))
    d = describe_fmu(path)
    assert d.generation_tool.startswith("OtherTool") and not d.swreg


def test_bad_files_get_one_line(built, tmp_path):
    with pytest.raises(FMUError, match="does not exist"):
        describe_fmu(tmp_path / "none.fmu")
    (tmp_path / "text.fmu").write_text("not a zip")
    with pytest.raises(FMUError, match=r"text.fmu is not a readable FMU: File is not a zip file"):
        describe_fmu(tmp_path / "text.fmu")
    empty = _rewrite(built[2]["plant"], tmp_path / "empty.fmu", lambda xml: None)
    with pytest.raises(FMUError, match="empty.fmu is not a readable FMU: .*modelDescription.xml"):
        describe_fmu(empty)
    invalid = _rewrite(built[2]["plant"], tmp_path / "invalid.fmu",
                       lambda xml: xml.replace(b'causality="input"', b'causality="sideways"', 1))
    with pytest.raises(FMUError, match="invalid.fmu is not a readable FMU: .*sideways") as err:
        describe_fmu(invalid)
    assert "\n" not in str(err.value)


def test_describe_is_base_layer():
    """plant_fmu.fmi.describe imports nothing from the design or run layers."""
    code = ("import sys, plant_fmu.fmi.describe; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'cosim', 'regulator_fmu'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    assert FMUDescription.__module__ == "plant_fmu.fmi.describe"
