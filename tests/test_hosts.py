"""The FMUs in hosts that are not Python: a small C program, and ecos's CLI.

pythonfmu's runtime calls libpython without linking it. Without libpython in
the process the C front (components/fmi/fmi2_shim.c) must make
fmi2Instantiate log a readable message and return NULL, and answer calls on
that NULL instance with fmi2Error instead of crashing; with the environment
of `rdob host-env` the FMUs must run, and the process must exit cleanly (the
front keeps pythonfmu's runtime from finalising the interpreter, which
corrupts the heap once scipy is imported).
"""
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import c_host
from helpers import ecos_binary, ecos_csv, ecos_like_reference
from components.model import paper
from components.model.lti import z_inverse
from orchestrator.export.hostenv import format_env, host_env

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="the C front and LD_PRELOAD are Linux-only")


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    """The shared C test host (tests/hosts/fmi2_host.c)."""
    return c_host.build_host(tmp_path_factory.mktemp("host"))


@pytest.fixture(scope="module")
def unzipped(fmus, tmp_path_factory):
    """model -> c_host.Unzipped (binary, resources URI, GUID, value references)."""
    return c_host.unzip_all(fmus, tmp_path_factory, "unzipped", ("HinfController", "Sum"))


def bare_env():
    """The environment without any Python of ours: what a plain C host has."""
    return {k: v for k, v in os.environ.items()
            if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH") and not k.startswith("PYTHON")}


def run_host(host, fmu, u, output, steps, env, repeat=1, mode="stop", input="u"):
    """Set ``input`` to ``u``, read ``output``, step; ``mode``: what to do with a NULL instance
    ("stop": return after it; "continue": go on with it, as ecos does)."""
    job = c_host.write_job(host.parent / f"{fmu.model}-{os.getpid()}.job", fmu.binary(), fmu.resources,
                           fmu.guid, [fmu.vrs[input]], [fmu.vrs[output]], [[u]], steps=steps,
                           repeat=repeat, strict=False, null=mode, logging=True)
    return c_host.run(host, job, env)


def outputs(stdout):
    return c_host.outputs(stdout)[:, 0]


def test_without_libpython_instantiate_explains_and_returns_null(host, unzipped):
    proc = run_host(host, unzipped["HinfController"], 1.0, "y", 3, bare_env())
    assert proc.returncode == 0, (proc.returncode, proc.stdout, proc.stderr)
    assert "fmi2Instantiate returned NULL" in proc.stdout
    log = next(line for line in proc.stdout.splitlines() if line.startswith("LOG"))
    assert log.startswith("LOG [4]")                                   # fmi2Fatal
    message = log.split(": ", 1)[1]
    assert "needs libpython loaded in the host process" in message
    # what to set, for a recipient who does not have rdob: one line, the variables by name
    assert "\n" not in message and "\r" not in message and message.isprintable()
    for variable in ("LD_PRELOAD=<path to libpython3.x.so", "PYTHONHOME=<", "PYTHONPATH=<"):
        assert variable in message
    assert "(rdob host-env prints them)" in message and message.count("rdob") == 1
    assert "undefined symbol" in message                                # dlopen's own reason


def test_calls_on_the_null_instance_return_error_instead_of_crashing(host, unzipped):
    """ecos 0.7.2 ignores the NULL and calls fmi2SetupExperiment on it (it segfaulted there)."""
    proc = run_host(host, unzipped["HinfController"], 1.0, "y", 3, bare_env(), mode="continue")
    assert proc.returncode == 0, (proc.returncode, proc.stdout, proc.stderr)
    for function in ("fmi2SetupExperiment", "fmi2SetReal", "fmi2GetReal", "fmi2DoStep"):
        assert f"{function} -> 3" in proc.stdout                         # fmi2Error
    assert proc.stderr.count("NULL instance") == 1 and "libpython" in proc.stderr


@pytest.fixture(scope="module")
def python_env():
    """bare_env() plus what `rdob host-env --format env` prints."""
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "host-env", "--format", "env"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    env = bare_env()
    for line in proc.stdout.splitlines():
        key, value = line.split("=", 1)
        env[key] = value
    assert set(env) >= {"LD_PRELOAD", "PYTHONHOME", "PYTHONPATH"}
    return env


def test_host_env_names_this_interpreter():
    env = host_env()
    assert Path(env["LD_PRELOAD"]).is_file() and "libpython" in Path(env["LD_PRELOAD"]).name
    assert env["PYTHONHOME"].split(os.pathsep)[0] == sys.base_prefix
    import numpy
    import scipy
    for module in (numpy, scipy):
        assert any(Path(module.__file__).resolve().is_relative_to(p) for p in env["PYTHONPATH"].split(os.pathsep))
    sh = format_env(env, "sh").splitlines()
    assert [line.split("=", 1)[0] for line in sh] == [f"export {k}" for k in env]
    # shell-ready: a POSIX shell reads back exactly the values
    script = "\n".join(sh) + '\nprintf "%s\\n" "$LD_PRELOAD" "$PYTHONHOME" "$PYTHONPATH"\n'
    if shutil.which("sh"):
        out = subprocess.run(["sh", "-c", script], capture_output=True, text=True, env={}).stdout
        assert out.splitlines() == [env["LD_PRELOAD"], env["PYTHONHOME"], env["PYTHONPATH"]]


def test_with_host_env_the_controller_runs_and_matches_its_transfer_function(host, unzipped, python_env):
    from scipy.signal import lfilter
    proc = run_host(host, unzipped["HinfController"], 1.0, "y", 20, python_env, repeat=2)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    assert proc.stdout.rstrip().endswith("done")
    y = outputs(proc.stdout)
    b, a = z_inverse(*paper.hinf_controller())
    expected = lfilter(b, a, np.ones(20))
    # loaded, run, unloaded and loaded again in one process: same numbers both times
    np.testing.assert_allclose(y[:20], expected, rtol=1e-12)
    np.testing.assert_allclose(y[20:], expected, rtol=1e-12)


def test_with_host_env_the_process_exits_cleanly_every_time(host, unzipped, python_env):
    """pythonfmu's runtime would Py_Finalize at unload: heap corruption (scipy), a segfault
    in about a third of the runs before the front started the interpreter itself."""
    for _ in range(5):
        proc = run_host(host, unzipped["Sum"], 1.5, "y", 3, python_env, input="u1")
        assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
        assert np.array_equal(outputs(proc.stdout), [1.5, 1.5, 1.5])   # y = u1 - u2, u2 = 0


# --- ecos's command-line runner (helpers.ecos_binary) -----------------------------------------

def test_ecos_cli_runs_the_hinf_ssp_with_host_env(fmus, tmp_path, python_env):
    from orchestrator.export.ssp import export_ssp
    ecos = ecos_binary(tmp_path)
    fmu_dir = next(iter(fmus.values())).parent
    ssp = export_ssp("hinf", tmp_path / "hinf.ssp", stop_time=0.05, fmu_dir=fmu_dir)
    command = [str(ecos), "simulate", "--path", str(ssp), "--stepSize", "1e-4", "--stopTime", "0.05"]
    # without libpython: a readable message, no crash (ecos 0.7.2 carries on and writes zeros)
    bare = {**bare_env(), "TMPDIR": str(tmp_path)}         # ecos leaves its unpacked SSPs in TMPDIR
    proc = subprocess.run(command, cwd=tmp_path, env=bare, capture_output=True, text=True, timeout=120)
    assert proc.returncode != -signal.SIGSEGV
    assert "needs libpython loaded in the host process" in proc.stderr and "rdob host-env" in proc.stderr
    (tmp_path / "hinf.csv").unlink(missing_ok=True)
    # with it: runs, writes every variable every step
    proc = subprocess.run(command, cwd=tmp_path, env={**python_env, "TMPDIR": str(tmp_path)},
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    result = ecos_csv(tmp_path / "hinf.csv")
    assert len(result["time"]) == 500 and all(np.isfinite(v).all() for v in result.values())
    y = result["plant::y"]
    assert 0.01 < np.max(np.abs(y)) < 10.0
    # the CSV has 6 decimals: equal to an ecos-style master driving the same FMUs from Python
    np.testing.assert_allclose(y, ecos_like_reference(fmu_dir, 0.05), rtol=0, atol=1e-6)
