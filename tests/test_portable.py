"""The native FMUs beyond this machine: five platforms, old glibc, the same bits wherever their sources are compiled,
source builds by an importer, and several FMUs linked into one binary.

1. Every FMI 3.0 FMU carries x86_64-linux, aarch64-linux, x86_64-windows, x86_64-darwin and aarch64-darwin binaries,
   every FMI 2.0 FMU linux64, win64 and darwin64 (one universal file of both macOS slices), each of the format and
   architecture that `file` reads; no Linux binary needs a glibc symbol newer than 2.17 (`objdump -T`).
2. A C host (tests/hosts/fmi2_host.c, fmi3_host.c) reads every output of every step of the four stateful FMUs at
   the paper's parameters (CgLp with partial reset), which call no libm function: Bouc-Wen's exp, the sensor
   noise's log and cos and R's propagator's cosh/cos/exp are numerics/detmath.h's. The shipped x86-64 Linux
   binary's bits are also those of the shipped aarch64-linux
   binaries under qemu-user, of the Windows DLLs under wine, and of the FMU's own sources rebuilt with the
   compiler's default floating-point flags at -O2: by zig cc (clang) for aarch64-linux under qemu and for x86-64
   with -march=haswell, and by GCC for x86-64 with -march=haswell. Each fuses a * b + c into one FMA unless the
   sources say otherwise (a control shows it).
3. fmpy.build.build_platform_binary builds each FMI 3.0 FMU from its sources/buildDescription.xml (valid against
   the schema fmpy ships), and the rebuilt FMU gives the shipped one's bits in fmpy.
4. The six FMUs of one FMI version, each compiled with its FMI2_FUNCTION_PREFIX / FMI3_FUNCTION_PREFIX against the
   standard's headers, link into one shared library, and the C host runs two of them from it with the shipped bits.
"""
import os
import platform
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

import c_host
import helpers
from components.packaging import toolchains


pytestmark = [pytest.mark.skipif(sys.platform != "linux", reason="Linux tools (qemu-user, wine, objdump)"),
              pytest.mark.slow]     # other compilers, qemu and wine on every platform's binaries: not the quick tier

MODELS = ("PiezoPlant", "HinfController", "LinearFilter", "CgLp", "Sum", "Reference")
STATEFUL = ("PiezoPlant", "HinfController", "LinearFilter", "CgLp")
FOLDERS, FORMATS = c_host.FOLDERS, c_host.FORMATS
TS, STEPS = 1e-4, 4000
PARAMETERS = {"CgLp": {"gamma": 0.4}}
"""Set on top of the defaults (module docstring, 2)."""
AMPLITUDE = {"PiezoPlant": 20.0}             # [V]; the others' inputs are errors of some um
QEMU_ROOT = "/usr/aarch64-linux-gnu"          # Debian's libc6-arm64-cross
HOST_SOURCES = c_host.HOST_SOURCES


@pytest.fixture(scope="module", params=(2, 3), ids=("fmi2", "fmi3"))
def version(request):
    return request.param


@pytest.fixture(scope="module")
def native_of_version(request, version):
    return request.getfixturevalue("native_fmus" if version == 2 else "native3_fmus")


@pytest.fixture(scope="module")
def unzipped(native_of_version, version, tmp_path_factory):
    return c_host.unzip_all(native_of_version, tmp_path_factory, f"portable{version}", MODELS)


def zig_or_skip():
    command = toolchains.zig()
    if command is None:
        pytest.skip("no ziglang (pip install ziglang)")
    return command


# --- 1. five platforms, glibc 2.17 --------------------------------------------------------------------------------

def test_every_platform_binary_is_there_in_its_format(unzipped, version):
    if toolchains.missing_platforms():
        pytest.skip(f"no compiler here for {toolchains.missing_platforms()}")
    for model, fmu in unzipped.items():
        folders = sorted(p.name for p in (fmu.folder / "binaries").iterdir())
        assert tuple(folders) == FOLDERS[version], (model, folders)
        for folder in folders:
            binary = fmu.binary(folder)
            described = subprocess.run(["file", "-b", str(binary)], capture_output=True, text=True).stdout
            assert described.startswith(FORMATS[folder]), (model, folder, described)
            if folder == "darwin64":
                assert "Mach-O 64-bit arm64" in described, described


def glibc_versions(binary):
    """The GLIBC_x.y versions of the symbols ``binary`` needs (objdump -T), as tuples."""
    table = subprocess.run(["objdump", "-T", str(binary)], capture_output=True, text=True, check=True).stdout
    return {tuple(map(int, v.split("."))) for v in re.findall(r"GLIBC_([0-9.]+)", table)}


