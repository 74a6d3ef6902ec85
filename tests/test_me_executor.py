"""The compiled Model Exchange loop (orchestrator/cosim/me_executor.c) against the Python loop of
orchestrator/cosim/me_master.py, which tests/test_me_loop.py checks against the co-simulation and a
single-FMU host; and DOP853's tableau (orchestrator/cosim/dop853_tableau.py) against Runge-Kutta
theory and scipy's copy of it."""
import json
import math
import os
import subprocess
import sys
from fractions import Fraction

import numpy as np
import pytest

from orchestrator.cosim import dop853_tableau as T
from orchestrator.cosim import me_executor

compiled = pytest.mark.skipif(me_executor.library() is None, reason="no C compiler for the Model Exchange loop")
VOLATILE = ("wall_time", "real_time_factor", "run_id", "executor")   # how long it took, which run, which loop


def test_the_tableau_is_scipys_to_the_bit():
    """Our numbers and scipy's (its private module, imported here only)."""
    from scipy.integrate._ivp import dop853_coefficients as scipy_tableau
    for name in ("A", "B", "C", "E3", "E5", "D"):
        assert getattr(T, name).tobytes() == getattr(scipy_tableau, name).tobytes(), name
    assert (T.N_STAGES, T.N_STAGES_EXTENDED) == (scipy_tableau.N_STAGES, scipy_tableau.N_STAGES_EXTENDED)


def test_the_tableau_meets_the_order_conditions():
    """Hairer, Norsett & Wanner II.2: the nodes are the row sums; the weights integrate c^(k-1)
    exactly up to k = 8 and meet the trees of orders 3 and 4 with nested A; the 5th-order estimator
    E5 is a difference of two methods that agree up to c^4 (and not c^5), the 3rd-order E3 up to c^2."""
    A, B, C = T.A, T.B, T.C
    for i in range(1, T.N_STAGES_EXTENDED):      # each of the 30-digit coefficients rounded once: eps of |row|
        assert abs(math.fsum(A[i, :i]) - C[i]) <= 2**-52 * math.fsum(np.abs(A[i, :i])), i
    c = C[:T.N_STAGES]
    for k in range(1, 9):
        assert abs(B @ c ** (k - 1) - float(Fraction(1, k))) <= 1e-15, k
    a = A[:T.N_STAGES, :T.N_STAGES]
    for value, exact in ((B @ a @ c, 1 / 6), (B @ (c * (a @ c)), 1 / 8), (B @ a @ c**2, 1 / 12),
                         (B @ a @ a @ c, 1 / 24)):
        assert abs(value - exact) <= 1e-15
    c13 = C[:T.N_STAGES + 1]
    assert all(abs(T.E5 @ c13 ** k) <= 1e-15 for k in range(5)) and abs(T.E5 @ c13**5) > 1e-4
    assert all(abs(T.E3 @ c13 ** k) <= 1e-15 for k in range(3)) and abs(T.E3 @ c13**3) > 1e-2


@pytest.mark.parametrize("power", range(7))
def test_the_dense_output_is_exact_for_polynomials_of_degree_seven(power):
    """y' = t^p (p <= 6) over one unit step: y(t) = t^(p+1)/(p+1) is a polynomial of degree <= 7, so
    the 7th-order interpolant (the D rows) gives it to rounding at any point of the step."""
    from orchestrator.cosim.me_master import Dop853
    solver = Dop853(lambda t, y: np.array([t**power]), 0.0, np.zeros(1), 1.0, rtol=1.0, atol=1.0, first_step=1.0)
    solver.step()
    assert solver.t_old == 0.0 and solver.t == 1.0
    dense = solver.dense_output()
    for t in (0.1, 0.37, 0.5, 0.83):
        assert abs(dense(t)[0] - t ** (power + 1) / (power + 1)) <= 1e-15, t


def _rdob_run(fmu_dir, out, *options, env=None):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", "--native", "--interface", "me",
                           "--fmu-dir", str(fmu_dir), "--out", str(out), *options], capture_output=True, text=True,
                          env=env)


def _files(out):
    """{file name: bytes}, a JSON file as its dict without the volatile fields (returned apart)."""
    files, volatile = {}, {}
    for path in sorted(out.iterdir()):
        if path.suffix == ".json":
            record = json.loads(path.read_text())
            volatile[path.name] = {k: record.pop(k) for k in VOLATILE}
            files[path.name] = record
        else:
            files[path.name] = path.read_bytes()
    return files, volatile


