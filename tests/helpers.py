"""Helpers shared by several test modules: the independent tools (OMSimulator, the FMU Compliance
Checker, fmusim, ecos's CLI) and how to read what they write, fmpy's reference runs, the BLAS
kernels a fresh interpreter runs, and the closed-form CgLp. Fixtures built on them are in
conftest.py; the C hosts' jobs are in c_host.py. A test module imports from here, never from
another test module (tests/test_structure.py checks that)."""
import csv
import importlib.util
import math
import os
import re
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from components.model.cglp import cglp_matrices

H = 1e-4
"""[s] the blocks' sample period, and the step of the tools' runs."""
TOOLS = Path(os.environ.get("RDOB_TOOLS", Path(__file__).resolve().parents[2] / "shared" / "tools"))
"""The independent FMI tools: ../shared/tools beside the project, or RDOB_TOOLS."""
PLAIN_PATH = {"PATH": "/usr/bin:/bin"}
"""The whole environment of a tool's run: nothing of this Python."""
MODELS = ("PiezoPlant", "HinfController", "LinearFilter", "CgLp", "Sum", "Reference")
SUMMARY = re.compile(r"FMU check summary:\s*FMU reported:\s*(\d+) warning\(s\) and error\(s\)\s*"
                     r"Checker reported:\s*(\d+) Warning\(s\)\s*(\d+) Error\(s\)", re.S)
"""The FMU Compliance Checker's closing summary: (FMU reported, checker warnings, checker errors)."""

SHARED = "RDOB_TEST_SHARED"
"""Environment variable naming the folder of a run's built-once files: a pytest that a test starts
with it set builds nothing its parent has built."""


def shared_folder(tmp_path_factory):
    """The folder all pytest-xdist workers of this run share: the parent of each worker's own
    temporary folder (pytest-xdist's recipe), the temporary folder itself without workers."""
    if os.environ.get(SHARED):
        return Path(os.environ[SHARED])
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def tool(name):
    """The executable ``name`` of the tools folder; skips the test when it is not there."""
    binary = TOOLS / name
    if not binary.is_file() or not os.access(binary, os.X_OK):
        pytest.skip(f"no executable {binary}")
    return binary


def read_omsimulator_csv(path):
    """(names, rows) of an OMSimulator result, keeping the last row of every time (it writes
    each communication point twice: before and after event handling)."""
    with open(path) as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    names, data = rows[0], np.array([[float(x) for x in r] for r in rows[1:] if r])
    last = np.append(data[1:, 0] != data[:-1, 0], True)
    return names, data[last]


def read_omsimulator_mat(path):
    """{name: values} of an OMSimulator .mat result (MATLAB v4, "binTrans": the doubles as it computed them,
    where its CSV prints 12 significant digits), keeping the last row of every time as read_omsimulator_csv."""
    import scipy.io
    mat = scipy.io.loadmat(path, chars_as_strings=False)
    kind = ["".join(row).strip() for row in mat["Aclass"]]
    assert kind[3] == "binTrans", kind                   # names as columns, one row of data_2 a variable
    names = ["".join(mat["name"][:, j]).rstrip("\x00 ") for j in range(mat["name"].shape[1])]
    tables = {1: mat["data_1"], 2: mat["data_2"]}
    values = {}
    for j, name in enumerate(names):                     # dataInfo: which table (0: time, in data_2), signed row
        table, row = int(mat["dataInfo"][0, j]), int(mat["dataInfo"][1, j])
        values[name] = np.sign(row) * tables[table or 2][abs(row) - 1]
    time = values["time"]
    last = np.append(time[1:] != time[:-1], True)
    return {name: v[last] if len(v) == len(time) else v for name, v in values.items()}


def omsimulator_stop_time(steps, step=H):
    """The time OMSimulator reaches after ``steps`` fixed steps: it sums them (t += step) and cuts the step that
    would pass --stopTime short, so a stop time of steps * step gives a last step some 1e-15 s off (0.1 s:
    t_999 + 1e-4 = 0.10000000000000184) or an extra one (1 s: 0.9999999999999062 after 10000 steps)."""
    t = 0.0
    for _ in range(steps):
        t += step
    return t


