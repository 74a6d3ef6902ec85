"""Loop FMUs (rdob export-fmu) beyond this machine, as the component FMUs are (tests/test_portable.py): the same
platforms, compilers and flags, and sources an importer builds.

1. The rdob1 loop FMU carries the component FMUs' platforms: FMI 2.0 linux64, win64, darwin64 (both macOS slices),
   FMI 3.0 x86_64-linux, aarch64-linux, x86_64-windows, x86_64-darwin, aarch64-darwin, each of the format `file`
   reads; no Linux binary needs a glibc symbol newer than 2.17.
2. A C host reading y, u_p, d_hat and e of every step: the aarch64-linux binary under qemu-user and the
   win64 DLL under wine give the x86-64 Linux binary's bits, and those are `rdob run --native`'s.
3. fmpy.build.build_platform_binary builds the FMI 2.0 FMU from its <SourceFiles> and the FMI 3.0 one from
   sources/buildDescription.xml (valid against fmpy's schema); the rebuilt FMUs give the shipped bits in fmpy.
"""
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

import c_host
from components.packaging import toolchains
from orchestrator.cli import main
from orchestrator.experiment import run

pytestmark = [pytest.mark.skipif(sys.platform != "linux", reason="Linux tools (qemu-user, wine, objdump)"),
              pytest.mark.slow]     # every platform's compile of the loop: the quick tier leaves it out

STOP, TS = 0.05, 1e-4
STEPS = 500
OUTPUTS = ("y", "u_p", "d_hat", "e")            # Real: what the C hosts read
FOLDERS, FORMATS = c_host.FOLDERS, c_host.FORMATS
QEMU_ROOT = "/usr/aarch64-linux-gnu"
HOSTS = c_host.HOST_SOURCES


@pytest.fixture(scope="module", params=(2, 3), ids=("fmi2", "fmi3"))
def version(request):
    return request.param


@pytest.fixture(scope="module")
def loop(native_fmu_dir, version, built, tmp_path_factory):
    """The rdob1 loop FMU of ``version`` with every platform's binary, unzipped (c_host.Unzipped); exported once
    for all workers (every platform's compile of the loop: 20-50 s)."""
    if toolchains.missing_platforms():
        pytest.skip(f"no compiler here for {toolchains.missing_platforms()}")

    def export(folder):
        path = folder / "rdob1.fmu"
        assert main(["export-fmu", "--topology", "rdob1", "--out", str(path), "--fmu-dir", str(native_fmu_dir),
                     "--stop-time", str(STOP), "--fmi-version", str(version)]) == 0
        return [path]
    _, (path,) = built(f"loop-platforms{version}", export)
    return c_host.Unzipped(path, tmp_path_factory.mktemp(f"loop-platforms{version}") / "unzipped")


def job(fmu, folder, library, windows=False):
    resources = fmu.folder / "resources"
    if fmu.md.fmiVersion.startswith("3"):
        resources = c_host.wine_path(resources) + "\\" if windows else f"{resources}/"
    else:
        resources = "file:///" + c_host.wine_path(resources).replace("\\", "/") if windows else resources.as_uri()
    library = c_host.wine_path(library) if windows else library
    return c_host.write_job(Path(folder) / f"{abs(hash(str(library)))}.job", library, resources, fmu.guid, (),
                            [fmu.vrs[n] for n in OUTPUTS], steps=STEPS, step=TS)


def run_host(command, job_file, env=None):
    return c_host.run_host(command, job_file, STEPS, env)


@pytest.fixture(scope="module")
def shipped(loop, version, native_fmu_dir, tmp_path_factory):
    """The x86-64 Linux binary's rows in the C host: the reference; checked against `rdob run --native`."""
    folder = tmp_path_factory.mktemp(f"loop-shipped{version}")
    host = c_host.build_host(folder, source=HOSTS[version])
    found = run_host([host], job(loop, folder, loop.binary("linux64" if version == 2 else "x86_64-linux")))
    signals = run("rdob1", native=True, stop_time=STOP, fmu_dir=native_fmu_dir).signals
    if version == 2:
        values = c_host.outputs("\n".join(found))
        expected = np.column_stack([signals[n][:STEPS] for n in OUTPUTS])
        assert np.array_equal(values, expected)
    return found


