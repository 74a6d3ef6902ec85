"""The compiled step executor (orchestrator/cosim/executor.py) against the Python loop
(CoSimulation._loop): the same bits, the same stop, the same failure."""
import math

import numpy as np
import pytest

from orchestrator.cosim import executor, plan
from orchestrator.cosim.fmu import FMUError
from orchestrator.cosim.master import CoSimulation
from orchestrator.experiment import DEFAULTS, experiment_overrides, resolve
from orchestrator.topologies import MAIN_JOB

TOPOLOGIES = MAIN_JOB + ("openloop",)
MODES = ("gauss-seidel", "jacobi")
KINDS = ("pythonfmu", "native")
OVERFLOW = {"reference": {"offset": 1e308, "step_height": 1e308, "step_time": 0.002}}
"""A reference that becomes inf at 2 ms: the next fmi2SetReal of it is refused."""

pytestmark = pytest.mark.skipif(executor.library() is None, reason="no C compiler for the step executor")


@pytest.fixture(scope="module")
def kinds(fmus, native_fmus):
    return {"pythonfmu": fmus, "native": native_fmus}


def simulate(paths, name, which, mode="gauss-seidel", junctions=True, stop_time=0.1, bound=DEFAULTS["bound"],
             overrides=None, progress=None):
    """(columns, status) of one run of topology ``name`` (noise on, seed 3) with executor ``which``."""
    topo, extra = resolve(name, overrides)
    params = experiment_overrides(topo, DEFAULTS["ref_freq"], DEFAULTS["ref_amp"], 1e-3, True, 3, extra)
    sim = CoSimulation(topo, paths, mode=mode, junctions=junctions, overrides=params)
    try:
        return sim.run(stop_time, bound=bound, executor=which, progress=progress)
    finally:
        sim.close()


def assert_identical(python, c):
    """Every recorded column equal to the bit, and the same status (but the wall time)."""
    (a, sa), (b, sb) = python, c
    assert (sa.pop("executor"), sb.pop("executor")) == ("python", "c")
    sa.pop("wall_time"), sb.pop("wall_time")
    assert sa == sb
    assert a.keys() == b.keys()
    for column in a:
        assert np.array_equal(a[column], b[column]), column
        assert a[column].tobytes() == b[column].tobytes(), column      # -0.0 and 0.0 too


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("topology", TOPOLOGIES)
def test_c_executor_equals_the_python_loop(kinds, topology, mode, kind):
    runs = [simulate(kinds[kind], topology, which, mode, stop_time=0.2) for which in ("python", "c")]
    assert_identical(*runs)
    if "cglp.reset_count" in runs[1][0]:             # the GetInteger path ran
        assert runs[1][0]["cglp.reset_count"][-1] > 0


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("topology", TOPOLOGIES)
def test_c_executor_equals_the_python_loop_with_sum_fmus(kinds, topology, mode, kind):
    assert_identical(*[simulate(kinds[kind], topology, which, mode, junctions=False) for which in ("python", "c")])


@pytest.mark.parametrize("kind", KINDS)
def test_a_runaway_stops_both_at_the_same_sample(kinds, kind):
    runs = [simulate(kinds[kind], "hinf", which, bound=100.0) for which in ("python", "c")]
    status = runs[1][1]
    assert status["status"] == "diverged" and status["signal"] == "controller.y"
    assert len(runs[1][0]["time"]) == status["steps"] == round(status["time"] / 1e-4) + 1
    assert_identical(*runs)


@pytest.mark.parametrize("junctions", (True, False))
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("case, overrides", [("doStep", {"controller": {"b[0]": 1e308}}), ("setReal", OVERFLOW)])
def test_an_fmi_failure_gives_the_same_error(kinds, kind, junctions, case, overrides):
    """doStep refused (the controller's output overflows in its step, b[0] = 1e308), and fmi2SetReal refused
    (an infinite reference into the junction err, or into the Sum FMU err)."""
    messages = []
    for which in ("python", "c"):
        with pytest.raises(FMUError) as failure:
            simulate(kinds[kind], "hinf", which, junctions=junctions, bound=math.inf, overrides=overrides)
        messages.append(str(failure.value))
    assert messages[0] == messages[1]
    assert ("with u = 0.0435" if case == "doStep" else "not finite") in messages[0]


def test_progress_and_small_sink_chunks_are_the_python_loops(kinds, monkeypatch):
    """progress(k, n) at the same k; a sink whose buffer() gives 7 rows at a time still
    gets every row (the C loop returns at chunk ends and at progress points)."""
    monkeypatch.setattr(plan.Record, "CHUNK", 7)
    calls = {}
    runs = [simulate(kinds["native"], "rdob1", which, stop_time=0.35,
                     progress=lambda k, n, w=which: calls.setdefault(w, []).append((k, n)))
            for which in ("python", "c")]
    assert calls["python"] == calls["c"] == [(k, 3501) for k in range(0, 3501, 1000)]
    assert_identical(*runs)


def test_without_a_compiler_auto_runs_the_python_loop(kinds, monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("RDOB_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(executor, "_LIBRARY", [])
    with pytest.raises(executor.ExecutorUnavailable, match="C compiler"):
        executor.choose("c")
    columns, status = simulate(kinds["native"], "hinf", "auto", stop_time=0.01)
    assert status["executor"] == "python" and len(columns["time"]) == 101
    with pytest.raises(ValueError, match="executor 'fast'"):
        executor.choose("fast")


def test_the_library_is_compiled_once_into_the_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("RDOB_CACHE_DIR", str(tmp_path))
    path = executor.compile_executor()
    assert path is not None and path.parent == tmp_path and path.name.startswith("step_executor-")
    stamp = path.stat().st_mtime_ns
    assert executor.compile_executor() == path and path.stat().st_mtime_ns == stamp


def test_rdob_run_chooses_the_executor():
    from orchestrator.cli import _parser
    assert _parser().parse_args(["run"]).executor == "auto"
    assert _parser().parse_args(["run", "--executor", "python"]).executor == "python"
    with pytest.raises(SystemExit):
        _parser().parse_args(["run", "--executor", "fast"])
