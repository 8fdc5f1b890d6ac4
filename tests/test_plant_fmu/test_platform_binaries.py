"""Every native FMU carries the five platforms' binaries, portable: checked structurally with lief.

- ELF (x86-64 and aarch64 Linux): the right machine, NEEDED only libc/libm, GLIBC symbol versions <= 2.17,
  only FMI functions exported;
- PE (x86-64 Windows): AMD64, imports only KERNEL32 and the C runtime DLLs, exports only FMI functions;
- Mach-O (x86-64 and arm64 macOS): the right CPU, links only libSystem, exports only FMI functions.

Running them is tested in tests/test_cosim/test_platform_runs.py (wine, qemu-user).
"""

import re
import warnings
import zipfile

import pytest

from plant_fmu import FMUError
from plant_fmu.fmi import native
from plant_fmu.fmi.platforms import PLATFORMS, PlatformWarning, host_platform, parse_platforms

FOLDERS = {2: ["aarch64-darwin", "aarch64-linux", "darwin64", "linux64", "win64"],
           3: ["aarch64-darwin", "aarch64-linux", "x86_64-darwin", "x86_64-linux", "x86_64-windows"]}
# the C runtime a Windows binary may import: the UCRT (through its api-ms-win-crt-* forwarders), or msvcrt
CRT_DLL = re.compile(r"^(api-ms-win-crt-[a-z]+-l1-1-0|ucrtbase|msvcrt)\.dll$", re.IGNORECASE)
# symbols every Mach-O dylib exports, defined by the linker itself, not by the code
MACHO_LINKER_SYMBOLS = {"__mh_dylib_header", "___dso_handle"}

needs_zig = pytest.mark.skipif(native.find_cross_compiler() is None,
                               reason="needs the cross C toolchain (pip install ziglang)")


def _lief():
    lief = pytest.importorskip("lief", reason="needs lief (pip install '.[test]')")
    lief.logging.disable()
    return lief


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def all_platforms_fmu(request, tmp_path_factory, example_spec):
    if native.find_cross_compiler() is None:
        pytest.skip("needs the cross C toolchain (pip install ziglang)")
    from plant_fmu.models.plant import build_plant_fmu

    out = tmp_path_factory.mktemp(f"all{request.param}")
    path = build_plant_fmu(example_spec, out / "plant.fmu", fmi_version=request.param, platforms="all")
    unzip = out / "unzipped"
    with zipfile.ZipFile(path) as z:
        z.extractall(unzip)
        names = z.namelist()
    return request.param, unzip, names


@needs_zig
def test_five_platform_folders_and_sources_stay(all_platforms_fmu):
    version, unzip, names = all_platforms_fmu
    binaries = sorted(n for n in names if n.startswith("binaries/"))
    ext = {"linux": ".so", "windows": ".dll", "darwin": ".dylib"}
    expected = sorted(f"binaries/{p.binary_dir(version)}/swreg_plant{ext[p.os]}" for p in PLATFORMS.values())
    assert binaries == expected
    assert sorted({n.split("/")[1] for n in binaries}) == FOLDERS[version]
    assert "sources/buildDescription.xml" in names and "sources/plant.c" in names


def _fmi_names(version):
    return re.compile(rf"^fmi{version}[A-Z][A-Za-z0-9]*$")


@needs_zig
@pytest.mark.parametrize("tuple_", ["x86_64-linux", "aarch64-linux"])
def test_elf_portable(all_platforms_fmu, tuple_):
    lief = _lief()
    version, unzip, _ = all_platforms_fmu
    p = PLATFORMS[tuple_]
    b = lief.parse(str(unzip / p.binary_path(version, "swreg_plant")))
    assert isinstance(b, lief.ELF.Binary)
    machine = {"x86_64-linux": lief.ELF.ARCH.X86_64, "aarch64-linux": lief.ELF.ARCH.AARCH64}[tuple_]
    assert b.header.machine_type == machine
    assert set(b.libraries) <= {"libc.so.6", "libm.so.6"}
    versions = {a.name for r in b.symbols_version_requirement for a in r.get_auxiliary_symbols()}
    glibc = [tuple(int(x) for x in v.split("_", 1)[1].split(".")) for v in versions if v.startswith("GLIBC_")]
    assert glibc and max(glibc) <= (2, 17), versions
    assert versions == {v for v in versions if v.startswith("GLIBC_")}
    exported = {s.name for s in b.exported_symbols}
    assert exported and all(_fmi_names(version).match(n) for n in exported), exported - {
        n for n in exported if _fmi_names(version).match(n)}


