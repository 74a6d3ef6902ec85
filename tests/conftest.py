"""Shared fixtures: the six FMUs of each kind, built once per test run (once for all pytest-xdist
workers too); the independent tools and C hosts; the BLAS kernels. Plain helpers are in helpers.py."""
import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import tarfile
import tempfile
from pathlib import Path

import pytest
from filelock import FileLock

import c_host
from components.packaging.compile_cache import ENV
from components.packaging.pythonfmu_build import build_all
from helpers import (KERNELS, MODELS, PLAIN_PATH, TOOLS, blas_kernel, export_loop_fmu, numpy_avx512_off,
                     shared_folder)
from orchestrator.cosim.fmu import Instance


ONE_WORKER = {
    "test_report.py": "one `rdob report` (the report fixture) for all its tests",
    "test_report_frequency.py": "the report sections computed once (intro, piezo)",
    "test_outcomes.py": "one `rdob run` of the main job for all its tests",
    "test_engines.py": "the SSPs exported and run once (cases)",
    "test_spectra.py": "one 1 s `rdob run` (dob_run)",
    "test_sweep.py": "one local sweep (local_sweep)",
    "test_crosscheck.py": "the cross-check folders written once per kind (xc)",
    "test_c_host_me.py": "each host job run once (runs)",
    "test_c_host_fmi3.py": "the FMI 3.0 host built and each job run once (host3, runs, me_runs)",
}
"""{test module: what its module-scoped fixtures make}: under pytest-xdist such a module runs on one
worker (--dist loadgroup), so that is made once and not once per worker."""

WALL_CLOCK = {
    "test_progress.py": "rates checked against the wall time the test spends",
    "test_faults.py": "signals sent at random moments of a run whose duration the test measures",
    "test_heap_at_exit.py": "400 lifecycles beside two busy loops of its own",
    "test_sweep.py::test_killing_a_worker_mid_sweep_still_records_every_point_once": "a worker killed mid-sweep",
}
"""Tests that time themselves or load the CPU on purpose: one at a time on one worker. Their verdicts
rest on times they measure themselves, or on deadlines far above what they wait for, so another
worker's load slows them without changing the verdict."""


def _group(item):
    """The xdist_group of a test: ONE_WORKER, WALL_CLOCK, or every test under wine in one (wine's
    server is kept running across a module's runs and stopped at its end); None for the rest."""
    module = item.path.name
    if f"{module}::{item.originalname}" in WALL_CLOCK or module in WALL_CLOCK:
        return "wall-clock"
    if "wine" in item.fixturenames:
        return "wine"
    return module if module in ONE_WORKER else None


def pytest_configure(config):
    """One compile cache for the test run (components/packaging/compile_cache.py): the suite builds the same FMUs
    for the same platforms many times, in its fixtures, in `rdob build` subprocesses and in the loop FMUs'
    exports; each equal compile is made once. Set before pytest-xdist starts its workers, which inherit it; a
    cache named by the caller (.ci/run's, which its own build filled) is used as it is."""
    if ENV in os.environ or hasattr(config, "workerinput"):
        return
    os.environ[ENV] = tempfile.mkdtemp(prefix="rdob-compile-cache-")
    config.add_cleanup(lambda: shutil.rmtree(os.environ.pop(ENV), ignore_errors=True))


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Each test's xdist_group; the wall-clock group first, so that its minutes on one worker overlap
    the rest of the suite on the others instead of trailing it; then the modules holding a test marked slow
    (whole modules, so that a module fixture is made once), so that the many short tests fill the workers' ends."""
    for item in items:
        if _group(item):
            item.add_marker(pytest.mark.xdist_group(_group(item)))
    long = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: (_group(item) != "wall-clock", item.path not in long))


def built_once(tmp_path_factory, name, make):
    """(folder, [paths]) of what ``make(folder)`` writes (and returns), made once per test run: the
    first worker to take the folder's lock makes it, the others wait for it and reuse it."""
    folder = shared_folder(tmp_path_factory) / name
    done = folder.with_name(f"{name}.done")  # the paths made, in make's order; written last, beside the folder
    with FileLock(f"{folder}.lock"):
        if not done.is_file():
            shutil.rmtree(folder, ignore_errors=True)      # what a failed make left
            folder.mkdir(parents=True)
            made = make(folder) or ()
            done.write_text("".join(f"{Path(p).name}\n" for p in made))
    return folder, [folder / line for line in done.read_text().splitlines()]


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    """built(name, make) -> built_once's (folder, [paths]): what a module's fixture makes once for all workers."""
    return lambda name, make: built_once(tmp_path_factory, name, make)


