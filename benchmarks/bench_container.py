"""Benchmark: fmpy's container FMU of the six native component FMUs against the loop FMU of the same topology.

Both in one run, in the C host that adds little (benchmarks/loop_fmu_timing.c): each 10 kHz cycle is one
fmi2DoStep of Ts and one fmi2GetReal of y (the container's plant.y), timed with CLOCK_MONOTONIC. The
container (fmpy.container_fmu, tests/fmpy_container.py) holds one inner FMU an instance, every junction a Sum
FMU, as `rdob export-ssp` wires them; its connections are passed in the direct-feedthrough order, in which it
computes `rdob run --native`'s bits (tests/test_container_peer.py), so both FMUs give the same y and the last
one is checked. Where valgrind is installed, the instructions a cycle as callgrind counts them in the same host
built -DUNTIMED (no clock read, nothing sorted): the difference of a run of 6000 cycles and one of 1000, over 5000,
so that instantiation and initialization drop out; a count that the machine's other load does not change. Beside
it, the wall time of fmusim (Reference-FMUs) running each FMU with y its only output.

    python benchmarks/bench_container.py [--topology rdob1] [--steps 100000] [--fmu-dir fmus]
"""
import re
import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

from fmpy import read_model_description

from components.packaging.native_build import fmi_include_dir
from orchestrator.cli import main as rdob
from orchestrator.experiment import Experiment

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
from fmpy_container import causal_order, container_fmu  # noqa: E402

FMUSIM = HERE.parent.parent / "shared" / "tools" / "fmusim.linux64"
TS = 1e-4
COUNTED = (1000, 6000)          # cycles of the two callgrind runs


def time_in_c_host(host, fmu, output, steps, folder):
    """(median, p99.99, max) [us] of the cycles, the last value of ``output``."""
    unzipped = folder / fmu.stem
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzipped)
    md = read_model_description(str(fmu))
    so = unzipped / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    vr = next(v.valueReference for v in md.modelVariables if v.name == output)
    proc = subprocess.run([str(host), str(so), md.guid, str(steps), str(vr)], capture_output=True, text=True,
                          check=True, env={**os.environ, "FMU_RESOURCES": (unzipped / "resources").as_uri()})
    first, last = proc.stdout.splitlines()[:2]
    fields = first.split()
    stats = {fields[i]: float(fields[i + 1]) for i in range(0, 8, 2)}
    return (stats["median_us"], stats["p9999_us"], stats["max_us"]), float(last.split()[1])


def instructions_per_cycle(host, fmu, output, folder):
    """The instructions callgrind counts a cycle of the -DUNTIMED host on ``fmu`` (already unzipped by
    time_in_c_host)."""
    unzipped = folder / fmu.stem
    md = read_model_description(str(fmu))
    so = unzipped / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    vr = next(v.valueReference for v in md.modelVariables if v.name == output)
    counts = []
    for cycles in COUNTED:
        proc = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={folder / 'callgrind.out'}",
                               str(host), str(so), md.guid, str(cycles), str(vr)], capture_output=True, text=True,
                              check=True, env={**os.environ, "FMU_RESOURCES": (unzipped / "resources").as_uri()})
        counts.append(int(re.search(r"refs:\s+([\d,]+)", proc.stderr).group(1).replace(",", "")))
    return (counts[1] - counts[0]) / (COUNTED[1] - COUNTED[0])


def time_in_fmusim(fmu, output, steps, folder):
    """The wall time [s] of fmusim running ``fmu`` for ``steps`` steps, recording ``output``."""
    start = time.perf_counter()
    subprocess.run([str(FMUSIM), "--interface-type", "cs", "--stop-time", repr(steps * TS), "--output-interval",
                    repr(TS), "--output-variable", output, "--output-file", str(folder / f"{fmu.stem}.csv"),
                    str(fmu)], check=True, capture_output=True)
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--topology", default="rdob1")
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--fmu-dir", default="fmus")
    parser.add_argument("--rounds", type=int, default=3, help="alternating runs of the two FMUs")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        loop = tmp / "loop.fmu"
        assert rdob(["export-fmu", "--topology", args.topology, "--out", str(loop), "--fmu-dir", args.fmu_dir,
                     "--this-platform"]) == 0
        exp = Experiment.of(args.topology, native=True, junctions=False, fmu_dir=args.fmu_dir)
        container = container_fmu(exp, tmp / "container.fmu", tmp / "build", causal_order(exp))
        host, untimed = tmp / "loop_fmu_timing", tmp / "loop_fmu_untimed"
        for out, flags in ((host, []), (untimed, ["-DUNTIMED"])):
            subprocess.run([shutil.which("cc") or "gcc", "-O2", *flags, "-I", str(fmi_include_dir()),
                            str(HERE / "loop_fmu_timing.c"), "-o", str(out), "-ldl"], check=True)
        print(f"{args.topology}, {args.steps} cycles of fmi2DoStep + fmi2GetReal(y) in a C host "
              f"(load average {os.getloadavg()[0]:.1f}), median / p99.99 / max [us]:")
        for r in range(args.rounds):                  # alternating: a change of the machine's load hits both
            c, c_y = time_in_c_host(host, container, "plant.y", args.steps, tmp)
            lp, l_y = time_in_c_host(host, loop, "y", args.steps, tmp)
            assert c_y == l_y, (c_y, l_y)
            print(f"  round {r + 1}: fmpy container FMU ({len(exp.setup.topology.blocks)} inner FMUs) "
                  f"{c[0]:.2f} / {c[1]:.1f} / {c[2]:.1f}, loop FMU {lp[0]:.2f} / {lp[1]:.1f} / {lp[2]:.1f}; "
                  f"container / loop FMU, median: {c[0] / lp[0]:.2f}")
        print(f"  both give the same y, the last {l_y!r}")
        if shutil.which("valgrind"):
            c_ir, l_ir = (instructions_per_cycle(untimed, f, o, tmp) for f, o in ((container, "plant.y"), (loop, "y")))
            print(f"instructions a cycle (callgrind): container {c_ir:.0f}, loop FMU {l_ir:.0f}; container / loop "
                  f"FMU {c_ir / l_ir:.2f}")
        if FMUSIM.exists():
            c_wall, l_wall = (time_in_fmusim(f, o, args.steps, tmp) for f, o in ((container, "plant.y"), (loop, "y")))
            print(f"fmusim, whole run with y recorded every step: container {c_wall:.2f} s, loop FMU "
                  f"{l_wall:.2f} s, ratio {c_wall / l_wall:.1f}")


if __name__ == "__main__":
    main()