def test_every_platform_binary_is_there_in_its_format(loop, version):
    folders = sorted(p.name for p in (loop.folder / "binaries").iterdir())
    assert tuple(folders) == FOLDERS[version]
    for folder in folders:
        binary = loop.binary(folder)
        described = subprocess.run(["file", "-b", str(binary)], capture_output=True, text=True).stdout
        assert described.startswith(FORMATS[folder]), (folder, described)
    if shutil.which("objdump"):
        for binary in (loop.folder / "binaries").glob("*linux*/*.so"):
            table = subprocess.run(["objdump", "-T", str(binary)], capture_output=True, text=True, check=True).stdout
            needed = {tuple(map(int, v.split("."))) for v in re.findall(r"GLIBC_([0-9.]+)", table)}
            assert needed and max(needed) <= (2, 17), (binary.parent.name, sorted(needed))


def test_the_aarch64_linux_binary_under_qemu_gives_the_x86_64_bits(loop, version, request, tmp_path):
    if version == 2:
        pytest.skip("FMI 2.0 names no aarch64 Linux platform")
    shipped = request.getfixturevalue("shipped")
    qemu = shutil.which("qemu-aarch64")
    if not (toolchains.zig() and qemu and Path(QEMU_ROOT, "lib", "ld-linux-aarch64.so.1").exists()):
        pytest.skip("no qemu-aarch64 with /usr/aarch64-linux-gnu (Debian: qemu-user libc6-arm64-cross) or no zig")
    host = tmp_path / "host"
    subprocess.run([*toolchains.zig(), "-target", "aarch64-linux-gnu.2.17", "-O1", "-I", str(c_host.fmi_headers()),
                    "-I", str(c_host.HOSTS), str(HOSTS[version]), "-o", str(host), "-rdynamic", "-ldl", "-lm"],
                   check=True, capture_output=True)
    assert run_host([qemu, "-L", QEMU_ROOT, host], job(loop, tmp_path, loop.binary("aarch64-linux"))) == shipped


@pytest.mark.slow
def test_the_windows_dll_under_wine_gives_the_x86_64_bits(loop, version, shipped, wine, tmp_path):
    command, env = wine
    host = c_host.build_host(tmp_path, windows=True, source=HOSTS[version])
    dll = loop.binary("win64" if version == 2 else "x86_64-windows")
    assert run_host([*command, host], job(loop, tmp_path, dll, windows=True), env) == shipped


@pytest.mark.skipif(shutil.which("cmake") is None, reason="no cmake (fmpy.build)")
def test_fmpy_builds_the_sources_to_the_shipped_bits(loop, version, tmp_path):
    from fmpy.build import build_platform_binary
    shipped_dir, rebuilt_dir = tmp_path / "shipped", tmp_path / "rebuilt"
    for folder in (shipped_dir, rebuilt_dir):
        with zipfile.ZipFile(loop.fmu) as archive:
            archive.extractall(folder)
    shutil.rmtree(rebuilt_dir / "binaries")
    if version == 3:
        from lxml import etree
        schema = etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "schema" / "fmi3" /
                                          "fmi3BuildDescription.xsd"))
        assert schema.validate(etree.parse(str(rebuilt_dir / "sources" / "buildDescription.xml"))), schema.error_log
    (tmp_path / "build").mkdir()
    build_platform_binary(rebuilt_dir, build_dir=tmp_path / "build")
    folder = "linux64" if version == 2 else "x86_64-linux"
    assert (rebuilt_dir / "binaries" / folder / "rdob1.so").is_file()
    results = [fmpy.simulate_fmu(str(d), stop_time=STOP, step_size=TS, output_interval=TS, fmi_type="CoSimulation",
                                 use_event_mode=False) for d in (shipped_dir, rebuilt_dir)]
    for name in OUTPUTS:
        assert np.array_equal(results[0][name], results[1][name]), name
