"""The self-contained (native C) FMUs in hosts and tools that are not ours.

1. A C host (tests/hosts/fmi2_host.c) runs each FMU's linux64 binary in an empty environment
   (no variables at all): nothing of Python is needed, and the binary links no libpython.
2. OMSimulator (OpenModelica's co-simulation engine, ../shared/tools) runs each FMU; its
   result equals fmpy's simulation of the same FMU.
3. The FMU Compliance Checker reports no warning and no error, with and without the FMI
   Cross-Check input files (orchestrator/export/crosscheck.py).
4. The win64 DLLs under wine, driven by the same C host cross-compiled with mingw-w64 through the
   cross-check inputs, give the linux64 binaries' numbers.

The external tools are looked up in ../shared/tools beside the project (RDOB_TOOLS overrides); a missing tool
skips its tests with the reason.
"""
import csv
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import c_host
from helpers import H, MODELS, PLAIN_PATH, SUMMARY, assert_equal_to_fmpy, fmpy_reference, read_omsimulator_csv, tool
from orchestrator.export import crosscheck

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="Linux hosts and tools (wine for win64)")

STEPS = 1000


def crosscheck_inputs(model):
    """(time grid, {input: values}) of the FMI Cross-Check input of ``model`` (None: no inputs)."""
    stop, inputs, _ = crosscheck.reference_inputs(model)
    return crosscheck._time(stop), inputs


def job_for(fmu, folder, name, inputs=None, steps=STEPS, platform="linux64"):
    """A host job for one FMU: every Real input set from ``inputs`` ({name: values per step}),
    every Real output read."""
    if platform == "win64":
        library = c_host.wine_path(fmu.binary("win64"))
        resources = "file:///" + c_host.wine_path(fmu.folder / "resources").replace("\\", "/")
    else:
        library, resources = fmu.binary(), fmu.resources
    names = list(inputs or {})
    assert set(names) == set(fmu.inputs), (fmu.model, names, fmu.inputs)
    u = np.column_stack([inputs[n] for n in names]) if names else None
    return c_host.write_job(Path(folder) / f"{name}.job", library, resources, fmu.guid,
                            [fmu.vrs[n] for n in names], [fmu.vrs[n] for n in fmu.outputs], u,
                            steps=steps, step=H)


# --- 1. the linux64 binary in an empty environment ---------------------------------------------

@pytest.mark.parametrize("model", MODELS)
def test_linux_binary_links_no_python(unzipped, model):
    binary = unzipped[model].binary()
    assert binary.is_file(), binary
    if shutil.which("readelf") is None:
        pytest.skip("no readelf (binutils)")
    dynamic = subprocess.run(["readelf", "-d", str(binary)], capture_output=True, text=True, check=True).stdout
    needed = re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dynamic)
    assert not [lib for lib in needed if "python" in lib.lower()], needed
    symbols = subprocess.run(["readelf", "--dyn-syms", "-W", str(binary)], capture_output=True, text=True,
                             check=True).stdout
    undefined = [line.split()[-1] for line in symbols.splitlines() if " UND " in line and line.split()[-1] != "UND"]
    assert not [s for s in undefined if s.startswith(("Py", "_Py"))], undefined
    assert sorted(p.name for p in binary.parent.iterdir()) == [binary.name]    # nothing beside it


@pytest.mark.parametrize("model", MODELS)
def test_win64_dll_imports_only_windows_itself(unzipped, model):
    """No Python, and no mingw runtime DLL (libgcc_s_seh-1, libwinpthread-1) that a Windows
    machine does not have."""
    dll = unzipped[model].binary("win64")
    assert dll.is_file(), f"no binaries/win64/{model}.dll in the FMU"
    objdump = shutil.which("x86_64-w64-mingw32-objdump") or shutil.which("objdump")
    if objdump is None:
        pytest.skip("no objdump to list the DLL's imports")
    headers = subprocess.run([objdump, "-p", str(dll)], capture_output=True, text=True, check=True).stdout
    imports = re.findall(r"DLL Name: (\S+)", headers)
    assert imports, headers[:2000]
    system = re.compile(r"(kernel32|msvcrt|ucrtbase|api-ms-win-[\w-]+|ntdll|user32|advapi32)\.dll", re.I)
    assert [name for name in imports if not system.fullmatch(name)] == [], imports


