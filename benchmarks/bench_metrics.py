"""Benchmark of a 0.5 s point's error metrics: the harmonic fit, the periodogram, the CPSD rows and the error
energies together (results.spectral_analysis, every metric), target <= 2 ms.

rdob1, 0.5 s at 10 kHz, native FMUs: one run gives e, then spectral_analysis of it is timed --calls times
after a warm-up (the fit's normal matrix is cached per window, as in a sweep), in wall and CPU time; the
medians of --rounds rounds are printed. Each tree runs in its own process (PYTHONPATH): this one and,
with --before PATH, another checkout (e.g. main in a temporary git worktree), in alternation, each also
with MALLOC_TRIM_THRESHOLD_=65536, the value Dask's nannies give their workers by default.

    python benchmarks/bench_metrics.py [--rounds 5] [--calls 200] [--before /tmp/main] [--fmu-dir fmus]
"""
import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROBE = """
import sys, time
from orchestrator import run
from orchestrator.observer.results import spectral_analysis
r = run("rdob1", stop_time=0.5, native=True, fmu_dir=sys.argv[1])
t, e = r.signals["time"], r.signals["e"]
for _ in range(5):
    spectral_analysis(t, e, 1e-4, 30.0)
w, c = time.perf_counter(), time.process_time()
for _ in range(int(sys.argv[2])):
    spectral_analysis(t, e, 1e-4, 30.0)
print((time.perf_counter() - w) / int(sys.argv[2]), (time.process_time() - c) / int(sys.argv[2]))
"""


def one_round(tree, trimmed, fmu_dir, calls):
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    env["PYTHONPATH"] = str(tree)
    if trimmed:
        env["MALLOC_TRIM_THRESHOLD_"] = "65536"
    proc = subprocess.run([sys.executable, "-c", PROBE, str(fmu_dir), str(calls)], env=env, cwd=tree,
                          capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"{tree}: {proc.stderr}")
    wall, cpu = map(float, proc.stdout.split())
    return wall, cpu


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--calls", type=int, default=200)
    parser.add_argument("--before", default=None)
    parser.add_argument("--fmu-dir", default=str(ROOT / "fmus"))
    args = parser.parse_args()
    trees = {"this tree": ROOT} | ({"before": Path(args.before).resolve()} if args.before else {})
    cases = [(name, tree, trimmed) for name, tree in trees.items() for trimmed in (False, True)]
    print(f"every error metric of a 0.5 s rdob1 point (spectral_analysis), medians of {args.rounds} rounds of "
          f"{args.calls} calls; load average {os.getloadavg()[0]:.1f}")
    times = {case[:1] + case[2:]: [] for case in cases}
    for k in range(args.rounds):
        for name, tree, trimmed in (cases if k % 2 == 0 else cases[::-1]):
            times[name, trimmed].append(one_round(tree, trimmed, args.fmu_dir, args.calls))
    print(f"{'code':10s} {'MALLOC_TRIM_THRESHOLD_':>23s} {'wall [ms]':>22s} {'CPU [ms]':>22s}")
    for (name, trimmed), runs in times.items():
        wall, cpu = [1e3 * w for w, _ in runs], [1e3 * c for _, c in runs]
        print(f"{name:10s} {'65536' if trimmed else 'unset':>23s} "
              f"{statistics.median(wall):8.3f} [{min(wall):.3f}, {max(wall):.3f}] "
              f"{statistics.median(cpu):8.3f} [{min(cpu):.3f}, {max(cpu):.3f}]")
    print(f"load average now {os.getloadavg()[0]:.1f}; target 2 ms")


if __name__ == "__main__":
    main()
