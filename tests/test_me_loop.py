"""The Model Exchange loop (orchestrator/cosim/me_master.py, `rdob run --interface me --native`)
against the co-simulation loop, which is verified against closed forms elsewhere."""
import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from orchestrator.experiment import run


def _rdob_run(fmu_dir, out, *options, env=None):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", "--native", "--fmu-dir", str(fmu_dir),
                           "--out", str(out), *options], capture_output=True, text=True, env=env)


def _column(path, name):
    with open(path, newline="") as f:
        return np.array([float(row[name]) for row in csv.DictReader(f)])


@pytest.mark.slow
@pytest.mark.parametrize("topology", ["hinf", "dob"])
def test_me_loop_equals_the_cs_loop_where_the_plant_is_the_only_continuous_block(native_fmu_dir, tmp_path, topology):
    """Noise off, 0.2 s: no continuous state in either topology in ME (the plant's held-input closed form, the
    sampled blocks), so y of the ME loop has the CS loop's bits."""
    common = ("--topology", topology, "--noise", "0", "--stop-time", "0.2", "--name", topology)
    for interface in ("cs", "me"):
        proc = _rdob_run(native_fmu_dir, tmp_path / interface, *common, "--interface", interface)
        assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    cs, me = (_column(tmp_path / i / f"{topology}.csv", "y") for i in ("cs", "me"))
    assert len(cs) == len(me) == 2001
    assert me.tobytes() == cs.tobytes()
    record = json.loads((tmp_path / "me" / f"{topology}.json").read_text())
    assert record["interface"] == "me" and record["status"] == "ok" and record["fmu_kind"] == "native"
    assert record["solver"]["rtol"] == 1e-9 and record["solver"]["atol"] == 1e-12
    assert record["events"] == 2000                  # one time event per 10 kHz sample after t = 0


@pytest.mark.slow
@pytest.mark.parametrize("topology", ["rdob1", "rdob2"])
def test_rdobs_run_to_the_end_as_model_exchange(native_fmu_dir, tmp_path, topology):
    proc = _rdob_run(native_fmu_dir, tmp_path, "--topology", topology, "--stop-time", "0.2", "--interface", "me",
                     "--name", topology)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    record = json.loads((tmp_path / f"{topology}.json").read_text())
    assert record["interface"] == "me" and record["steps"] == 2001
    assert record["status"] in ("ok", "saturated", "growing", "diverged")
    assert record["metrics"]["reset_count"] > 0


def test_me_loop_with_noise_and_hysteresis_follows_the_cs_loop(native_fmu_dir):
    """The sampled noise and the Bouc-Wen jumps at the time events as in co-simulation."""
    cs = run("dob", stop_time=0.05, fmu_dir=native_fmu_dir, native=True)
    me = run("dob", stop_time=0.05, fmu_dir=native_fmu_dir, native=True, interface="me")
    assert np.max(np.abs(me.signals["y"] - cs.signals["y"])) / np.max(np.abs(cs.signals["y"])) < 1e-6


@pytest.mark.slow
def test_me_loop_gives_the_same_bits_on_a_repeated_run(native_fmu_dir):
    a = run("rdob1", stop_time=0.03, fmu_dir=native_fmu_dir, native=True, interface="me")
    b = run("rdob1", stop_time=0.03, fmu_dir=native_fmu_dir, native=True, interface="me")
    for column in a.signals:
        assert a.signals[column].tobytes() == b.signals[column].tobytes(), column


@pytest.mark.parametrize("options, says", [
    (("--interface", "me", "--kind", "pythonfmu"), "--interface me needs --native"),
    (("--interface", "me", "--native", "--master", "jacobi"), "--interface me has no master 'jacobi'"),
    (("--interface", "me", "--native", "--rtol", "0"), "rtol"),
])
def test_a_combination_that_cannot_run_is_one_line_and_exit_2(tmp_path, options, says):
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", "--topology", "dob",
                           "--fmu-dir", str(tmp_path / "none"), "--out", str(tmp_path / "out"), *options],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and says in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not (tmp_path / "none").exists()           # refused before anything is built