@pytest.mark.slow
@compiled
@pytest.mark.parametrize("topology, options", [("hinf", ()), ("dob", ()), ("rdob1", ()), ("rdob2", ()),
                                               ("rdob1-gamma0.9", ()), ("rdob1", ("--set", "cglp.gamma=0.5"))])
def test_the_compiled_loop_writes_the_python_loops_files(native_fmu_dir, tmp_path, topology, options):
    """`rdob run --interface me` (the compiled loop by default, under OpenBLAS's Sandybridge kernel)
    and `--executor python` (the reference): the CSV and CPSD files byte for byte, the JSON but for
    the wall time, its real-time factor, the run id and the loop's name."""
    common = ("--topology", topology, "--stop-time", "0.03", *options)
    sandybridge = {**os.environ, "OPENBLAS_CORETYPE": "Sandybridge"}
    runs = {}
    for which, choice, env in (("c", (), sandybridge), ("python", ("--executor", "python"), None)):
        proc = _rdob_run(native_fmu_dir, tmp_path / which, *common, *choice, env=env)
        assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
        runs[which] = _files(tmp_path / which)
    (c_files, c_volatile), (py_files, py_volatile) = runs["c"], runs["python"]
    (record_name,) = [name for name in c_files if name.endswith(".json")]
    stem = record_name[:-len(".json")]
    assert set(c_files) == {f"{stem}.csv", record_name, f"{stem}.cpsd.csv"}
    assert c_files == py_files
    assert c_volatile[record_name]["executor"] == "c" and py_volatile[record_name]["executor"] == "python"
    assert c_files[record_name]["steps"] == 301 and c_files[record_name]["events"] == 300
    published = {"rdob1": 0.0, "rdob2": 0.0, "rdob1-gamma0.9": 0.9}     # the run is the one asked for
    if topology in published:
        gamma = c_files[record_name]["instances"]["cglp"]["parameters"]["gamma"]
        assert gamma == (0.5 if options else published[topology])


def _terminated_plant_run(native_fmus, which):
    """rdob1 with its plant terminated after the initialisation: the first fmi2SetTime is refused."""
    from orchestrator.cosim.fmu import FMUError
    from orchestrator.cosim.me_master import MeSimulation
    from orchestrator.experiment import resolve
    sim = MeSimulation(resolve("rdob1")[0], native_fmus)
    initialize = sim._initialize

    def then_terminate():
        initialize()
        sim.instances["plant"].fmu.terminate()
    sim._initialize = then_terminate
    try:
        with pytest.raises(FMUError) as error:
            sim.run(0.01, executor=which)
    finally:
        sim.close()
    return str(error.value)


@compiled
def test_an_fmu_error_in_the_compiled_loop_is_the_python_loops_line(native_fmus):
    """A refused ME call: the same one line, naming the instance and the FMU's own reason."""
    c, python = (_terminated_plant_run(native_fmus, which) for which in ("c", "python"))
    assert c == python and c.startswith("plant: ") and "SetTime" in c and "\n" not in c, c


@compiled
def test_a_refused_input_in_the_compiled_loop_is_the_python_loops_line(native_fmu_dir, tmp_path):
    """A plant gain of 1e308 overflows the plant's output in the first interval: the controller's
    fmi2SetReal refuses the non-finite input, on one line, exit 2, the same words from both loops.
    (A reference beyond the amplifier's range is refused before either loop starts.)"""
    lines = []
    for which in ("c", "python"):
        proc = _rdob_run(native_fmu_dir, tmp_path / which, "--topology", "dob", "--stop-time", "0.01",
                         "--set", "plant.Pn_K=1e308", "--executor", which)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        lines.append(proc.stderr.strip())
    assert lines[0] == lines[1] and len(lines[0].splitlines()) == 1 and "not finite" in lines[0], lines


def test_without_a_compiler_auto_takes_the_python_loop_and_c_is_refused(monkeypatch):
    from orchestrator.cosim.executor import ExecutorUnavailable
    monkeypatch.setattr(me_executor, "_LIBRARY", [None])
    assert me_executor.choose("auto") == "python" and me_executor.choose("python") == "python"
    with pytest.raises(ExecutorUnavailable, match="compiled Model Exchange loop needs a C compiler"):
        me_executor.choose("c")


def test_the_simulation_loops_import_no_private_module_of_another_package():
    """orchestrator/cosim: no absolute import names a module whose name starts with an underscore."""
    import ast
    from pathlib import Path
    import orchestrator.cosim
    private = []
    for path in Path(orchestrator.cosim.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
            private += [f"{path.name}: {n}" for n in names if any(part.startswith("_") for part in n.split("."))
                        and n != "__future__"]
    assert not private, private