def fmpy_reference(fmu_path, names, stop=0.1, start_values=None):
    """fmpy's simulation of the FMU with its default (start) inputs, one row per step."""
    from fmpy import simulate_fmu
    return simulate_fmu(str(fmu_path), start_time=0.0, stop_time=stop, step_size=H, output_interval=H,
                        output=list(names), start_values=start_values or {})


def assert_equal_to_fmpy(model, names, rows, reference, what="OMSimulator"):
    """Every column of an OMSimulator result (12 significant digits) equals fmpy's to 1e-10."""
    assert len(reference) == len(rows)
    for i, name in enumerate(names[1:], start=1):
        expected = np.asarray(reference[name.split(".")[-1]], dtype=float)
        scale = np.abs(expected).max()
        difference = np.abs(rows[:, i] - expected)
        print(f"{model}.{name}: max |{what} - fmpy| = {difference.max():.3g}, max |fmpy| = {scale:.3g}"
              + (f", relative {difference.max() / scale:.3g}" if scale else ""))
        np.testing.assert_allclose(rows[:, i], expected, rtol=1e-10, atol=1e-10 * scale, err_msg=name)


def drive(inst, inputs, outputs=("y",), Ts=1e-4):
    """Run a single-input FMU sample by sample through FMI: set u(k), read y(k), step."""
    result = np.empty((len(inputs), len(outputs)))
    for k, u in enumerate(inputs):
        inst.set({"u": float(u)})
        result[k] = [inst.get(name) for name in outputs]
        inst.step(k * Ts, Ts)
    return result


# --- ecos's command-line runner (shipped inside ecospy; not a dependency) -----------------------

def ecos_binary(tmp_path):
    """An executable copy of ecospy's ecos CLI in ``tmp_path``; skips where there is none or it does not run."""
    spec = importlib.util.find_spec("ecospy")
    if spec is None:
        pytest.skip("ecospy is not installed (pip install ecospy) for its ecos CLI")
    binary = Path(spec.origin).parent / "binaries" / "ecos"
    if not binary.is_file():
        pytest.skip(f"no ecos binary in {binary.parent}")
    copy = tmp_path / "ecos"                    # the wheel installs it without the x bit
    shutil.copyfile(binary, copy)
    copy.chmod(copy.stat().st_mode | stat.S_IXUSR)
    if subprocess.run([str(copy), "--version"], capture_output=True).returncode != 0:
        pytest.skip("the ecos binary does not run here (needs libtbb12)")
    return copy


def ecos_like_reference(fmu_dir, stop, h=1e-4):
    """plant.y of hinf under ecos's master: Jacobi (step every instance, then pass every
    output on), with the inputs at t = 0 propagated to a fixed point first."""
    from orchestrator.cosim.fmu import Instance
    from orchestrator.experiment import experiment_overrides, resolve
    topo, extra = resolve("hinf")
    params = experiment_overrides(topo, 30.0, 0.2, 1e-4, True, 0, extra)
    inst = {n: Instance(Path(fmu_dir) / f"{b.model}.fmu", n, {**b.parameters, **params.get(n, {})})
            for n, b in topo.blocks.items()}
    try:
        for i in inst.values():
            i.initialize(0.0)

        def transfer():
            values = {src: inst[src.split(".")[0]].get(src.split(".", 1)[1]) for src, _ in topo.connections}
            for src, dst in topo.connections:
                name, var = dst.split(".", 1)
                inst[name].set({var: values[src]})
        for _ in range(len(inst)):
            transfer()
        y = []
        for k in range(int(round(stop / h))):
            y.append(inst["plant"].get("y"))
            for i in inst.values():
                i.step(k * h, h)
            transfer()
        return np.array(y)
    finally:
        for i in inst.values():
            i.close()


def ecos_csv(path):
    """{variable: column} of an ecos result file."""
    with open(path) as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    names = [name.split("[")[0] for name in rows[0]]
    data = np.array([[float(x) for x in row] for row in rows[1:]])
    return {name: data[:, i] for i, name in enumerate(names)}


# --- BLAS kernels -------------------------------------------------------------------------------

KERNELS = ("Haswell", "Sandybridge", "Prescott", "SkylakeX", "Nehalem")
"""OPENBLAS_CORETYPE values to try; a test keeps those this machine's OpenBLAS really runs."""