def _fmus_in(built):
    """{model name: path} of built_once's FMUs."""
    return {p.stem: p for p in built[1]}


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """{model name: path} of freshly built FMUs."""
    return _fmus_in(built_once(tmp_path_factory, "fmus", build_all))


def _instances(paths):
    """Body of a factory fixture over {model: path}: make(model, parameters) ->
    initialised Instance, each closed after the test."""
    made = []

    def make(model, parameters=None, name=None, logging=False):
        inst = Instance(paths[model], name or model.lower(), parameters, logging=logging)
        inst.initialize()
        made.append(inst)
        return inst
    yield make
    for inst in made:
        inst.close()


@pytest.fixture
def instance(fmus):
    """Factory: instance(model, parameters) -> initialised pythonfmu Instance, closed after the test."""
    yield from _instances(fmus)


@pytest.fixture
def native_instance(native_fmus):
    """Factory: native_instance(model, parameters) -> initialised native Instance, closed after the test."""
    yield from _instances(native_fmus)


@pytest.fixture(scope="session")
def native_fmus(tmp_path_factory):
    """{model name: path} of freshly built self-contained (C) FMUs."""
    from components.packaging.native_build import build_native
    return _fmus_in(built_once(tmp_path_factory, "native", build_native))


@pytest.fixture(scope="session")
def native_fmu_dir(native_fmus, tmp_path_factory):
    """A --fmu-dir holding the session's native FMUs in native/, where `rdob run --native` finds them."""
    import shutil
    folder = tmp_path_factory.mktemp("native_fmu_dir")
    (folder / "native").mkdir()
    for path in native_fmus.values():
        shutil.copy(path, folder / "native")
    return folder


@pytest.fixture(scope="session")
def native3_fmus(tmp_path_factory):
    """{model name: path} of freshly built FMI 3.0 native FMUs."""
    from components.packaging.native_build import build_native
    return _fmus_in(built_once(tmp_path_factory, "native3", lambda folder: build_native(folder, fmi_version=3)))


LOOP_STOP = 0.1
"""[s] the default experiment's stop time of the loop FMUs of loop_fmu: the binary does not depend on it (only
modelDescription.xml's DefaultExperiment does), and every test gives its runs their own stop time."""


def _without_default_version(args):
    """``args`` without "--fmi-version 2", the default: the FMU of both spellings is exported once."""
    named = list(args)
    for i in range(len(named) - 1):
        if named[i:i + 2] == ["--fmi-version", "2"]:
            return named[:i] + named[i + 2:]
    return named


@pytest.fixture(scope="session")
def loop_fmu(native_fmu_dir, tmp_path_factory):
    """loop_fmu(topology, *args, stop=LOOP_STOP) -> the path of the loop FMU `rdob export-fmu --this-platform`
    writes (args: more options; stop: --stop-time, None for the command's default), exported once per test run
    for all modules and workers: each export compiles the loop with zig -O3 -flto (4-5 s)."""
    def make(topology, *args, stop=LOOP_STOP):
        key = hashlib.sha256(json.dumps([topology, _without_default_version(args), stop]).encode()).hexdigest()[:16]
        _, (path,) = built_once(tmp_path_factory, f"loop-{topology}-{key}", lambda folder: [
            export_loop_fmu(native_fmu_dir, folder / f"{topology}.fmu", topology, *args, stop=stop)])
        return path
    return make


@pytest.fixture
def fmu_dir(fmus, tmp_path):
    """A private copy of the pythonfmu FMUs in tmp_path/fmus (a test may change or rebuild them)."""
    import shutil
    folder = tmp_path / "fmus"
    folder.mkdir()
    for path in fmus.values():
        shutil.copy(path, folder)
    return folder


# --- the native FMUs in C hosts and other tools ---------------------------------------------------

@pytest.fixture(scope="session")
def native(request):
    """{model: path} of the native FMUs (native_fmus), or a skip where their builder is not there."""
    if importlib.util.find_spec("components.packaging.native_build") is None:
        pytest.skip("components/packaging/native_build.py (the native C FMUs) is not there")
    return request.getfixturevalue("native_fmus")


@pytest.fixture(scope="session")
def unzipped(native, tmp_path_factory):
    """model -> c_host.Unzipped of the native FMU (tests/test_hosts.py has its own, of the pythonfmu FMUs)."""
    return c_host.unzip_all(native, tmp_path_factory, "unzipped", MODELS)