@needs_zig
def test_pe_portable(all_platforms_fmu):
    lief = _lief()
    version, unzip, _ = all_platforms_fmu
    b = lief.parse(str(unzip / PLATFORMS["x86_64-windows"].binary_path(version, "swreg_plant")))
    assert isinstance(b, lief.PE.Binary) and b.header.machine == lief.PE.Header.MACHINE_TYPES.AMD64
    dlls = [i.name for i in b.imports]
    assert any(d.lower() == "kernel32.dll" for d in dlls)
    assert all(d.lower() == "kernel32.dll" or CRT_DLL.match(d) for d in dlls), dlls
    exported = {e.name for e in b.get_export().entries}
    assert exported and all(_fmi_names(version).match(n) for n in exported), exported
    assert "fmi%dDoStep" % version in exported


@needs_zig
@pytest.mark.parametrize("tuple_", ["x86_64-darwin", "aarch64-darwin"])
def test_macho_portable(all_platforms_fmu, tuple_):
    lief = _lief()
    version, unzip, _ = all_platforms_fmu
    p = PLATFORMS[tuple_]
    b = lief.parse(str(unzip / p.binary_path(version, "swreg_plant")))
    assert isinstance(b, lief.MachO.Binary)
    cpu = {"x86_64-darwin": lief.MachO.Header.CPU_TYPE.X86_64, "aarch64-darwin": lief.MachO.Header.CPU_TYPE.ARM64}
    assert b.header.cpu_type == cpu[tuple_]
    own = f"@rpath/swreg_plant{p.extension}"  # LC_ID_DYLIB, listed by lief among the libraries
    assert [lib.name for lib in b.libraries if lib.name != own] == ["/usr/lib/libSystem.B.dylib"]
    exported = {s.name for s in b.exported_symbols} - MACHO_LINKER_SYMBOLS
    assert exported and all(n.startswith("_") and _fmi_names(version).match(n[1:]) for n in exported), exported


def test_platforms_parsed():
    assert [p.tuple for p in parse_platforms("all")][0] == host_platform().tuple or \
        host_platform().tuple not in PLATFORMS
    assert {p.tuple for p in parse_platforms("all")} == set(PLATFORMS)
    assert parse_platforms("host") == (host_platform(),)
    assert [p.tuple for p in parse_platforms("win64, aarch64-linux")] == ["x86_64-windows", "aarch64-linux"] or \
        host_platform().tuple in ("x86_64-windows", "aarch64-linux")
    with pytest.raises(FMUError, match="unknown platform 'sparc-solaris'"):
        parse_platforms("sparc-solaris")


def test_env_default(monkeypatch):
    monkeypatch.setenv("SWREG_PLATFORMS", "host")
    assert parse_platforms(None) == (host_platform(),)
    monkeypatch.delenv("SWREG_PLATFORMS")
    assert len(parse_platforms(None)) == len(PLATFORMS)


def test_without_cross_toolchain_host_only_with_one_warning(monkeypatch, tmp_path, example_spec):
    """The host C compiler builds this machine's binary; one warning names what was left out."""
    from plant_fmu.models.switching import build_switching_fmu

    try:
        native.find_compiler()
    except FMUError:
        pytest.skip("needs a host C compiler")
    monkeypatch.setattr(native, "find_cross_compiler", lambda: None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path = build_switching_fmu([1, 2, 1], 0.1, tmp_path / "switching.fmu", platforms="all")
    lines = [str(w.message) for w in caught if issubclass(w.category, PlatformWarning)]
    assert len(lines) == 1 and "pip install ziglang" in lines[0] and "x86_64-windows" in lines[0]
    binaries = [n for n in zipfile.ZipFile(path).namelist() if n.startswith("binaries/")]
    assert binaries == [host_platform().binary_path(2, "swreg_switching")]
