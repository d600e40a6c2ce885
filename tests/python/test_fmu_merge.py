"""`sdrelay fmu --binaries DIR...`, the merge step of the multi-platform workflow
(.github/workflows/fmu.yml): the real x86_64-linux binaries (target/fmu-release, built by
`sdrelay fmu`) plus stand-ins for the other four platforms (a valid header of the platform's
format and machine, then a marker: enough for the packer's checks, not loadable) packed into
one FMU per model. Checked: the archive layout per FMI version, every binary byte for byte, the
modelDescription unchanged, FMPy still simulating the merged FMUs exactly as the host-only ones,
and the refusals (missing, foreign or misplaced binaries, unknown folder names)."""

import os
import shutil
import struct
import subprocess
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu

from fmu_helpers import fmu_dir, fmu_path, ofdm_signal
from slycot_pipeline import SDRELAY

RELEASE = os.path.join(os.path.dirname(str(SDRELAY)), "..", "fmu-release")
LIBS = ["sdrelay_fmi3", "sdrelay_fmi2"]
MODELS3 = ["RelayStation", "RelayStationClocked", "Canceller", "RelayPlant"]
MODELS2 = ["RelayStation", "Canceller", "RelayPlant"]
# platform tuple -> (FMI 2.0 name, extension, cargo's file name pattern)
PLATFORMS = {
    "x86_64-linux": ("linux64", "so", "lib{}.so"),
    "aarch64-linux": (None, "so", "lib{}.so"),
    "x86_64-windows": ("win64", "dll", "{}.dll"),
    "x86_64-darwin": ("darwin64", "dylib", "lib{}.dylib"),
    "aarch64-darwin": (None, "dylib", "lib{}.dylib"),
}


def stand_in(platform, lib):
    """A header of the platform's binary format and machine, then a marker naming it."""
    marker = f"stand-in {lib} {platform}".encode()
    if platform.endswith("linux"):
        head = b"\x7fELF\x02\x01\x01" + bytes(11) + struct.pack("<H", 0xB7 if platform.startswith("aarch64") else 0x3E)
    elif platform.endswith("darwin"):
        head = bytes([0xCF, 0xFA, 0xED, 0xFE]) + struct.pack("<I", 0x0100000C if platform.startswith("aarch64") else 0x01000007)
    else:
        head = b"MZ" + bytes(0x3A) + struct.pack("<I", 0x40) + b"PE\0\0" + struct.pack("<H", 0x8664)
    return head + bytes(64) + marker


def make_dirs(root, platforms=tuple(PLATFORMS)):
    dirs = []
    for p in platforms:
        d = os.path.join(root, p)
        os.makedirs(d, exist_ok=True)
        for lib in LIBS:
            name = PLATFORMS[p][2].format(lib)
            if p == "x86_64-linux":
                shutil.copy(os.path.join(RELEASE, name), os.path.join(d, name))
            else:
                with open(os.path.join(d, name), "wb") as f:
                    f.write(stand_in(p, lib))
        dirs.append(d)
    return dirs


def merge(out, dirs):
    return subprocess.run([str(SDRELAY), "fmu", "--out", out, "--binaries", *dirs], capture_output=True, text=True)


@pytest.fixture(scope="module")
def merged(tmp_path_factory):
    root = tmp_path_factory.mktemp("merge")
    dirs = make_dirs(str(root / "bins"))
    out = str(root / "fmu")
    r = merge(out, dirs)
    assert r.returncode == 0, r.stderr
    return root, out


def _read(fmu, name):
    with zipfile.ZipFile(fmu) as z:
        return z.read(name)


def _expected_binary(root, platform, lib):
    return open(os.path.join(root, "bins", platform, PLATFORMS[platform][2].format(lib)), "rb").read()


@pytest.mark.parametrize("name", MODELS3)
def test_fmi3_archive_has_every_platform_and_the_same_description(merged, name):
    root, out = merged
    fmu = os.path.join(out, name + ".fmu")
    names = set(zipfile.ZipFile(fmu).namelist())
    binaries = {f"binaries/{p}/{name}.{PLATFORMS[p][1]}" for p in PLATFORMS}
    assert names == {"modelDescription.xml", "terminalsAndIcons/terminalsAndIcons.xml", "documentation/index.html"} | binaries
    for p in PLATFORMS:
        assert _read(fmu, f"binaries/{p}/{name}.{PLATFORMS[p][1]}") == _expected_binary(root, p, "sdrelay_fmi3"), p
    for entry in ["modelDescription.xml", "terminalsAndIcons/terminalsAndIcons.xml", "documentation/index.html"]:
        assert _read(fmu, entry) == _read(fmu_path(name), entry), entry