@pytest.mark.skipif(shutil.which("objdump") is None, reason="no objdump (binutils)")
def test_no_linux_binary_needs_a_glibc_newer_than_2_17(unzipped):
    for model, fmu in unzipped.items():
        for binary in (fmu.folder / "binaries").glob("*linux*/*.so"):
            needed = glibc_versions(binary)
            assert needed and max(needed) <= (2, 17), (model, binary.parent.name, sorted(needed))


def without_compilers(tmp_path):
    """An environment and interpreter prefix in which neither zig nor mingw-w64 is found."""
    folder = tmp_path / "bin"
    folder.mkdir()
    for directory in os.environ.get("PATH", "").split(os.pathsep):
        for name in os.listdir(directory) if os.path.isdir(directory) else ():
            target = os.path.join(directory, name)
            if "mingw" not in name and not (folder / name).exists() and os.access(target, os.X_OK):
                (folder / name).symlink_to(target)
    code = "import sys; sys.modules['ziglang'] = None; from orchestrator.cli import entry; entry()"
    return {**os.environ, "PATH": str(folder)}, [sys.executable, "-c", code]


@pytest.mark.skipif(platform.machine() != "x86_64", reason="the notices of an x86-64 machine")
def test_a_platform_no_compiler_builds_is_a_notice_or_with_require_platforms_an_error(tmp_path):
    env, rdob = without_compilers(tmp_path)
    out = tmp_path / "native3"
    proc = subprocess.run([*rdob, "build", "--native", "--fmi-version", "3", "--out", str(out)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    notices = [line for line in proc.stderr.splitlines() if "no C compiler" in line]
    assert notices == [f"rdob build: no C compiler for {name}: the native FMUs carry no {name} binary "
                       f"({toolchains.install_hint()})"
                       for name in ("aarch64-linux", "x86_64-windows", "x86_64-darwin", "aarch64-darwin")]
    for fmu in out.glob("*.fmu"):
        assert {Path(n).parent.name for n in zipfile.ZipFile(fmu).namelist() if n.startswith("binaries/")} == \
            {"x86_64-linux"}
    required = subprocess.run([*rdob, "build", "--native", "--require-platforms", "--out", str(tmp_path / "req")],
                              capture_output=True, text=True, env=env, timeout=600)
    assert required.returncode == 2 and required.stdout == ""
    assert required.stderr.strip().splitlines() == [
        "rdob build: --require-platforms: no C compiler for aarch64-linux, x86_64-windows, x86_64-darwin, "
        f"aarch64-darwin ({toolchains.install_hint()})"]
    assert not (tmp_path / "req").exists()


# --- 2. the same bits wherever the sources are compiled -----------------------------------------------------------

def inputs(fmu):
    """Rows of every Float64 input per step: sines computed here (the input is data, not the FMU's libm)."""
    t = np.arange(STEPS) * TS
    amplitude = AMPLITUDE.get(fmu.model, 1e-6)
    columns = [amplitude * (np.sin(2 * np.pi * (37.0 + 13.0 * i) * t + i) + 0.3 * np.sin(2 * np.pi * 211.0 * t))
               for i, _ in enumerate(fmu.inputs)]
    return np.column_stack(columns) if columns else None


def write_job(fmu, folder, library, windows=False, prefix=None):
    """A job of ``fmu`` (c_host.Unzipped) reading every Float64 output of every step under PARAMETERS;
    ``library`` the binary the host loads, ``prefix`` its FMI functions' prefix."""
    resources = fmu.folder / "resources"
    if fmu.md.fmiVersion.startswith("3"):
        resources = c_host.wine_path(resources) + "\\" if windows else f"{resources}/"
    else:
        resources = "file:///" + c_host.wine_path(resources).replace("\\", "/") if windows else resources.as_uri()
    library = c_host.wine_path(library) if windows else library
    boolean = {v.name for v in fmu.md.modelVariables if v.type == "Boolean"}
    chosen = PARAMETERS.get(fmu.model, {}).items()
    parameters = [(fmu.vrs[name], value) for name, value in chosen if name not in boolean]
    keys = {"prefix": prefix} if prefix else {}
    keys["switches"] = [(fmu.vrs[name], value) for name, value in chosen if name in boolean]
    name = f"{fmu.model}-{abs(hash((str(library), prefix)))}.job"
    return c_host.write_job(Path(folder) / name, library, resources, fmu.guid, [fmu.vrs[n] for n in fmu.inputs],
                            [fmu.vrs[n] for n in fmu.outputs], inputs(fmu), steps=STEPS, step=TS,
                            parameters=parameters, **keys)


def run_host(command, job, env=None):
    return c_host.run_host(command, job, STEPS, env)


@pytest.fixture(scope="module")
def hosts(version, tmp_path_factory):
    """{'x86_64', 'aarch64'} -> the host command for ``version``; the aarch64 host built by zig, run under qemu."""
    source = HOST_SOURCES[version]
    found = {"x86_64": [c_host.build_host(tmp_path_factory.mktemp(f"host{version}"), source=source)]}
    qemu = shutil.which("qemu-aarch64")
    if toolchains.zig() and qemu and Path(QEMU_ROOT, "lib", "ld-linux-aarch64.so.1").exists():
        out = tmp_path_factory.mktemp(f"aarch64-host{version}") / "host"
        subprocess.run([*toolchains.zig(), "-target", "aarch64-linux-gnu.2.17", "-O1", "-I", str(c_host.fmi_headers()),
                        "-I", str(c_host.HOSTS), str(source), "-o", str(out), "-rdynamic", "-ldl", "-lm"],
                       check=True, capture_output=True)
        found["aarch64"] = [qemu, "-L", QEMU_ROOT, out]
    return found


def aarch64_or_skip(hosts):
    if "aarch64" not in hosts:
        pytest.skip("no qemu-aarch64 with /usr/aarch64-linux-gnu (Debian: qemu-user libc6-arm64-cross) or no zig")
    return hosts["aarch64"]


@pytest.fixture(scope="module")
def shipped(unzipped, version, hosts, tmp_path_factory):
    """model -> the rows of the shipped x86-64 Linux binary: the reference."""
    folder = tmp_path_factory.mktemp("shipped")
    linux = "linux64" if version == 2 else "x86_64-linux"
    return {model: run_host(hosts["x86_64"], write_job(unzipped[model], folder, unzipped[model].binary(linux)))
            for model in STATEFUL}


def source_files(fmu):
    """The C files an importer compiles: modelDescription's <SourceFiles> (FMI 2.0), buildDescription.xml's
    <SourceFileSet> (FMI 3.0)."""
    if fmu.md.fmiVersion == "2.0":
        return helpers.source_files(fmu.fmu)
    from fmpy.model_description import read_build_description
    return list(read_build_description(str(fmu.folder))[0].sourceFileSets[0].sourceFiles)


def rebuild(fmu, folder, target, flags=(), sources=None):
    """The FMU's sources/ compiled as an importer would: -O2 and the compiler's default floating-point flags
    (contraction on), ``flags`` added; by zig cc -target ``target``, or by GCC (``target`` "gcc"); the library's
    path."""
    sources = Path(sources or fmu.folder / "sources")
    out = Path(folder) / f"{fmu.model}-{target}.so"
    command = [gcc_or_skip()] if target == "gcc" else [*zig_or_skip(), "-target", target]
    proc = subprocess.run([*command, "-O2", "-fPIC", "-shared", *flags, *source_files(fmu), "-o", str(out), "-lm"],
                          cwd=sources, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


def gcc_or_skip():
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("no gcc")
    return gcc


def haswell_or_skip():
    if not {"fma", "avx2"} <= set(Path("/proc/cpuinfo").read_text().split()):
        pytest.skip("this CPU runs no -march=haswell code (FMA, AVX2)")


@pytest.mark.parametrize("model", STATEFUL)
def test_shipped_aarch64_linux_binary_under_qemu_gives_the_x86_64_bits(unzipped, version, hosts, shipped, model,
                                                                         tmp_path):
    if version == 2:
        pytest.skip("FMI 2.0 names no aarch64 Linux platform")
    fmu = unzipped[model]
    assert run_host(aarch64_or_skip(hosts), write_job(fmu, tmp_path, fmu.binary("aarch64-linux"))) == shipped[model]


@pytest.mark.parametrize("model", STATEFUL)
def test_sources_rebuilt_by_clang_for_aarch64_give_the_shipped_bits(unzipped, hosts, shipped, model, tmp_path):
    fmu = unzipped[model]
    library = rebuild(fmu, tmp_path, "aarch64-linux-gnu.2.17")
    assert run_host(aarch64_or_skip(hosts), write_job(fmu, tmp_path, library)) == shipped[model]


@pytest.mark.parametrize("model", STATEFUL)
@pytest.mark.parametrize("compiler", ("clang", "gcc"))
def test_sources_rebuilt_for_haswell_give_the_shipped_bits(unzipped, hosts, shipped, model, compiler, tmp_path):
    """GCC in its default GNU mode contracts across expressions (-ffp-contract=fast), clang within one."""
    haswell_or_skip()
    fmu = unzipped[model]
    library = rebuild(fmu, tmp_path, "gcc" if compiler == "gcc" else "x86_64-linux-gnu.2.17", ["-march=haswell"])
    assert run_host(hosts["x86_64"], write_job(fmu, tmp_path, library)) == shipped[model]


@pytest.mark.parametrize("compiler", ("clang-aarch64", "gcc-haswell"))
def test_without_the_pragmas_the_same_rebuild_fuses_and_differs(unzipped, version, hosts, shipped, compiler,
                                                                 tmp_path):
    """The control of the tests above: with portable.h's pragmas taken out, the same rebuild gives other bits, so
    those tests see contraction where it happens."""
    fmu = unzipped["HinfController"]
    sources = tmp_path / "sources"
    shutil.copytree(fmu.folder / "sources", sources)
    header = (sources / "portable.h").read_text()
    (sources / "portable.h").write_text(re.sub(r"#pragma [^\n]*", "", header))
    if compiler == "gcc-haswell":
        haswell_or_skip()
        host, library = hosts["x86_64"], rebuild(fmu, tmp_path, "gcc", ["-march=haswell"], sources=sources)
    else:
        host, library = aarch64_or_skip(hosts), rebuild(fmu, tmp_path, "aarch64-linux-gnu.2.17", sources=sources)
    found = run_host(host, write_job(fmu, tmp_path, library))
    differing = sum(a != b for a, b in zip(found, shipped["HinfController"]))
    print(f"FMI {version} HinfController without the pragmas, {compiler}: {differing} of {STEPS} rows differ")
    assert differing > STEPS // 2


@pytest.fixture(scope="module")
def wine_hosts(version, tmp_path_factory):
    return c_host.build_host(tmp_path_factory.mktemp(f"winhost{version}"), windows=True, source=HOST_SOURCES[version])


@pytest.mark.slow
@pytest.mark.parametrize("model", STATEFUL)
def test_windows_dll_under_wine_gives_the_x86_64_bits(unzipped, wine, wine_hosts, shipped, model, tmp_path):
    command, env = wine
    fmu = unzipped[model]
    dll = fmu.binary("win64" if fmu.md.fmiVersion == "2.0" else "x86_64-windows")
    assert run_host([*command, wine_hosts], write_job(fmu, tmp_path, dll, windows=True), env) == shipped[model]


@pytest.mark.parametrize("model", ("PiezoPlant", "Reference"))
def test_the_shipped_binary_gives_the_python_cores_bits_where_libm_is_called(fmus, native_fmus, model):
    """Bouc-Wen's exp, the noise's log and cos, Reference's sin, at their defaults over 4000 steps: the native FMU
    (its binary linked against glibc 2.17's symbol versions) and the pythonfmu FMU (the Python cores, CPython's
    math on this machine's libm) in fmpy."""
    from fmpy import simulate_fmu
    t = np.arange(STEPS) * TS
    signal = None
    if model == "PiezoPlant":
        signal = np.zeros(STEPS, dtype=[("time", float), ("u", float)])
        signal["time"], signal["u"] = t, 20.0 * np.sin(2 * np.pi * 37.0 * t)
    results = [simulate_fmu(str(kind[model]), stop_time=t[-1], step_size=TS, output_interval=TS, input=signal,
                            fmi_type="CoSimulation") for kind in (fmus, native_fmus)]
    for name in results[0].dtype.names:
        assert np.array_equal(results[0][name], results[1][name]), (model, name)


# --- 3. fmpy builds the FMI 3.0 FMUs from their sources -------------------------------------------------------------

def test_the_build_description_is_valid_against_fmpy_schema(native3_fmus):
    from lxml import etree
    import fmpy
    schema = etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "schema" / "fmi3" / "fmi3BuildDescription.xsd"))
    for model, path in native3_fmus.items():
        with zipfile.ZipFile(path) as archive:
            root = etree.fromstring(archive.read("sources/buildDescription.xml"))
            names = set(archive.namelist())
        assert schema.validate(root), (model, schema.error_log)
        files = [f.get("name") for f in root.iter("SourceFile")]
        assert files and all(f"sources/{name}" in names for name in files), (model, files)


@pytest.mark.skipif(shutil.which("cmake") is None, reason="no cmake (fmpy.build)")
@pytest.mark.parametrize("model", MODELS)
def test_fmpy_builds_the_fmi3_sources_to_the_shipped_bits(native3_fmus, model, tmp_path):
    from fmpy import simulate_fmu
    from fmpy.build import build_platform_binary
    shipped_dir, rebuilt_dir = tmp_path / "shipped", tmp_path / "rebuilt"
    for folder in (shipped_dir, rebuilt_dir):
        with zipfile.ZipFile(native3_fmus[model]) as archive:
            archive.extractall(folder)
    shutil.rmtree(rebuilt_dir / "binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(rebuilt_dir, build_dir=tmp_path / "build")
    assert (rebuilt_dir / "binaries" / "x86_64-linux" / f"{model}.so").is_file()
    md = read_model_description(str(shipped_dir))
    names = [v.name for v in md.modelVariables if v.causality == "input" and v.type == "Float64"]
    t = np.arange(2000) * TS
    signal = np.zeros(len(t), dtype=[("time", float)] + [(name, float) for name in names])
    signal["time"] = t
    for i, name in enumerate(names):
        signal[name] = AMPLITUDE.get(model, 1e-6) * np.sin(2 * np.pi * (37.0 + 13.0 * i) * t)
    results = [simulate_fmu(str(folder), stop_time=0.2, output_interval=TS, input=signal if names else None,
                            fmi_type="CoSimulation") for folder in (shipped_dir, rebuilt_dir)]
    for name in results[0].dtype.names:
        assert np.array_equal(results[0][name], results[1][name]), (model, name)


# --- 4. six FMUs in one library ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def one_library(unzipped, version, built):
    """All six FMUs' sources, each compiled with its FMI function prefix (the model's name and _), linked into
    one shared library; its path (built once for all workers). cc, the importer's flags: -O2 -fPIC."""
    cc = shutil.which(os.environ.get("CC", "cc"))
    if cc is None:
        pytest.skip("no cc")

    def link(folder):
        objects = []
        for model, fmu in unzipped.items():
            for name in source_files(fmu):
                obj = folder / f"{model}-{Path(name).stem}.o"
                proc = subprocess.run([cc, "-O2", "-fPIC", "-c", f"-DFMI{version}_FUNCTION_PREFIX={model}_",
                                       name, "-o", str(obj)], cwd=fmu.folder / "sources", capture_output=True,
                                      text=True)
                assert proc.returncode == 0, proc.stderr
                objects.append(str(obj))
        library = folder / "rdob_fmus.so"
        proc = subprocess.run([cc, "-shared", *objects, "-o", str(library), "-lm"], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return [library]
    return built(f"one-library{version}", link)[1][0]


def test_six_prefixed_fmus_link_into_one_library(one_library, unzipped, version):
    exported = subprocess.run(["nm", "-D", "--defined-only", str(one_library)], capture_output=True, text=True,
                              check=True).stdout.split()[2::3]
    for model in MODELS:
        assert f"{model}_fmi{version}GetVersion" in exported and f"{model}_fmi{version}DoStep" in exported
    assert f"fmi{version}DoStep" not in exported                      # no FMI function left without its prefix
    unprefixed = [s for s in exported if not s.startswith(tuple(f"{m}_" for m in MODELS)) and not s.startswith("_")]
    assert not unprefixed, unprefixed


@pytest.mark.parametrize("model", ("CgLp", "HinfController"))
def test_the_host_runs_two_of_them_from_the_one_library(one_library, unzipped, hosts, shipped, model, tmp_path):
    job = write_job(unzipped[model], tmp_path, one_library, prefix=f"{model}_")
    assert run_host(hosts["x86_64"], job) == shipped[model]


def test_the_sources_ship_the_standard_fmi2_header(native_fmus):
    with zipfile.ZipFile(native_fmus["Sum"]) as archive:
        header = archive.read("sources/fmi2Functions.h").decode()
    assert "changed to add no prefix" not in header
    assert "#define fmi2FullName(name) fmi2PasteB(FMI2_FUNCTION_PREFIX, name)" in header


def test_every_c_file_includes_portable_h_first():
    """The contraction pragmas and the prefixed names (front/portable.h) reach every translation unit."""
    native = Path(__file__).resolve().parents[1] / "components" / "native"
    for path in native.glob("*/*.c"):
        first = re.search(r'^#include [<"]([^">]+)[">]', path.read_text(), re.M)
        assert first and first.group(1) == "portable.h", path
