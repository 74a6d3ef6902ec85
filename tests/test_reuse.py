"""Load once, run many (orchestrator.cosim.fmu): a run on instances a previous run released
(fmi2Reset, then the new parameters) gives the bits of a fresh process's run, for both kinds
of FMU (and through the native FMUs' Model Exchange interface); every number of its JSON and
both CSV files equals the fresh run's.

The reference is a run in a new Python process, where every instance is a fresh fmi2Instantiate;
the reused instances have first run rdob1 with another seed, noise, reference and CgLp gamma."""
import json
import subprocess
import sys

import pytest

import orchestrator
from orchestrator import topologies
from orchestrator.cosim import fmu

STOP_S = 0.15
"""Long enough for metrics after the 0.1 s settling time; short for the pythonfmu FMUs."""
TARGET = {"seed": 3, "noise": 2e-4, "overrides": {"cglp": {"gamma": 0.4}}}
"""The run compared with the fresh process's."""
BEFORE = ({"seed": 11, "noise": 5e-4, "ref_freq": 120.0, "overrides": {"cglp": {"gamma": -0.2}}},
          {"seed": 0, "hysteresis": False, "overrides": {"q2": {"b[0]": 0.5}}})
"""Runs on the same instances before it: other seeds and parameters, left behind by fmi2Reset."""
TIMING = {"wall_time", "real_time_factor", "run_id"}
"""Summary entries that name when and how fast a run was, not what it computed."""

FRESH = """
import json, sys
import orchestrator
fmu_dir, out, native, settings = sys.argv[1], sys.argv[2], sys.argv[3] == "1", json.loads(sys.argv[4])
orchestrator.run("rdob1", stop_time=float(sys.argv[5]), native=native, fmu_dir=fmu_dir, out=out, **settings)
"""


def _files(out):
    """{name: bytes} of a run's output folder (its lock file aside)."""
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.suffix in (".json", ".csv")}


def _numbers(summary):
    """The summary without its timing entries (TIMING), at any depth."""
    if isinstance(summary, dict):
        return {k: _numbers(v) for k, v in summary.items() if k not in TIMING}
    if isinstance(summary, list):
        return [_numbers(v) for v in summary]
    return summary


def _assert_same_run(fresh, reused):
    assert sorted(fresh) == sorted(reused)
    for name in fresh:
        if name.endswith(".json"):
            a, b = json.loads(fresh[name]), json.loads(reused[name])
            assert _numbers(a) == _numbers(b), name
        else:
            assert fresh[name] == reused[name], name        # every number, written in full


@pytest.fixture(scope="module")
def folders(fmus, native_fmus, tmp_path_factory):
    """fmu_dir holding both kinds: the pythonfmu FMUs and, in native/, the C ones."""
    import shutil
    root = tmp_path_factory.mktemp("reuse-fmus")
    (root / "native").mkdir()
    for path in fmus.values():
        shutil.copy(path, root)
    for path in native_fmus.values():
        shutil.copy(path, root / "native")
    return root


@pytest.mark.parametrize("native, interface", [(True, "cs"), (False, "cs"),
                                               pytest.param(True, "me", marks=pytest.mark.slow)],
                         ids=["native", "pythonfmu", "native-model-exchange"])
def test_a_reused_instance_gives_a_fresh_instances_bits(folders, native, interface, tmp_path):
    fresh_out = tmp_path / "fresh"
    target = {**TARGET, "interface": interface}
    subprocess.run([sys.executable, "-c", FRESH, str(folders), str(fresh_out), "1" if native else "0",
                    json.dumps(target), repr(STOP_S)], check=True)
    for settings in BEFORE:
        orchestrator.run("rdob1", stop_time=STOP_S, native=native, fmu_dir=folders, interface=interface,
                         **settings)
    released = {id(inst) for idle in fmu._IDLE.values() for inst in idle}
    assert len(released) >= sum(b.model != "Sum" for b in topologies.rdob1().blocks.values())
    reused_out = tmp_path / "reused"
    orchestrator.run("rdob1", stop_time=STOP_S, native=native, fmu_dir=folders, out=reused_out, **target)
    assert {id(inst) for idle in fmu._IDLE.values() for inst in idle} == released    # the same instances ran
    _assert_same_run(_files(fresh_out), _files(reused_out))


def test_a_process_loads_each_fmu_once(folders):
    """The second run extracts and parses nothing: the loaded FMUs are keyed by content."""
    orchestrator.run("rdob1", stop_time=0.01, native=True, fmu_dir=folders)
    units = dict(fmu._UNITS)
    orchestrator.run("rdob1", stop_time=0.01, native=True, fmu_dir=folders, seed=5)
    assert fmu._UNITS == units


def test_a_failed_instance_is_not_reused(folders):
    """An instance whose FMI call failed is freed, not kept for the next run."""
    path = folders / "native" / "CgLp.fmu"
    inst = fmu.Instance.acquire(path, "cglp-failing", {"zeta_r": 0.0})
    with pytest.raises(fmu.FMUError, match="zeta_r"):
        inst.initialize()
    inst.release()
    assert inst.fmu is None
    assert not fmu._IDLE.get((fmu.Instance, fmu.content_hash(path), "cglp-failing", False))
