"""Benchmark of the `rdob` command's start-up, and of the whole `rdob run`: rdob1-gamma0.9 at 10 kHz, every signal
recorded, as a user starts it (a new process each time: imports, FMU checks, loop,
metrics, output files).

The real-time factor is taken on the 2 s between a 1 s and a 3 s run, so that the
start-up (interpreter, imports, loading the FMUs, about 0.5 s) cancels:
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

First, the start-up: the wall time of `rdob --help` and of a 10 ms native run
(`rdob run --native --topology hinf --stop-time 0.01`), medians of 5 processes, against
their targets of 0.3 s and 0.6 s, with `python -c pass` and `python -c "import numpy"` as
the floor under them (numpy with one OpenBLAS thread, as rdob sets it), the four taken in
turn in each round so that a change of the machine's load touches all of them alike. The
package's modules are compiled to bytecode first, as an install leaves them (an editable
checkout run with PYTHONDONTWRITEBYTECODE would compile every module at every start).

    python benchmarks/bench_command.py [--repeat 15] [--out benchmarks/out/command] [--part startup|rtf|all]
"""
import argparse
import compileall
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

RUN = "rdob1-gamma0.9"
SETUPS = {"native, parquet": ["--native", "--format", "parquet"], "native, csv": ["--native"],
          "pythonfmu, csv": []}
ROOT = Path(__file__).resolve().parent.parent
RDOB = str(Path(sys.executable).parent / "rdob")      # the console script of this interpreter's install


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


def startup_commands(out):
    """{name: (argv, target [s] or None)} of the start-up table."""
    return {"python -c pass": ([sys.executable, "-c", "pass"], None),
            "python -c 'import numpy'": ([sys.executable, "-c", "import numpy"], None),
            "rdob --help": ([RDOB, "--help"], 0.3),
            "rdob run --native, 10 ms": ([RDOB, "run", "--native", "--topology", "hinf", "--stop-time", "0.01",
                                          "--out", out], 0.6)}


def timed(argv, env):
    """(wall time, CPU time: user + system) [s] of one process of ``argv``."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status):
        raise SystemExit(f"{' '.join(argv)} failed")
    return wall, usage.ru_utime + usage.ru_stime


def startup(out, rounds=5):
    """Median wall and CPU times [s] of each start-up command over ``rounds`` rounds, printed against the
    targets (which are of the wall time; the CPU time scatters less on a loaded machine)."""
    for package in ("orchestrator", "components"):
        compileall.compile_dir(ROOT / package, quiet=1)
    commands = startup_commands(out)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    for argv, _ in commands.values():                  # builds what is missing, warms the file cache
        timed(argv, env)
    times = {name: [] for name in commands}
    for _ in range(rounds):
        for name, (argv, _) in commands.items():
            times[name].append(timed(argv, env))
    print(f"start-up, median of {rounds} processes [min, max]: wall time, and CPU time (user + system)")
    medians = {}
    for name, (_, target) in commands.items():
        wall, cpu = (sorted(column) for column in zip(*times[name]))
        medians[name] = statistics.median(wall), statistics.median(cpu)
        met = target is not None and medians[name][0] <= target
        verdict = "" if target is None else f"  target {target:.1f} s: {'met' if met else 'MISSED'}"
        print(f"  {name:<28} wall {1e3 * medians[name][0]:7.1f} ms [{1e3 * wall[0]:6.1f}, {1e3 * wall[-1]:6.1f}]"
              f"   CPU {1e3 * medians[name][1]:7.1f} ms [{1e3 * cpu[0]:6.1f}, {1e3 * cpu[-1]:6.1f}]{verdict}")
    return medians


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--out", default="benchmarks/out/command")
    parser.add_argument("--part", default="all", choices=("startup", "rtf", "all"),
                        help="the start-up table, the RTF table, or both (default)")
    args = parser.parse_args()
    if args.part != "rtf":
        startup(args.out)
    if args.part == "startup":
        return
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