@pytest.mark.parametrize("name", MODELS2)
def test_fmi2_archive_has_the_x86_64_platforms_under_fmi2_names(merged, name):
    root, out = merged
    fmu = os.path.join(out, "fmi2", name + ".fmu")
    names = set(zipfile.ZipFile(fmu).namelist())
    # FMI 2.0's platform names carry no architecture (x86_64 by convention): no aarch64 binaries
    binaries = {f"binaries/{fmi2}/{name}.{ext}" for fmi2, ext, _ in PLATFORMS.values() if fmi2}
    assert names == {"modelDescription.xml", "documentation/index.html"} | binaries
    for p, (fmi2, ext, _) in PLATFORMS.items():
        if fmi2:
            assert _read(fmu, f"binaries/{fmi2}/{name}.{ext}") == _expected_binary(root, p, "sdrelay_fmi2"), p
    for entry in ["modelDescription.xml", "documentation/index.html"]:
        assert _read(fmu, entry) == _read(os.path.join(fmu_dir(), "fmi2", name + ".fmu"), entry), entry


def test_ssp_carries_the_merged_fmi2_fmus(merged):
    _, out = merged
    ssp = os.path.join(out, "RelayStationSystem.ssp")
    for name in ["Canceller", "RelayPlant"]:
        assert _read(ssp, f"resources/{name}.fmu") == open(os.path.join(out, "fmi2", name + ".fmu"), "rb").read()


@pytest.mark.parametrize("sub", ["", "fmi2"])
def test_fmpy_simulates_the_merged_fmu_as_the_host_only_one(merged, sub):
    _, out = merged
    t, v = ofdm_signal(n_blocks=1, dt=0.25)
    sig = np.zeros(160, dtype=[("time", float), ("v_I", float), ("v_Q", float)])
    sig["time"], sig["v_I"], sig["v_Q"] = t[:160], v[:160, 0], v[:160, 1]
    kw = dict(fmi_type="CoSimulation", input=sig, stop_time=39.75, output_interval=0.25, output=["u_I", "u_Q"])
    a = simulate_fmu(os.path.join(out, sub, "RelayStation.fmu"), **kw)
    b = simulate_fmu(os.path.join(fmu_dir(), sub, "RelayStation.fmu"), **kw)
    assert np.max(np.abs(a["u_I"])) > 0.1
    assert np.array_equal(a["u_I"], b["u_I"]) and np.array_equal(a["u_Q"], b["u_Q"])


def test_merge_refuses_missing_foreign_and_misplaced_binaries(tmp_path):
    dirs = make_dirs(str(tmp_path / "bins"))
    out = str(tmp_path / "out")
    win = os.path.join(str(tmp_path / "bins"), "x86_64-windows")
    os.remove(os.path.join(win, "sdrelay_fmi2.dll"))
    r = merge(out, dirs)
    assert r.returncode != 0 and "sdrelay_fmi2.dll" in r.stderr and "cannot read" in r.stderr, r.stderr
    assert not os.path.exists(out)
    # an FMI 2.0 name, or any other, is not a platform folder: the accepted names are listed
    bad = str(tmp_path / "linux64")
    shutil.copytree(dirs[0], bad)
    r = merge(out, [bad])
    assert r.returncode != 0 and "linux64" in r.stderr and "x86_64-linux, aarch64-linux, x86_64-windows" in r.stderr, r.stderr
    # the real x86_64 binary in the aarch64 folder: wrong machine
    arm = str(tmp_path / "arm" / "aarch64-linux")
    shutil.copytree(dirs[0], arm)
    r = merge(out, [dirs[0], arm])
    assert r.returncode != 0 and "Elf x86_64 binary; the platform aarch64-linux needs Elf aarch64" in r.stderr, r.stderr
    # a Linux binary in the Windows folder: wrong format
    for lib in LIBS:
        shutil.copy(os.path.join(dirs[0], f"lib{lib}.so"), os.path.join(win, f"{lib}.dll"))
    r = merge(out, [dirs[0], win])
    assert r.returncode != 0 and "Elf x86_64 binary; the platform x86_64-windows needs Pe x86_64" in r.stderr, r.stderr
    # not a shared library at all
    with open(os.path.join(arm, "libsdrelay_fmi3.so"), "wb") as f:
        f.write(b"#!/bin/sh\n")
    r = merge(out, [dirs[0], arm])
    assert r.returncode != 0 and "not a 64-bit shared library" in r.stderr, r.stderr
    # the same platform twice; no platform FMI 2.0 can name
    r = merge(out, [dirs[0], dirs[0]])
    assert r.returncode != 0 and "x86_64-linux is given twice" in r.stderr, r.stderr
    r = merge(out, [dirs[4]])
    assert r.returncode != 0 and "FMI 2.0 FMUs need a binary" in r.stderr, r.stderr
    assert not os.path.exists(out)
