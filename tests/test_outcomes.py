"""Honest outcomes: every run labelled by what happened (ok, saturated, growing,
diverged), only voltages bounded, exit 0 for results, every metric for every status."""
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestrator.observer import outcome
from orchestrator.report import outcomes
from orchestrator.topologies import MAIN_JOB, PARTIAL_RESET_SETTINGS

ROOT = Path(__file__).resolve().parent.parent
METRICS = ("rms_error_nm", "max_abs_error_nm", "error_energy_below_200hz_nm2", "error_energy_above_200hz_nm2",
           "clip_fraction", "max_abs_u_p_v", "largest_internal")


def rdob(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def fmu_dir(fmus, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmus")
    for path in fmus.values():
        shutil.copy(path, folder)
    return folder


def run_one(fmu_dir, out, *args, kind=("--kind", "pythonfmu")):
    proc = rdob("run", "--fmu-dir", str(fmu_dir), *kind, "--out", str(out), *args)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    return proc


# ------------------------------------------------------------ the criteria, alone
def test_clip_fraction_of_a_sine_is_the_arcsine_law():
    """|A sin| > u_max for a fraction 1 - (2/pi) asin(u_max/A) of a period."""
    t = np.arange(0, 1.1, 1e-5)
    u = 500.0 * np.sin(2 * np.pi * 50.0 * t)
    expected = 1 - 2 / np.pi * math.asin(350.0 / 500.0)
    assert outcome.clip_fraction(t, u, 350.0) == pytest.approx(expected, abs=1e-3)
    assert outcome.clip_fraction(t, 0.5 * u, 350.0) == 0.0


def test_growth_compares_the_last_tenth_with_the_tenth_after_settling():
    t = np.arange(0, 2.0, 1e-4)
    sine = np.sin(2 * np.pi * 30 * t)
    a, b, c, d = 0.1, 0.1 + 0.2, 2.0 - 0.2, 2.0         # windows: after settling, and the last tenth

    def mean_square(rate, lo, hi):                      # of e^{rate t} sin over whole periods: 1/2 the mean
        return (math.exp(2 * rate * hi) - math.exp(2 * rate * lo)) / (2 * rate * (hi - lo)) / 2
    for rate, growing in ((2.0, True), (0.5, False)):
        e = np.exp(rate * t) * sine
        status, evidence = outcome.classify("ok", t, e, np.zeros_like(t), 350.0)
        expected = math.sqrt(mean_square(rate, c, d) / mean_square(rate, a, b))
        assert evidence["growth_ratio"] == pytest.approx(expected, rel=0.01)
        assert (status == "growing") == growing
    assert outcome.growth_ratio(t[:1000], sine[:1000]) is None        # 0.1 s: windows overlap


def test_largest_voltage_ignores_counters_and_other_units():
    t = np.arange(5) * 1e-4
    signals = {"cglp.reset_count": np.arange(5) * 1e9, "plant.displacement": np.full(5, 1e7),
               "cglp.y": np.array([0.0, -7.0, 3.0, 0.0, 1.0])}
    units = {"cglp.reset_count": None, "plant.displacement": "um", "cglp.y": "V"}
    assert outcome.largest_voltage(t, signals, units) == {"signal": "cglp.y", "value_v": -7.0, "time_s": 1e-4}


# ---------------------------------------------------- the published designs, as runs
@pytest.mark.slow
def test_rdob1_as_published_is_bounded(fmu_dir, tmp_path):
    """RMS e 182 nm measured by an independent re-implementation (seed 0, 1 s)."""
    proc = run_one(fmu_dir, tmp_path, "--topology", "rdob1", "--stop-time", "1")
    record = json.loads((tmp_path / "rdob1.json").read_text())
    m = record["metrics"]
    assert record["status"] == "ok"
    assert m["rms_error_nm"] == pytest.approx(182.0, rel=0.05)
    assert m["clip_fraction"] == 0.0
    big = m["largest_internal"]
    assert big["signal"] == "cglp.y" and abs(big["value_v"]) > 10 * 350.0     # the V-equivalent the old bound hit
    assert f"cglp.y {big['value_v']:.4g}" in proc.stdout
    assert record["status_criteria"]["ok"] == outcome.CRITERIA["ok"]


@pytest.mark.slow
def test_rdob2_as_published_is_a_saturated_limit_cycle(fmu_dir, tmp_path):
    run_one(fmu_dir, tmp_path, "--topology", "rdob2")
    record = json.loads((tmp_path / "rdob2.json").read_text())
    assert record["status"] == "saturated"
    assert record["metrics"]["clip_fraction"] > 0.5
    assert record["stop_time_s"] == 1.0 and record["steps"] == 10001        # ran to the end


def test_a_run_beyond_the_bound_is_diverged_with_time_and_signal(fmu_dir, tmp_path):
    proc = run_one(fmu_dir, tmp_path, "--topology", "hinf", "--stop-time", "0.2", "--bound", "100")
    record = json.loads((tmp_path / "hinf.json").read_text())
    assert record["status"] == "diverged" and record["bound"] == 100.0
    assert record["signal"] == "controller.y" and abs(record["value"]) >= 100.0
    assert 0 < record["time"] < 0.2
    line = next(x for x in proc.stdout.splitlines() if "diverged at" in x)
    assert line.startswith("hinf: diverged at t = ") and "controller.y" in line
    assert all(k in record["metrics"] for k in METRICS)                        # metrics of what it has


def test_counters_are_never_compared_with_the_voltage_bound(native_fmu_dir, tmp_path):
    """30 s of rdob1-gamma0.9 with the old 3500 bound: reset_count passes 3500 and the run goes on (the native
    FMUs, whose bits are the pythonfmu FMUs', through the compiled loop: 1 s, where the Python loop takes 70)."""
    run_one(native_fmu_dir, tmp_path, "--topology", "rdob1-gamma0.9", "--stop-time", "30", "--bound", "3500",
            kind=("--native",))
    record = json.loads((tmp_path / "rdob1-gamma0.9.json").read_text())
    assert record["status"] == "ok" and record["steps"] == 300001
    assert record["metrics"]["reset_count"] > 3500


# ------------------------------------------------------------------- the main job
@pytest.fixture(scope="module")
def main_job(fmu_dir, tmp_path_factory):
    cwd = tmp_path_factory.mktemp("main")
    shutil.copytree(fmu_dir, cwd / "fmus")
    return cwd, rdob("run", "--kind", "pythonfmu", cwd=cwd)


def table_rows(text, drop=2):
    """{run: [cells]} of `rdob run`'s table, the last ``drop`` cells (wall time and RTF) dropped;
    cells split on 2+ spaces."""
    lines = [x for x in text.splitlines() if re.match(r"^\S+\s{2,}", x)]
    return {cells[0]: cells[:len(cells) - drop] for cells in (re.split(r"\s{2,}", x.strip()) for x in lines)}


@pytest.mark.slow
def test_main_job_exits_0_with_every_metric_of_every_run(main_job):
    cwd, proc = main_job
    assert proc.returncode == 0, proc.stderr
    rows = table_rows(proc.stdout)
    assert list(rows) == ["topology", *MAIN_JOB]
    assert rows["topology"][:2] == ["topology", "status"]
    for name in MAIN_JOB:
        record = json.loads((cwd / "out" / f"{name}.json").read_text())
        assert rows[name][1] == record["status"] in outcome.STATUSES
        assert all(k in record["metrics"] for k in METRICS)
        numbers = [c for h, c in zip(rows["topology"], rows[name]) if h != "resets"][2:]
        assert "-" not in numbers, rows[name]
    assert rows["rdob1"][1] == "ok" and rows["rdob2"][1] == "saturated"


@pytest.mark.slow
def test_readme_shows_the_table_the_main_job_prints(main_job):
    _, proc = main_job
    readme = (ROOT / "README.md").read_text()
    block = readme.split("<!-- main-job-table -->")[1].split("```")[1]
    assert table_rows(block, drop=0) == table_rows(proc.stdout)


@pytest.mark.slow
def test_fail_on_turns_chosen_statuses_into_exit_1(fmu_dir, tmp_path):
    args = ("run", "--topology", "rdob2", "--stop-time", "0.3", "--fmu-dir", str(fmu_dir), "--kind", "pythonfmu",
            "--out", str(tmp_path))
    failing = rdob(*args, "--fail-on", "saturated")
    assert failing.returncode == 1 and "rdob2" in failing.stderr and "Traceback" not in failing.stderr
    assert rdob(*args, "--fail-on", "diverged,growing").returncode == 0
    bad = rdob(*args, "--fail-on", "exploded")
    assert bad.returncode == 2 and "unknown status exploded" in bad.stderr and len(bad.stderr.splitlines()) == 1


# ------------------------------------------------------------ the report's table
@pytest.mark.slow
def test_report_outcome_table_is_computed_from_its_runs(native_fmu_dir):
    """Another gamma, another table: the row equals a plain run of that setting (on the native FMUs, the report's
    and run()'s default kind, from the session's build: a folder without them would build them first)."""
    from orchestrator import run
    fmu_dir = native_fmu_dir
    other = {**PARTIAL_RESET_SETTINGS, "rdob1": {"cglp": {"gamma": 0.5}}}
    default, changed = outcomes.outcomes(fmu_dir, PARTIAL_RESET_SETTINGS), outcomes.outcomes(fmu_dir, other)
    assert outcomes.markdown(default) != outcomes.markdown(changed)
    row = changed["rdob1"]["partial reset"]
    plain = run("rdob1", fmu_dir=fmu_dir, overrides={"cglp": {"gamma": 0.5}})
    assert row["settings"] == {"gamma": 0.5} and "| gamma 0.5 |" in outcomes.markdown(changed)
    assert row["status"] == plain.status["status"]
    assert row["rms_error_nm"] == plain.metrics["rms_error_nm"]
    assert row["reset_count"] == plain.metrics["reset_count"]
    assert changed["rdob2"] == default["rdob2"]