def blas_kernel(env):
    """The OpenBLAS kernel numpy runs under ``env`` (threadpoolctl), in a fresh interpreter."""
    code = ("import numpy, threadpoolctl; "
            "print(','.join(sorted({str(i.get('architecture')) for i in threadpoolctl.threadpool_info() "
            "if i.get('internal_api') == 'openblas'})))")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    return proc.stdout.strip() if proc.returncode == 0 else None


def numpy_avx512_off(env):
    """``env`` with numpy's AVX-512 kernels disabled (its exp/log differ there), or None where
    this numpy or this CPU has none to disable."""
    code = ("import numpy._core._multiarray_umath as m; "
            "print(' '.join(f for f in m.__cpu_dispatch__ if f in ('X86_V4', 'AVX512_ICL', 'AVX512_SPR') "
            "and m.__cpu_features__.get(f)))")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    features = proc.stdout.strip() if proc.returncode == 0 else ""
    return {**env, "NPY_DISABLE_CPU_FEATURES": features} if features else None


# --- the closed-form CgLp -----------------------------------------------------------------------

def exact_cglp(times, gamma, parameters, resets, amplitude=1.0, frequency=50.0):
    """y(t) of the reset system for u = a sin(w t) from rest: between resets the linear
    solution x_p + e^{A (t - t_k)} (x(t_k+) - x_p(t_k)), x_R -> gamma x_R at each t_k of
    ``resets``. ``parameters``: (omega_r, zeta_r, omega_f, alpha) of eq. Arhocglp as printed."""
    w = 2.0 * math.pi * frequency
    A, B, C, _, _ = cglp_matrices(*parameters)
    phasor = amplitude * np.linalg.solve(1j * w * np.eye(4) - A, B)

    def x_p(t):
        return np.imag(phasor * np.exp(1j * w * t))
    rho = np.diag([gamma, gamma, 1.0, 1.0])
    t_k, x_k, pending, y = 0.0, np.zeros(4), list(resets), np.empty(len(times))
    for i, t in enumerate(times):
        while pending and pending[0] <= t:
            t_next = pending.pop(0)
            x_minus = x_p(t_next) + scipy.linalg.expm(A * (t_next - t_k)) @ (x_k - x_p(t_k))
            t_k, x_k = t_next, rho @ x_minus
        y[i] = C @ (x_p(t) + scipy.linalg.expm(A * (t - t_k)) @ (x_k - x_p(t_k)))
    return y


def source_files(path):
    """<SourceFiles> of an FMU's CoSimulation element (fmpy does not read them for FMI 2.0)."""
    import xml.etree.ElementTree as ET
    import zipfile
    with zipfile.ZipFile(path) as archive:
        root = ET.fromstring(archive.read("modelDescription.xml"))
    return [f.get("name") for f in root.find("CoSimulation").find("SourceFiles")]


def read_csv(path):
    return np.genfromtxt(path, delimiter=",", names=True)


def fmusim_me(fmu, rows, stop, out, tolerance=None, start_values=None):
    """fmusim's model exchange with CVODE on a CSV input of (time, u) rows, ``start_values`` {name: text}
    set (--start-value); the process."""
    with open(out.with_suffix(".in.csv"), "w") as f:
        f.write("time,u\n" + "".join(f"{float(t)!r},{float(u)!r}\n" for t, u in rows))
    command = [str(tool("fmusim.linux64")), "--interface-type", "me", "--solver", "cvode", "--stop-time", repr(stop),
               "--output-interval", repr(1e-4), "--input-file", str(out.with_suffix(".in.csv")),
               "--output-file", str(out), str(fmu)]
    if tolerance is not None:
        command[1:1] = ["--tolerance", repr(tolerance)]
    for name, value in (start_values or {}).items():
        command[1:1] = ["--start-value", name, value]
    return subprocess.run(command, capture_output=True, text=True, timeout=300, env=PLAIN_PATH)


def export_loop_fmu(fmu_dir, out, topology, *args, stop=None):
    """Write the loop FMU of ``topology`` with `rdob export-fmu --this-platform` to ``out`` (args: more options), from
    the FMUs of ``fmu_dir``, its default experiment ending at ``stop`` (None: the command's default); ``out``."""
    from orchestrator.cli import main
    times = [] if stop is None else ["--stop-time", str(stop)]
    assert main(["export-fmu", "--topology", topology, "--out", str(out), "--fmu-dir", str(fmu_dir), *times,
                 "--this-platform", *args]) == 0
    return out
