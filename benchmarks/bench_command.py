"""Benchmark of the whole `rdob run` command: rdob1-gamma0.9 at 10 kHz, every signal
recorded, as a user starts it (a new process each time: imports, FMU checks, loop,
metrics, output files).

The real-time factor is taken on the 2 s between a 1 s and a 3 s run, so that the
start-up (interpreter, imports, loading the FMUs) cancels: RTF = 2 s / (t_3s - t_1s),
with t the median wall time of --repeat runs of each, 1 s and 3 s runs interleaved
(the machines are shared and noisy), and the same from the processes' CPU time (user +
system, from wait4), which other jobs on the machine disturb less. Three set-ups: native FMUs with Parquet output,
native with CSV (the default format) and pythonfmu FMUs with CSV. When the 2 s cost
less than the runs' scatter (native FMUs), the medians can even come out in the wrong
order ("inf"); the RTF on the 10 s between a 1 s and an 11 s run (native, Parquet) is
printed too, for a resolved figure.

    python benchmarks/bench_command.py [--repeat 7] [--out benchmarks/out/command]
"""
import argparse
import os
import statistics
import subprocess
import sys
import time

RUN = "rdob1-gamma0.9"
SETUPS = {"native, parquet": ["--native", "--format", "parquet"], "native, csv": ["--native"],
          "pythonfmu, csv": []}


def measure(stop, options, out):
    """(wall time, CPU time) [s] of one `rdob run`."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", "--topology", RUN,
                             "--stop-time", str(stop), "--out", out, *options],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"rdob run {' '.join(options)} --stop-time {stop} exited {proc.returncode}")
    return time.perf_counter() - t0, usage.ru_utime + usage.ru_stime


def rtf(t1, t3, span=2.0):
    return span / (t3 - t1) if t3 > t1 else float("inf")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--out", default="benchmarks/out/command")
    args = parser.parse_args()
    for options in SETUPS.values():      # builds what is missing, warms the file cache
        measure(1, options, args.out)
    times = {name: {1: [], 3: []} for name in SETUPS}
    for _ in range(args.repeat):
        for name, options in SETUPS.items():
            for stop in (1, 3):
                times[name][stop].append(measure(stop, options, args.out))
    print(f"`rdob run --topology {RUN}`, whole command, medians of {args.repeat} interleaved runs:")
    print(f"  {'set-up':<16} {'1 s run [s]':>11} {'3 s run [s]':>11} {'RTF, wall':>9} "
          f"{'1 s CPU [s]':>11} {'3 s CPU [s]':>11} {'RTF, CPU':>8}")
    for name, t in times.items():
        (w1, c1), (w3, c3) = ([statistics.median(x) for x in zip(*t[stop])] for stop in (1, 3))
        print(f"  {name:<16} {w1:11.3f} {w3:11.3f} {rtf(w1, w3):9.1f} {c1:11.3f} {c3:11.3f} {rtf(c1, c3):8.1f}")
    options = SETUPS["native, parquet"]
    pairs = [(measure(1, options, args.out), measure(11, options, args.out)) for _ in range(args.repeat)]
    (w1, c1), (w11, c11) = ([statistics.median(x) for x in zip(*runs)] for runs in zip(*pairs))
    print(f"  native, parquet: 1 s run {w1:.3f} s, 11 s run {w11:.3f} s: RTF on the 10 s between "
          f"{rtf(w1, w11, 10.0):.1f} (wall), {rtf(c1, c11, 10.0):.1f} (CPU)")


if __name__ == "__main__":
    main()
