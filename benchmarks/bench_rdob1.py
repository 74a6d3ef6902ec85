"""Benchmark: `rdob run --topology rdob1 --stop-time 1` at 10 kHz, every signal recorded.

Reports, all measured in this one run (the machines are shared and noisy,
so read the ratios, not the absolute times):
  1. real-time factor of the rdob1 run after start-up (target >= 2),
  2. the orchestrator's own overhead beside the time inside FMI calls
     (a second, instrumented run; its timer cost is measured and removed),
  3. the cost per FMU step beside fmpy's simulate_fmu driving one of the
     same FMUs (HinfController) over the same 1 s at 1e-4 s.
As published, RDOB-1 leaves the +-3500 V bound at 14 ms (README), which
would end the run there; the benchmark uses the documented setting under
which it runs (CgLp gamma = 0.9) so that a full second is simulated.

    python benchmarks/bench_rdob1.py [--fmu-dir fmus]
"""
import argparse
import ctypes
import subprocess
import sys
import time
from collections import Counter

import numpy as np
from fmpy import simulate_fmu

import orchestrator.master as master
from orchestrator.run import ensure_fmus, experiment_overrides
from orchestrator.topologies import Block, Topology, TOPOLOGIES

SETTINGS = {"cglp": {"gamma": 0.9}}
STOP, TS = 1.0, 1e-4


def timed_run(paths):
    """rdob1 with FMI calls timed one by one: (wall, FMI time, calls, steps)."""
    clock, spent, calls = time.perf_counter, Counter(), Counter()

    def calls_(plan, sig):
        for function, comp, vrs, n, values, pairs, setter in plan:
            if setter:
                for i, s in pairs:
                    values[i] = sig[s]
            t0 = clock()
            function(comp, vrs, n, values)
            spent["fmi"] += clock() - t0
            calls["fmi"] += 1
            if not setter:
                for i, s in pairs:
                    sig[s] = values[i]

    def steps_(plan, t, h):
        t, h, one = ctypes.c_double(t), ctypes.c_double(h), ctypes.c_int(1)
        for do_step, comp, _ in plan:
            t0 = clock()
            do_step(comp, t, h, one)
            spent["fmi"] += clock() - t0
            calls["fmi"] += 1

    saved = master._calls, master._steps
    master._calls, master._steps = calls_, steps_
    try:
        sim = master.CoSimulation(TOPOLOGIES["rdob1"](), paths, overrides=_overrides("rdob1"))
        _, status = sim.run(STOP, TS)
        sim.close()
    finally:
        master._calls, master._steps = saved
    t0 = clock()
    for _ in range(100000):
        clock()
    timer = (clock() - t0) / 100000                      # one perf_counter call
    fmi = spent["fmi"] - 2 * timer * calls["fmi"] / 2    # two reads bracket each call; one counts
    return status["wall_time"], fmi, calls["fmi"], status["steps"]


def _overrides(name):
    topo = TOPOLOGIES[name]()
    return experiment_overrides(topo, 30.0, 0.2, 1e-4, True, 0, SETTINGS if name == "rdob1" else None)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default="fmus")
    args = parser.parse_args()
    paths = ensure_fmus(args.fmu_dir)

    # 1. the run itself (start-up measured apart)
    t0 = time.perf_counter()
    sim = master.CoSimulation(TOPOLOGIES["rdob1"](), paths, overrides=_overrides("rdob1"))
    startup = time.perf_counter() - t0
    _, status = sim.run(STOP, TS)
    n_fmus = len(sim.instances)
    sim.close()
    wall, steps = status["wall_time"], status["steps"]
    print(f"rdob1, {STOP:g} s at {1 / TS:.0f} Hz, {n_fmus} FMUs + 2 junctions, every signal recorded "
          f"(settings {SETTINGS}):")
    print(f"  start-up {startup:.2f} s; run {wall:.3f} s -> real-time factor {STOP / wall:.2f} "
          f"(target >= 2): {'met' if STOP / wall >= 2 else 'NOT met'}; status {status['status']}")

    # the CLI form, start-up included
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", "--topology", "rdob1", "--stop-time",
                    str(STOP), "--set", "cglp.gamma=0.9", "--fmu-dir", args.fmu_dir, "--out",
                    "benchmarks/out"], check=False, capture_output=True)
    print(f"  `rdob run --topology rdob1 --stop-time 1 --set cglp.gamma=0.9`, whole process: "
          f"{time.perf_counter() - t0:.2f} s")

    # 2. overhead split
    twall, fmi, ncalls, tsteps = timed_run(paths)
    per = 1e6 / tsteps
    print(f"  instrumented run: {twall * per:.1f} us/step = {fmi * per:.1f} us inside {ncalls / tsteps:.0f} "
          f"FMI calls ({fmi / ncalls * 1e6:.2f} us per call) + {(twall - fmi) * per:.1f} us orchestrator "
          f"({100 * (twall - fmi) / twall:.0f} %)")

    # 3. per FMU step, ours vs fmpy.simulate_fmu on the same FMU
    ours = wall / (steps * n_fmus)
    t = np.arange(0, STOP + TS / 2, TS)
    signal = np.array(list(zip(t, 1e-3 * np.sin(2 * np.pi * 30 * t))), dtype=[("time", float), ("u", float)])
    t0 = time.perf_counter()
    simulate_fmu(str(paths["HinfController"]), stop_time=STOP, output_interval=TS, input=signal,
                 output=["y"], validate=False)
    fmpy_step = (time.perf_counter() - t0) / len(t)
    chain = Topology("chain", "reference -> controller", {"reference": Block("Reference"),
                     "controller": Block("HinfController")}, (("reference.y", "controller.u"),),
                     {"u": "controller.y"})
    sim = master.CoSimulation(chain, paths)
    _, st = sim.run(STOP, TS)
    sim.close()
    chain_step = st["wall_time"] / (st["steps"] * 2)
    print(f"  per FMU step: rdob1 {ours * 1e6:.2f} us, reference->controller chain {chain_step * 1e6:.2f} us, "
          f"fmpy.simulate_fmu(HinfController) {fmpy_step * 1e6:.2f} us "
          f"-> fmpy/ours = {fmpy_step / ours:.1f}x (rdob1), {fmpy_step / chain_step:.1f}x (chain)")


if __name__ == "__main__":
    main()
