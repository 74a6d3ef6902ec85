"""Benchmark of the Model Exchange loop: `rdob run --native --interface me --topology rdob1`,
with the compiled loop (orchestrator/cosim/me_executor.c, the default) and the Python reference
loop (orchestrator/cosim/me_master.py, `--executor python`), each a new process as a user starts it.

The real-time factor is taken on the simulated time between a short and a long run, so that the
start-up (interpreter, imports, FMU loading, metrics of the short run) cancels:
RTF = (long - short) / (t_long - t_short). The compiled loop runs 0.5 s and 2.5 s; the Python loop,
about 60 times slower, 0.1 s and 0.3 s (a 2.5 s run takes a minute). The runs come in pairs, short
and long in alternating order so that a drift of the machine's load cancels, and each figure is the
median of --repeat pairs, with the ratio of the two loops' RTFs measured in this one run.

    python benchmarks/bench_me_loop.py [--fmu-dir fmus] [--repeat 3]
"""
import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TOPOLOGY = "rdob1"
LOOPS = {"compiled (default)": ((), 0.5, 2.5), "Python (--executor python)": (("--executor", "python"), 0.1, 0.3)}


def _seconds(fmu_dir, out, stop, options):
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", "--native", "--interface", "me",
                           "--topology", TOPOLOGY, "--fmu-dir", str(fmu_dir), "--out", str(out),
                           "--stop-time", repr(stop), *options], capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"bench_me_loop: rdob run failed: {proc.stderr.strip()}")
    return elapsed


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default="fmus", help="holds native/ (built by `rdob build --native` if missing)")
    parser.add_argument("--repeat", type=int, default=3, help="pairs of runs per loop (default 3)")
    args = parser.parse_args()
    native = Path(args.fmu_dir) / "native"
    if not native.is_dir():
        subprocess.run([sys.executable, "-m", "orchestrator.cli", "build", "--native", "--out", str(native)],
                       check=True, capture_output=True)
    print(f"load average at the start: {os.getloadavg()[0]:.2f}", flush=True)
    rtf = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, (options, short, long) in LOOPS.items():
            _seconds(args.fmu_dir, Path(tmp) / "warm", short, options)      # the library compiled, files cached
            differences = []
            for i in range(args.repeat):
                order = (short, long) if i % 2 == 0 else (long, short)
                times = {stop: _seconds(args.fmu_dir, Path(tmp) / f"{i}-{stop}", stop, options) for stop in order}
                differences.append(times[long] - times[short])
                print(f"  {label}: {short} s run {times[short]:.2f} s, {long} s run {times[long]:.2f} s", flush=True)
            rtf[label] = (long - short) / statistics.median(differences)
            print(f"{label}: RTF {rtf[label]:.3g} over the {long - short:g} s between a {short} s and a "
                  f"{long} s run (median of {args.repeat} pairs)", flush=True)
    (c, c_rtf), (py, py_rtf) = rtf.items()
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")
    print(f"compiled / Python: {c_rtf / py_rtf:.3g} times the real-time factor; target RTF >= 1: "
          f"{'met' if c_rtf >= 1.0 else 'NOT met'}")


if __name__ == "__main__":
    main()
