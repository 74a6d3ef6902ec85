"""Benchmark of a loop FMU (rdob export-fmu) in a C host that adds little (benchmarks/loop_fmu_timing.c): each
10 kHz cycle is one fmi2DoStep of Ts and one fmi2GetReal of the outputs, timed with CLOCK_MONOTONIC; the median,
the 99.99th percentile and the maximum of 100 000 cycles, against the 100 us a 10 kHz cycle has. Beside it, in
the same run, `rdob run --native`'s wall time per step of the same loop (the C executor over loaded FMUs).

    python benchmarks/bench_loop_fmu.py [--topology rdob1] [--steps 100000] [--fmu-dir fmus]
"""
import argparse
import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

from fmpy import read_model_description

from components.packaging.native_build import fmi_include_dir
from orchestrator.experiment import run
from orchestrator.cli import main as rdob

HERE = Path(__file__).resolve().parent


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--topology", default="rdob1")
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--fmu-dir", default="fmus")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmu = tmp / f"{args.topology}.fmu"
        assert rdob(["export-fmu", "--topology", args.topology, "--out", str(fmu), "--fmu-dir", args.fmu_dir]) == 0
        host = tmp / "loop_fmu_timing"
        subprocess.run([shutil.which("cc") or "gcc", "-O2", "-I", str(fmi_include_dir()),
                        str(HERE / "loop_fmu_timing.c"), "-o", str(host), "-ldl"], check=True)
        with zipfile.ZipFile(fmu) as z:
            z.extractall(tmp / "x")
        md = read_model_description(str(fmu))
        so = tmp / "x" / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
        vrs = [str(v.valueReference) for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
        proc = subprocess.run([str(host), str(so), md.guid, str(args.steps), *vrs], capture_output=True, text=True,
                              check=True)
        fields = proc.stdout.split()
        stats = {fields[i]: float(fields[i + 1]) for i in range(0, 8, 2)}
        result = run(args.topology, native=True, stop_time=args.steps * 1e-4, fmu_dir=args.fmu_dir, executor="c")
        per_step = result.status["wall_time"] / result.status["steps"] * 1e6
        print(f"{args.topology} loop FMU in a C host, {int(stats['cycles'])} cycles of fmi2DoStep + fmi2GetReal "
              f"({len(vrs)} outputs): median {stats['median_us']:.2f} us, p99.99 {stats['p9999_us']:.2f} us, "
              f"max {stats['max_us']:.2f} us, against the 100 us of a 10 kHz cycle "
              f"(load average {os.getloadavg()[0]:.1f})")
        print(f"rdob run --native (C executor over the loaded FMUs): {per_step:.2f} us a step, every signal "
              f"recorded; loop FMU median / that: {stats['median_us'] / per_step:.2f}")


if __name__ == "__main__":
    main()
