"""Benchmark: `rdob run --topology rdob1-gamma0.9 --stop-time 1` at 10 kHz, every
signal recorded, on the pythonfmu FMUs and on the native (C) FMUs, in one run.

Reports, all measured in this one run (the machines are shared and noisy,
so read the ratios, not the absolute times), for each FMU kind:
  1. the real-time factor of the loop after start-up, and of the whole
     `rdob run` process, start-up and CSV included;
  2. the split of a step into the time inside FMI calls and the
     orchestrator's own time (a second run with every FMI call of the loop
     replaced by a no-op), and from it the cost of one FMI call;
then the native/pythonfmu ratios, and (pythonfmu kind) the cost per FMU
step beside fmpy's simulate_fmu driving the same HinfController FMU.
RDOB-1 runs with partial reset (gamma = 0.9), the variant the README
compares; as published it runs too (status ok), with more resets.

    python benchmarks/bench_rdob1.py [--fmu-dir fmus]
"""
import argparse
import subprocess
import sys
import time

import numpy as np
from fmpy import simulate_fmu

import orchestrator.cosim.master as master
from orchestrator.experiment import DEFAULTS, ensure_fmus, experiment_overrides, resolve
from orchestrator.topologies import Block, Topology

RUN = "rdob1-gamma0.9"
STOP, TS = 1.0, DEFAULTS["step"]


def _loop(paths, noop=False):
    """(loop wall time [s], steps, FMI calls per step) of RUN in the Python loop (the
    compiled one: benchmarks/bench_executor.py); with ``noop`` every FMI call of the
    10 kHz loop is a no-op (the orchestrator's own time)."""
    calls = [0]

    def counted(dll, name, real=master._raw_function):
        function = real(dll, name)

        def call(*args):
            calls[0] += 1
            return 0 if noop else function(*args)
        return call
    topo, extra = resolve(RUN)
    params = experiment_overrides(topo, DEFAULTS["ref_freq"], DEFAULTS["ref_amp"], DEFAULTS["noise"],
                                  DEFAULTS["hysteresis"], DEFAULTS["seed"], extra)
    sim = master.CoSimulation(topo, paths, overrides=params)
    saved = master._raw_function
    if noop:
        master._raw_function = counted
    try:
        _, status = sim.run(STOP, TS, executor="python")
    finally:
        master._raw_function = saved
        sim.close()
    return status["wall_time"], status["steps"], calls[0] / status["steps"] if noop else None


def _cli(fmu_dir, native):
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", "--topology", RUN, "--stop-time", str(STOP),
                    "--fmu-dir", fmu_dir, "--out", "benchmarks/out"] + (["--native"] if native else []),
                   check=True, capture_output=True)
    return time.perf_counter() - t0


def measure(fmu_dir, native):
    paths = ensure_fmus(fmu_dir, native)
    wall, steps, _ = _loop(paths)
    own, own_steps, calls = _loop(paths, noop=True)
    per_step, own_per_step = wall / steps * 1e6, own / own_steps * 1e6
    return {"rtf": STOP / wall, "cli_rtf": STOP / _cli(fmu_dir, native), "per_step_us": per_step,
            "fmi_us": per_step - own_per_step, "own_us": own_per_step, "calls": calls,
            "per_call_us": (per_step - own_per_step) / calls, "paths": paths, "wall": wall, "steps": steps}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default="fmus")
    args = parser.parse_args()
    kinds = {"pythonfmu": measure(args.fmu_dir, False), "native": measure(args.fmu_dir, True)}
    print(f"{RUN}, {STOP:g} s at {1 / TS:.0f} Hz, every signal recorded:")
    print(f"  {'kind':<10} {'loop RTF':>8} {'rdob run RTF':>12} {'step [us]':>9} {'in FMI [us]':>11} "
          f"{'own [us]':>8} {'calls/step':>10} {'per call [us]':>13}")
    for kind, m in kinds.items():
        print(f"  {kind:<10} {m['rtf']:8.2f} {m['cli_rtf']:12.2f} {m['per_step_us']:9.1f} {m['fmi_us']:11.1f} "
              f"{m['own_us']:8.1f} {m['calls']:10.0f} {m['per_call_us']:13.2f}")
    p, n = kinds["pythonfmu"], kinds["native"]
    print(f"  native / pythonfmu: loop {n['rtf'] / p['rtf']:.2f}x faster, whole command "
          f"{n['cli_rtf'] / p['cli_rtf']:.2f}x, per FMI call {p['per_call_us'] / n['per_call_us']:.1f}x cheaper")

    # per FMU step, ours vs fmpy.simulate_fmu on the same (pythonfmu) FMU
    n_fmus = len([b for b in resolve(RUN)[0].blocks.values() if b.model != "Sum"])
    ours = p["wall"] / (p["steps"] * n_fmus)
    t = np.arange(0, STOP + TS / 2, TS)
    signal = np.array(list(zip(t, 1e-3 * np.sin(2 * np.pi * 30 * t))), dtype=[("time", float), ("u", float)])
    t0 = time.perf_counter()
    simulate_fmu(str(p["paths"]["HinfController"]), stop_time=STOP, output_interval=TS, input=signal,
                 output=["y"], validate=False)
    fmpy_step = (time.perf_counter() - t0) / len(t)
    chain = Topology("chain", "reference -> controller", {"reference": Block("Reference"),
                     "controller": Block("HinfController")}, (("reference.y", "controller.u"),),
                     {"u": "controller.y"})
    sim = master.CoSimulation(chain, p["paths"])
    _, st = sim.run(STOP, TS, executor="python")
    sim.close()
    chain_step = st["wall_time"] / (st["steps"] * 2)
    print(f"  per FMU step (pythonfmu): rdob1 {ours * 1e6:.2f} us, reference->controller chain "
          f"{chain_step * 1e6:.2f} us, fmpy.simulate_fmu(HinfController) {fmpy_step * 1e6:.2f} us "
          f"-> fmpy/ours = {fmpy_step / ours:.1f}x (rdob1), {fmpy_step / chain_step:.1f}x (chain)")


if __name__ == "__main__":
    main()