@pytest.fixture(scope="session")
def linux_host(tmp_path_factory):
    """The C host (tests/hosts/fmi2_host.c) built for this machine."""
    return c_host.build_host(tmp_path_factory.mktemp("host"))


@pytest.fixture(scope="session")
def windows_host(tmp_path_factory):
    """The same C host cross-compiled for win64 (mingw-w64), run under wine."""
    return c_host.build_host(tmp_path_factory.mktemp("winhost"), windows=True)


@pytest.fixture(scope="session")
def wine(tmp_path_factory):
    """(command, environment) of a wine with a fresh prefix, initialised once per session, its wineserver kept
    running until the session ends: one started for each run costs 3-4 s (wineboot and wine's services each
    time). Every test using it is in one xdist group (_group), so one worker runs them all on this server."""
    program = shutil.which("wine")
    if program is None:
        pytest.skip("no wine on PATH")
    prefix = tmp_path_factory.mktemp("wineprefix")
    env = {"PATH": "/usr/bin:/bin", "HOME": str(prefix), "WINEPREFIX": str(prefix / "wine"),
           "WINEDEBUG": "-all", "WINEDLLOVERRIDES": "mscoree,mshtml="}   # no Mono/Gecko prompts
    try:
        probe = subprocess.run([program, "cmd", "/c", "echo", "wine-probe"], env=env, capture_output=True,
                               text=True, timeout=180)
    except subprocess.TimeoutExpired:
        pytest.skip("wine did not initialise its prefix within 180 s")
    if probe.returncode != 0 or "wine-probe" not in probe.stdout:
        pytest.skip(f"wine does not run here: {(probe.stderr or probe.stdout)[-300:]}")
    server = shutil.which("wineserver", path=env["PATH"])
    if server:
        subprocess.run([server, "-p"], env=env, timeout=60, check=False, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        # wine's services start with the first run and live as long as the server: started here with no pipe
        # of a test's run to hold open
        subprocess.run([program, "cmd", "/c", "echo"], env=env, timeout=180, check=False,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    yield [program], env
    if server:
        subprocess.run([server, "-k"], env=env, timeout=60, check=False)


@pytest.fixture(scope="session")
def omsimulator(tmp_path_factory):
    """OMSimulator extracted once per test run (it needs Debian's libicu72)."""
    archive = TOOLS / "omsimulator-linux64.tar.xz"
    if not archive.is_file():
        pytest.skip(f"no {archive}")

    def extract(folder):
        with tarfile.open(archive) as tar:
            if hasattr(tarfile, "data_filter"):
                tar.extractall(folder, filter="tar")
            else:
                tar.extractall(folder)
    folder, _ = built_once(tmp_path_factory, "omsimulator", extract)
    binary = folder / "install" / "bin" / "OMSimulator"
    probe = subprocess.run([str(binary), "--version"], env=PLAIN_PATH, capture_output=True, text=True,
                           timeout=60, cwd=folder)
    if probe.returncode != 0:
        pytest.skip(f"OMSimulator does not run here (needs libicu72): {(probe.stderr or probe.stdout)[-300:]}")
    return binary


# --- BLAS kernels ---------------------------------------------------------------------------------

@pytest.fixture(scope="session")
def environments():
    """{label: environment}: three distinct OpenBLAS kernels, the second with 2 BLAS threads and
    the third, where this numpy and CPU have them, with numpy's AVX-512 kernels off."""
    base = {k: v for k, v in os.environ.items() if not k.startswith(("OPENBLAS_", "NPY_"))}
    found = {}
    for kernel in KERNELS:
        arch = blas_kernel({**base, "OPENBLAS_CORETYPE": kernel})
        if arch and arch not in found.values():
            found[kernel] = arch
        if len(found) == 3:
            break
    assert len(found) == 3, f"this machine's OpenBLAS ran only the kernels {found}"
    (k1, a1), (k2, a2), (k3, a3) = found.items()
    third = {**base, "OPENBLAS_CORETYPE": k3}
    off = numpy_avx512_off(third)
    return {f"{k1} ({a1})": {**base, "OPENBLAS_CORETYPE": k1},
            f"{k2} ({a2}), 2 BLAS threads": {**base, "OPENBLAS_CORETYPE": k2, "OPENBLAS_NUM_THREADS": "2"},
            f"{k3} ({a3})" + (", numpy without AVX-512" if off else ""): off or third}
