"""The closed loop on the FMUs' other platforms, each run by a C host built by the same toolchain:
Windows DLLs under wine, aarch64 Linux binaries under qemu-user; matched to the numpy loop to 1e-12.

Every test skips, with the reason, when the cross toolchain (ziglang), wine or qemu-user is missing
(``.ci/run`` installs them: ``apt-get install wine64 qemu-user libc6-arm64-cross``).
"""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cosim.reference.loop import simulate_closed_loop

TOL = 1e-12
WINE = next((w for w in ("/usr/lib/wine/wine64", shutil.which("wine64"), shutil.which("wine")) if w and
             os.access(w, os.X_OK)), None)
QEMU = shutil.which("qemu-aarch64") or shutil.which("qemu-aarch64-static")
ARM64_SYSROOT = Path("/usr/aarch64-linux-gnu")


def _zig_available():
    from plant_fmu.fmi.native import find_cross_compiler

    return find_cross_compiler() is not None


needs_zig = pytest.mark.skipif(not _zig_available(), reason="needs the cross C toolchain (pip install ziglang)")
needs_wine = pytest.mark.skipif(WINE is None, reason="needs wine (apt-get install wine64)")
needs_qemu = pytest.mark.skipif(QEMU is None or not (ARM64_SYSROOT / "lib").is_dir(),
                                reason="needs qemu-user and the arm64 C library (apt-get install qemu-user "
                                       "libc6-arm64-cross)")


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def cross_fmus(request, tmp_path_factory, example_spec, example_design):
    """Plant and regulator FMUs with the Windows and aarch64 Linux binaries (and the host's)."""
    if not _zig_available():
        pytest.skip("needs the cross C toolchain (pip install ziglang)")
    from plant_fmu.models.plant import build_plant_fmu
    from regulator_fmu.models.regulator import build_regulator_fmu

    out = tmp_path_factory.mktemp(f"cross{request.param}")
    platforms = "host,x86_64-windows,aarch64-linux"
    plant = build_plant_fmu(example_spec, out / "plant.fmu", fmi_version=request.param, platforms=platforms)
    reg = build_regulator_fmu(example_design, out / "regulator.fmu", fmi_version=request.param, platforms=platforms)
    return request.param, plant, reg


@pytest.fixture(scope="session")
def wine_prefix():
    """The wine prefix: ``$SWREG_WINEPREFIX``, else one kept in the user's cache beside zig's and swreg's
    binary caches (creating a prefix takes about 160 s on a 2-core machine; reusing one, about 1 s)."""
    given = os.environ.get("SWREG_WINEPREFIX")
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    prefix = Path(given) if given else cache / "swreg" / "wineprefix"
    prefix.mkdir(parents=True, exist_ok=True)
    return prefix


def _sigma():
    return np.random.default_rng(14).integers(1, 3, size=60)


def _run(cmd, env=None):
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    return np.array([[float(v) for v in line.split()] for line in r.stdout.strip().splitlines()
                     if line[:1].isdigit()])


def _check(rows, spec, design, sigma):
    assert rows.shape == (len(sigma), 1 + spec.p) and list(rows[:, 0]) == list(range(len(sigma)))
    ref = simulate_closed_loop(spec, design, sigma)
    np.testing.assert_allclose(rows[:, 1:], ref.e, rtol=0, atol=TOL)


def _host(version, tmp_path, platform):
    from cosim.interop.c_host import HOST3_SOURCE, HOST_SOURCE, compile_host

    name = f"swreg_fmi{version}_host" + (".exe" if "windows" in platform else "")
    return compile_host(HOST_SOURCE if version == 2 else HOST3_SOURCE, tmp_path / name, platform)


@needs_zig
@needs_wine
def test_windows_dlls_under_wine_equal_numpy(cross_fmus, tmp_path, wine_prefix, example_spec, example_design):
    """binaries/win64 (FMI 3: x86_64-windows) loaded by a Windows C host (LoadLibrary), run by wine."""
    from cosim.interop.c_host import write_host_config

    version, plant, reg = cross_fmus
    exe = _host(version, tmp_path, "x86_64-windows")
    sigma = _sigma()
    cfg = write_host_config(plant, reg, sigma, tmp_path)
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": os.environ.get("HOME", "/root"),
           "WINEPREFIX": str(wine_prefix), "WINEDEBUG": "-all", "WINEDLLOVERRIDES": "mscoree,mshtml="}
    _check(_run([WINE, str(exe), str(cfg)], env=env), example_spec, example_design, sigma)


@needs_zig
@needs_qemu
def test_aarch64_linux_under_qemu_equals_numpy(cross_fmus, tmp_path, example_spec, example_design):
    """binaries/aarch64-linux loaded by an aarch64 C host (dlopen, glibc 2.17 target), run by qemu-user."""
    from cosim.interop.c_host import write_host_config

    version, plant, reg = cross_fmus
    exe = _host(version, tmp_path, "aarch64-linux")
    sigma = _sigma()
    cfg = write_host_config(plant, reg, sigma, tmp_path)
    _check(_run([QEMU, "-L", str(ARM64_SYSROOT), str(exe), str(cfg)]), example_spec, example_design, sigma)


@needs_zig
def test_host_platform_built_by_zig_equals_numpy(cross_fmus, tmp_path, example_spec, example_design):
    """The x86-64 Linux binary of the same export (zig, glibc 2.17) through the host-compiled C host."""
    from cosim.interop.c_host import write_host_config
    from plant_fmu.fmi.platforms import PLATFORMS, host_platform

    if host_platform().tuple not in PLATFORMS or shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("needs a host C compiler on one of the five platforms")
    version, plant, reg = cross_fmus
    exe = _host(version, tmp_path, "host")
    sigma = _sigma()
    cfg = write_host_config(plant, reg, sigma, tmp_path)
    _check(_run([str(exe), str(cfg)]), example_spec, example_design, sigma)