@pytest.mark.slow
def test_state_events_of_a_continuous_input_are_located_as_a_single_fmu_host_does(native_fmus, tmp_path):
    """A sine (Reference, algebraic) into CgLp: the resets are state events inside the 10 kHz
    intervals, found by the master's root finding; y equals tests/me_host.py's run of CgLp alone
    on the same sine (its own DOP853 at rtol 1e-12, brentq) and every crossing resets once."""
    import math
    from me_host import MeHost
    from orchestrator.cosim.me_master import MeSimulation
    from orchestrator.topologies import Block, Topology
    amplitude, frequency, phase, stop = 1.0, 50.0, 0.3, 0.0555
    topology = Topology("sine_cglp", "a sine into CgLp",
                        {"reference": Block("Reference", {"amplitude": amplitude, "frequency": frequency,
                                                          "phase": phase}),
                         "cglp": Block("CgLp", {"gamma": 0.4})},
                        (("reference.y", "cglp.u"),), {"y": "cglp.y", "reset_count": "cglp.reset_count"})
    sim = MeSimulation(topology, native_fmus)
    try:
        got, status = sim.run(stop)
    finally:
        sim.close()
    w = 2 * math.pi * frequency
    host = MeHost(native_fmus["CgLp"], tmp_path / "u", {"gamma": 0.4},
                  lambda t: {"u": amplitude * math.sin(w * t + phase)})
    ref = host.run(stop, got["time"], ("y", "reset_count"))
    host.close()
    crossings = int(math.floor((stop * w + phase) / math.pi))
    assert status["status"] == "ok" and got["cglp.reset_count"][-1] == ref["reset_count"][-1] == crossings == 5
    assert np.array_equal(got["cglp.reset_count"], ref["reset_count"])
    inside = slice(0, -1)              # me_host is used (and checked) on grids inside (0, stop)
    assert np.max(np.abs(got["cglp.y"][inside] - ref["y"][inside])) / np.max(np.abs(ref["y"])) < 1e-6
    assert status["events"] == crossings      # no sampled block: no time events; armed at t = 0


@pytest.mark.slow
def test_me_runs_are_byte_identical_under_every_blas_kernel(environments, native_fmu_dir, tmp_path):
    """The main job in Model Exchange, 0.1 s (rdob1 and rdob2 saturate there: one ulp in a stage
    sum grows into another row), under three OpenBLAS kernels: every CSV and CPSD file, metric,
    status and parameter byte for byte."""
    runs = {}
    for i, (label, env) in enumerate(environments.items()):
        out = tmp_path / f"out{i}"
        proc = _rdob_run(native_fmu_dir, out, "--interface", "me", "--stop-time", "0.1", env=env)
        assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
        runs[label] = {path.name: (json.dumps({k: json.loads(path.read_text())[k]
                                               for k in ("metrics", "status", "instances", "solver", "events")},
                                              sort_keys=True) if path.suffix == ".json" else path.read_bytes())
                       for path in sorted(out.iterdir())}
    (first_label, first), *others = runs.items()
    assert {"rdob1+interface=me.csv", "rdob2+interface=me.csv", "rdob1+interface=me.json",
            "rdob1+interface=me.cpsd.csv"} <= set(first)
    for label, files in others:
        assert files.keys() == first.keys()
        for name in first:
            assert files[name] == first[name], f"{name} under {label} differs from {first_label}"


def test_the_fixed_order_dop853_takes_scipys_steps():
    """me_master.Dop853 against scipy's DOP853 on a forced, lightly damped linear ODE with
    states of very different scales (as the plant's and CgLp's), each step started from scipy's
    state and proposed step: the same accepted step, state and dense output to rounding (the sums
    differ in order only), and the next step proposed within 1e-6 (the error estimate is a small
    difference of the stage sums, so its rounding is relatively larger)."""
    from scipy.integrate import DOP853
    from orchestrator.cosim.me_master import Dop853
    A = np.array([[0.0, 1.0, 0.0, 0.0], [-4e6, -40.0, 0.0, 0.0], [0.0, 0.0, -3e3, 0.0], [1e-6, 0.0, 2.0, -50.0]])

    def rhs(t, x):
        return A @ x + np.array([0.0, 1e3 * np.sin(2e3 * t), 0.5, 0.0])
    x0 = np.array([1e-3, 0.0, 2.0, 1e-9])
    ours = Dop853(rhs, 0.0, x0, 0.01, rtol=1e-9, atol=1e-12, first_step=1e-5)
    ref = DOP853(rhs, 0.0, x0, 0.01, rtol=1e-9, atol=1e-12, first_step=1e-5)
    steps, same_step = 0, 0
    while ref.status == "running":
        ours.t, ours.y, ours.f, ours.h_abs = ref.t, ref.y.copy(), ref.f.copy(), ref.h_abs
        ours.step()
        ref.step()
        steps += 1
        # a rejected trial shrinks the step by the error's -1/8 power: the accepted step within 1e-6
        dt = ours.t - ref.t
        same_step += dt == 0.0
        assert ours.status == ref.status and ours.t_old == ref.t_old, steps
        assert abs(dt) <= 1e-6 * ref.step_size and abs(ours.h_abs - ref.h_abs) <= 1e-6 * ref.h_abs, steps
        tol = 1e-13 * (np.abs(ref.y) + 1e-12) + 2.0 * np.abs(ref.f * dt)
        assert np.all(np.abs(ours.y - ref.y) <= tol), steps
        t_mid = 0.5 * (ref.t_old + ref.t)
        assert np.all(np.abs(ours.dense_output()(t_mid) - ref.dense_output()(t_mid)) <= tol), steps
    print(f"{steps} steps, {same_step} of them the same to the bit")
    assert ours.status == "finished" and steps > 20 and same_step >= steps - 5, (steps, same_step)
