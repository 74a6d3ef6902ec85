"""Benchmark: `rdob run --topology rdob1 --stop-time 1` at 10 kHz, every signal recorded.

Reports, all measured in this one run (the machines are shared and noisy,
so read the ratios, not the absolute times):
  1. real-time factor of the rdob1 run after start-up (target >= 2),
  2. the orchestrator's own overhead beside the time inside FMI calls
     (a second run with every FMI call of the loop replaced by a no-op),
  3. the cost per FMU step beside fmpy's simulate_fmu driving one of the
     same FMUs (HinfController) over the same 1 s at 1e-4 s.
As published, RDOB-1 leaves the +-3500 V bound at 14 ms (README), which
would end the run there; the benchmark uses the documented setting under
which it runs (CgLp gamma = 0.9) so that a full second is simulated.

    python benchmarks/bench_rdob1.py [--fmu-dir fmus]
"""
import argparse
import subprocess
import sys
import time

import numpy as np
from fmpy import simulate_fmu

import orchestrator.master as master
from orchestrator.run import ensure_fmus, experiment_overrides
from orchestrator.topologies import Block, Topology, TOPOLOGIES

SETTINGS = {"cglp": {"gamma": 0.9}}
STOP, TS = 1.0, 1e-4


def stub_run(paths):
    """rdob1 with every FMI call of the 10 kHz loop replaced by a no-op: the
    orchestrator's own time per step (plus a Python call per FMI call)."""
    def noop(*args):
        return 0

    saved = master._raw_function
    master._raw_function = lambda dll, name: noop
    try:
        sim = master.CoSimulation(TOPOLOGIES["rdob1"](), paths, overrides=_overrides("rdob1"))
        _, status = sim.run(STOP, TS)
        sim.close()
    finally:
        master._raw_function = saved
    return status["wall_time"], status["steps"]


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

    # 2. overhead split: the same loop with no-op FMI calls
    own, own_steps = stub_run(paths)
    per_step, own_per_step = wall / steps * 1e6, own / own_steps * 1e6
    print(f"  per step {per_step:.1f} us = {per_step - own_per_step:.1f} us inside FMI calls "
          f"({100 * (1 - own_per_step / per_step):.0f} %) + {own_per_step:.1f} us orchestrator "
          f"({100 * own_per_step / per_step:.0f} %; measured with every FMI call replaced by a no-op)")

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