@pytest.mark.parametrize("model", MODELS)
def test_runs_in_an_empty_environment(unzipped, linux_host, tmp_path, model):
    """1000 steps of 1e-4 s, the cross-check inputs set every step, every status fmi2OK."""
    fmu = unzipped[model]
    _, inputs = crosscheck_inputs(model)
    job = job_for(fmu, tmp_path, model, inputs)
    proc = c_host.run(linux_host, job, env={})                  # env -i: no variables at all
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-3000:], proc.stderr[-3000:])
    assert proc.stdout.rstrip().endswith("done")
    y = c_host.outputs(proc.stdout)
    assert y.shape == (STEPS, len(fmu.outputs)) and np.isfinite(y).all()
    if inputs:
        assert np.ptp(y, axis=0).max() > 0                      # the inputs got through


# --- 2. OMSimulator ----------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_omsimulator_runs_it_and_agrees_with_fmpy(omsimulator, native, unzipped, tmp_path, model):
    fmu = unzipped[model]
    # OMSimulator makes its temporary folder in the working folder: a fresh one
    proc = subprocess.run([str(omsimulator), str(native[model]), "--mode=cs", "--stopTime=0.1",
                           f"--stepSize={H!r}", f"--resultFile={model}.csv"], cwd=tmp_path, env=PLAIN_PATH,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-3000:], proc.stderr[-3000:])
    assert not re.search(r"^(error|warning):", proc.stdout + proc.stderr, re.M), proc.stdout[-3000:]
    names, rows = read_omsimulator_csv(tmp_path / f"{model}.csv")
    # every input, output and Model Exchange state and derivative (locals, which OMSimulator
    # records too), one row per communication point 0, h, ..., 0.1
    signals = [v.name for v in fmu.md.modelVariables if v.causality in ("input", "output", "local")]
    assert names[0] == "time" and sorted(names[1:]) == sorted(signals), names
    assert rows.shape == (STEPS + 1, len(signals) + 1), rows.shape
    np.testing.assert_allclose(rows[:, 0], np.arange(STEPS + 1) * H, rtol=0, atol=1e-12)
    assert np.isfinite(rows).all()
    # the same FMU, the same default inputs, in fmpy: equal to the CSV's 12 significant digits
    assert_equal_to_fmpy(model, names, rows, fmpy_reference(native[model], names[1:]))


LUA = """oms_setCommandLineOption("--suppressPath=true")
oms_newModel("m")
oms_addSystem("m.root", oms_system_wc)
oms_addSubModel("m.root.c", "{fmu}")
oms_setFixedStepSize("m.root", {h!r})
oms_setResultFile("m", "{model}.csv")
oms_setStopTime("m", 0.1)
oms_instantiate("m")
{inputs}
oms_initialize("m")
oms_simulate("m")
oms_terminate("m")
oms_delete("m")
"""


@pytest.mark.slow
@pytest.mark.parametrize("model", ["PiezoPlant", "HinfController", "LinearFilter", "CgLp"])
def test_omsimulator_with_constant_inputs_agrees_with_fmpy(omsimulator, native, unzipped, tmp_path, model):
    """The stateful blocks' default inputs are 0 (and so are their outputs): a step instead,
    through an OMSimulator Lua script, each input at half the amplitude of its cross-check input."""
    fmu = unzipped[model]
    _, inputs = crosscheck_inputs(model)
    values = {name: 0.5 * float(np.abs(inputs[name]).max()) for name in fmu.inputs}
    script = LUA.format(fmu=native[model], h=H, model=model,
                        inputs="\n".join(f'oms_setReal("m.root.c.{n}", {v!r})' for n, v in values.items()))
    (tmp_path / "run.lua").write_text(script)
    proc = subprocess.run([str(omsimulator), "run.lua"], cwd=tmp_path, env=PLAIN_PATH, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-3000:], proc.stderr[-3000:])
    assert not re.search(r"^(error|warning):", proc.stdout + proc.stderr, re.M), proc.stdout[-3000:]
    names, rows = read_omsimulator_csv(tmp_path / f"{model}.csv")
    assert rows.shape[0] == STEPS + 1
    reference = fmpy_reference(native[model], [n.split(".")[-1] for n in names[1:]], start_values=values)
    outputs = [i for i, n in enumerate(names) if n.split(".")[-1] in fmu.outputs]
    assert outputs and all(np.ptp(rows[:, i]) > 0 for i in outputs if names[i].endswith(".y"))
    assert_equal_to_fmpy(model, names, rows, reference)


# --- 3. FMU Compliance Checker -----------------------------------------------------------------

@pytest.fixture(scope="session")
def fmucheck():
    return tool("fmuCheck.linux64")


