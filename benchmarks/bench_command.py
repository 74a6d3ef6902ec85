"""Benchmark of the whole `rdob run` command: rdob1-gamma0.9 at 10 kHz, every signal
recorded, as a user starts it (a new process each time: imports, FMU checks, loop,
metrics, output files).

The real-time factor is taken on the 2 s between a 1 s and a 3 s run, so that the
start-up (interpreter, imports, loading the FMUs, about 1.2-1.4 s) cancels:
RTF = 2 s / (t_3s - t_1s). The runs come in pairs, a 1 s and a 3 s run one after the
other (in alternating order, so that a drift of the machine's load cancels), and the
figure is the median of the pairs' differences, with a distribution-free 90 %
confidence interval for that median (order statistics of the binomial): the machines
are shared and noisy, and with native FMUs the 2 s cost less than the scatter of one
start-up, so a single pair proves nothing. Three times of each run: the process's wall
time; the wall time of the CLI's main() in it (everything `rdob run` does: FMU checks
and loading, the loop, metrics, files; only the interpreter's start and the imports
before main() are left out, which are the same for both runs and scatter most); and the
process's CPU time (user + system, from wait4). Three set-ups:
native FMUs with Parquet output, native with CSV (the default format) and pythonfmu
FMUs with CSV; then native with Parquet on the 10 s between a 1 s and an 11 s run.

    python benchmarks/bench_command.py [--repeat 15] [--out benchmarks/out/command]
"""
import argparse
import math
import os
import statistics
import subprocess
import sys
import time

RUN = "rdob1-gamma0.9"
SETUPS = {"native, parquet": ["--native", "--format", "parquet"], "native, csv": ["--native"],
          "pythonfmu, csv": []}


# `rdob` as its console script starts it, timing main() itself: the imports before it
# cost the same in a 1 s and a 3 s run, and their scatter is most of a process's
DRIVER = ("import sys, time\n"
          "from orchestrator.cli import main\n"
          "t0 = time.perf_counter()\n"
          "code = main(sys.argv[1:])\n"
          "print(f'main() took {time.perf_counter() - t0!r} s', file=sys.stderr)\n"
          "sys.exit(code)\n")


def measure(stop, options, out):
    """(wall time of the process, of main() in it, CPU time of the process) [s] of one `rdob run`."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", DRIVER, "run", "--topology", RUN,
                             "--stop-time", str(stop), "--out", out, *options],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status):
        raise SystemExit(f"rdob run {' '.join(options)} --stop-time {stop} failed:\n{err}")
    main_time = float(err.rstrip().rsplit("\n", 1)[-1].split()[2])
    return wall, main_time, usage.ru_utime + usage.ru_stime


def rtf(dt, span):
    return span / dt if dt > 0 else float("inf")


def median_interval(values, level=0.90):
    """(median, low, high): a distribution-free confidence interval for the median,
    [x_(k), x_(n+1-k)] with the largest k whose binomial tail keeps the level."""
    x, n = sorted(values), len(values)
    k = 0
    while k + 1 <= n // 2 and 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n <= 1 - level:
        k += 1
    return statistics.median(x), x[max(k - 1, 0)], x[n - max(k, 1)]


def differences(options, stops, repeat, out):
    """Per pair: each of measure()'s times of the long run minus the short one."""
    diffs = []
    for i in range(repeat):
        order = stops if i % 2 == 0 else stops[::-1]
        got = {stop: measure(stop, options, out) for stop in order}
        diffs.append(tuple(b - a for a, b in zip(got[stops[0]], got[stops[1]])))
    return diffs


def report(name, diffs, span):
    cells = []
    for column in zip(*diffs):
        mid, low, high = median_interval(column)
        cells.append(f"{1e3 * mid:7.1f} ms [{1e3 * low:6.1f}, {1e3 * high:6.1f}] "
                     f"RTF {rtf(mid, span):6.1f} [{rtf(high, span):6.1f}, {rtf(low, span):6.1f}]")
    print(f"  {name:<24} " + "   ".join(cells))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--out", default="benchmarks/out/command")
    args = parser.parse_args()
    for options in SETUPS.values():      # builds what is missing, warms the file cache
        measure(1, options, args.out)
    print(f"`rdob run --topology {RUN}`, whole command: the extra time of the longer run, median of "
          f"{args.repeat} pairs [90 % interval], and RTF = span / that [its interval]")
    print(f"  {'set-up':<24} " + "   ".join(f"{c:^52}" for c in ("process, wall", "main(), wall",
                                                                  "process, CPU (user + system)")))
    for name, options in SETUPS.items():
        report(f"{name}, 1->3 s", differences(options, (1, 3), args.repeat, args.out), 2.0)
    report("native, parquet, 1->11 s", differences(SETUPS["native, parquet"], (1, 11), args.repeat, args.out), 10.0)


if __name__ == "__main__":
    main()
