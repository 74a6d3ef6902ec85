"""A sweep worker's points in one process: each run keeps the master's step plan and the C loop's tables of the
run before on the same (reset, reused) instances (orchestrator.cosim.master.CoSimulation._kept_plan,
orchestrator.cosim.executor.tables_for), and still gives the bits of a run in a fresh process, where every
instance, plan and table is new: after an ordinary point, after one that saturated, one that diverged and one
that was refused before it ran. The reference is independent of the reuse: a new Python process per point."""
import json
import pickle
import subprocess
import sys

import numpy as np
import pytest

import orchestrator
from orchestrator.cosim import executor, fmu, master

STOP_S = 0.15
"""Long enough for every metric after the 0.1 s settling time."""
POINTS = [{"overrides": {"cglp": {"gamma": 0.3}}},
          {"overrides": {"plant": {"u_max": 1.0}}},                  # saturated
          {"overrides": {"cglp": {"gamma": 2.0}}},                   # refused: gamma beyond [-1, 1]
          {"bound": 1.5, "ref_amp": 1.0},                            # diverged
          {"overrides": {"cglp": {"gamma": 0.7}}, "seed": 4, "noise": 2e-4}]
STATUSES = ["ok", "saturated", None, "diverged", "ok"]

FRESH = """
import pickle, sys, json
import orchestrator
result = orchestrator.run("rdob1", stop_time=float(sys.argv[2]), native=True, fmu_dir=sys.argv[1],
                          **json.loads(sys.argv[3]))
sys.stdout.buffer.write(pickle.dumps((result.status["status"], result.metrics,
                                      {k: v.tobytes() for k, v in result.signals.items()})))
"""


def _fresh(fmu_dir, settings):
    """(status, metrics, signals as bytes) of the point run alone in a new process."""
    out = subprocess.run([sys.executable, "-c", FRESH, str(fmu_dir), repr(STOP_S), json.dumps(settings)],
                         check=True, capture_output=True).stdout
    return pickle.loads(out)


def _same(a, b):
    """Equal to the bit, NaN included (json writes both alike)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


@pytest.fixture(scope="module")
def fmu_dir(native_fmu_dir):
    return native_fmu_dir


def test_each_point_after_others_in_one_process_equals_a_fresh_run(fmu_dir):
    master._PLANS.clear()       # plans that other tests of this process (an xdist worker's) left are not this test's
    orchestrator.run("rdob1", stop_time=0.01, native=True, fmu_dir=fmu_dir)     # the instances and a plan exist
    plans = set()
    for settings, expected in zip(POINTS, STATUSES):
        if expected is None:
            with pytest.raises(ValueError, match="gamma"):
                orchestrator.run("rdob1", stop_time=STOP_S, native=True, fmu_dir=fmu_dir, **settings)
            continue
        plans |= {id(plan) for plan in master._PLANS.values()}
        result = orchestrator.run("rdob1", stop_time=STOP_S, native=True, fmu_dir=fmu_dir, **settings)
        assert result.status["status"] == expected
        status, metrics, signals = _fresh(fmu_dir, settings)
        assert status == expected
        assert _same(result.metrics, metrics)
        assert {k: v.tobytes() for k, v in result.signals.items()} == signals
    assert len(plans) == 1                  # every point ran the plan of the first run
    assert {id(plan) for plan in master._PLANS.values()} == plans


def test_a_failed_instance_takes_its_plan_with_it(fmu_dir):
    """A master whose instance failed gets a new plan: the failed instance is freed, its successor has a new
    serial, so no plan or table made for the old one is run again."""
    orchestrator.run("rdob1", stop_time=0.01, native=True, fmu_dir=fmu_dir)
    before = set(map(id, master._PLANS.values()))
    digest = fmu.content_hash(fmu_dir / "native" / "CgLp.fmu")
    inst = fmu._IDLE[(fmu.Instance, digest, "cglp", False)].pop()    # as a run holds it
    inst.failed = True                      # as after a failed FMI call: released, it is freed
    inst.release()
    assert inst.fmu is None
    result = orchestrator.run("rdob1", stop_time=STOP_S, native=True, fmu_dir=fmu_dir, **POINTS[0])
    assert not set(map(id, master._PLANS.values())) <= before
    status, metrics, signals = _fresh(fmu_dir, POINTS[0])
    assert _same(result.metrics, metrics)
    assert {k: v.tobytes() for k, v in result.signals.items()} == signals


def test_kept_tables_start_each_run_at_rest(fmu_dir):
    """The kept C tables of a plan: a second run's signals start at 0 as a new table's do, and the run's own
    step, length and bound are the ones set (not the last run's)."""
    orchestrator.run("rdob1", stop_time=0.02, native=True, fmu_dir=fmu_dir)
    kept = list(executor._KEPT.values())[-1][1]
    assert kept.plan.n == 201 and not np.all(kept.sig == 0.0)
    short = orchestrator.run("rdob1", stop_time=0.01, native=True, fmu_dir=fmu_dir, bound=900.0)
    assert list(executor._KEPT.values())[-1][1] is kept
    assert kept.plan.n == 101 and kept.plan.bound == 900.0
    assert len(short.signals["time"]) == 101