def run_fmucheck(fmucheck, fmu_path, folder, *options, h=H):
    """(FMU reported, checker warnings, checker errors, output) of one checker run with step h."""
    scratch = Path(folder) / "unpack"
    scratch.mkdir(exist_ok=True)
    proc = subprocess.run([str(fmucheck), "-h", repr(h), *options, "-t", str(scratch), "-o",
                           str(Path(folder) / "out.csv"), str(fmu_path)], env=PLAIN_PATH,
                          capture_output=True, text=True, timeout=120)
    text = proc.stdout + proc.stderr
    match = SUMMARY.search(text)
    assert match, text[-3000:]
    assert proc.returncode == 0, (proc.returncode, problems(text) or text[-3000:])   # fatal errors
    return (*map(int, match.groups()), text)


def problems(text):
    """The checker's WARNING/ERROR/FATAL lines."""
    return [line for line in text.splitlines() if re.search(r"\[(WARNING|ERROR|FATAL)\]", line)]


@pytest.mark.slow
@pytest.mark.parametrize("model, h", [(m, H) for m in MODELS]
                         + [(m, 1.5 * H) for m in ("HinfController", "LinearFilter", "CgLp")])
def test_compliance_checker_reports_nothing(fmucheck, native, tmp_path, model, h):
    """At h = Ts, and at 1.5 Ts for the blocks that take any step."""
    reported, warnings, errors, text = run_fmucheck(fmucheck, native[model], tmp_path, "-s", "0.1", h=h)
    print(f"{model} h = {h:g}: FMU reported {reported}, checker {warnings} warning(s) {errors} error(s)")
    assert (reported, warnings, errors) == (0, 0, 0), problems(text) or text[-3000:]
    with open(tmp_path / "out.csv") as f:
        rows = list(csv.reader(f))
    assert len(rows) > 100 and all(math.isfinite(float(x)) for r in rows[1:] for x in r)


@pytest.mark.slow
@pytest.mark.parametrize("model", [m for m in MODELS if crosscheck.reference_inputs(m)[1]])
def test_compliance_checker_with_the_crosscheck_inputs(fmucheck, native, tmp_path, model):
    """The checker drives the inputs of <Model>_in.csv (orchestrator.export.crosscheck writes it) up to
    the cross-check stop time. Its quirks (t += h; every discrete Real input gets the first input
    column) change the values it feeds, not what it may report."""
    stop, inputs, _ = crosscheck.reference_inputs(model)
    in_csv = tmp_path / f"{model}_in.csv"
    crosscheck._write_csv(in_csv, crosscheck._time(stop), inputs)
    reported, warnings, errors, text = run_fmucheck(fmucheck, native[model], tmp_path, "-s", repr(stop),
                                                    "-i", str(in_csv))
    print(f"{model} with {in_csv.name}: FMU reported {reported}, checker {warnings} warning(s) {errors} error(s)")
    assert (reported, warnings, errors) == (0, 0, 0), problems(text) or text[-3000:]


# --- 4. the win64 DLLs under wine --------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_win64_dll_under_wine_equals_linux64(wine, windows_host, linux_host, unzipped, tmp_path, model):
    """The cross-check input through the same host source: wine + win64 DLL vs the linux64 .so."""
    fmu = unzipped[model]
    assert fmu.binary("win64").is_file(), f"no binaries/win64/{model}.dll in the FMU"
    t, inputs = crosscheck_inputs(model)
    steps = len(t) - 1
    command, env = wine
    proc = c_host.run(windows_host, job_for(fmu, tmp_path, "win", inputs, steps, "win64"), env,
                      timeout=180, command=command)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-3000:], proc.stderr[-3000:])
    windows = c_host.outputs(proc.stdout)
    proc = c_host.run(linux_host, job_for(fmu, tmp_path, "linux", inputs, steps), env={})
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-3000:], proc.stderr[-3000:])
    linux = c_host.outputs(proc.stdout)
    assert windows.shape == linux.shape == (steps, len(fmu.outputs))
    for i, name in enumerate(fmu.outputs):
        scale = np.abs(linux[:, i]).max()
        difference = np.abs(windows[:, i] - linux[:, i])
        print(f"{model}.{name}: max |wine - linux64| = {difference.max():.3g}, max |linux64| = {scale:.3g}"
              + (f", relative {difference.max() / scale:.3g}" if scale else "")
              + f"; bit-identical in {np.mean(difference == 0):.1%} of the steps")
        np.testing.assert_allclose(windows[:, i], linux[:, i], rtol=1e-12, atol=1e-12 * scale, err_msg=name)
