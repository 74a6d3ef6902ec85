"""Benchmark of a long `rdob run`: rdob1-gamma0.9, 100 s at 10 kHz, native FMUs, Parquet, every signal recorded,
as a user starts it (a new process each time), target RTF >= 150.

Each run is a new process that times the CLI's main() (everything `rdob run` does: FMU checks and loading,
the loop, the metrics, the files; not the interpreter's start and the imports), in wall time and in CPU
time (time.process_time: on a shared machine the wall time also counts the moments the process waited for
a core). Printed per tree: the run's own real-time factor (real_time_factor of its JSON: the simulated time
over the loop's wall time), the whole command's wall and CPU time (interpreter and imports included), main()'s
wall and CPU time and 100 s / main()'s CPU time. With --before PATH (a checkout of another version, e.g. main in a
temporary git worktree), the runs alternate between this tree and that one (PYTHONPATH), so that both see
the same load; the medians and ranges of both are printed side by side, with their ratio. Also the
stages of one run of this tree, from a profile of main() (--profile).

Each tree runs on its own FMUs (its fmus/ folder, or --fmu-dir): the builder's sources are part of the FMUs'
digest, so two trees sharing one folder would rebuild the FMUs at every turn.

    python benchmarks/bench_long_run.py [--repeat 5] [--stop-time 100] [--before /tmp/main] [--fmu-dir fmus]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DRIVER = ("import sys, time\n"
          "from orchestrator.cli import main\n"
          "t0, c0 = time.perf_counter(), time.process_time()\n"
          "code = main(sys.argv[1:])\n"
          "print(f'main {time.perf_counter() - t0!r} {time.process_time() - c0!r}', file=sys.stderr)\n"
          "sys.exit(code)\n")


def one_run(tree, stop, fmu_dir):
    """{main_wall, main_cpu, rtf, command_wall, command_cpu} of `rdob run` in a new process running the code of
    ``tree``: main()'s wall and CPU time [s], the real_time_factor of the run's JSON (the simulated time over the
    loop's wall time, the file's rows written during it), and the whole command's wall and CPU time (the
    interpreter's start and the imports included)."""
    with tempfile.TemporaryDirectory() as out:
        env = {**os.environ, "PYTHONPATH": str(tree)}
        before, start = os.times(), time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", DRIVER, "run", "--native", "--format", "parquet",
                               "--topology", "rdob1-gamma0.9", "--stop-time", str(stop), "--out", out,
                               "--fmu-dir", str(fmu_dir or tree / "fmus")],
                              env=env, cwd=tree, capture_output=True, text=True)
        command_wall, after = time.perf_counter() - start, os.times()
        if proc.returncode:
            raise SystemExit(f"rdob run in {tree} failed:\n{proc.stderr}")
        record = json.loads(next(Path(out).glob("*.json")).read_text())
    _, wall, cpu = proc.stderr.rstrip().rsplit("\n", 1)[-1].split()
    return {"main_wall": float(wall), "main_cpu": float(cpu), "rtf": record["real_time_factor"],
            "command_wall": command_wall,
            "command_cpu": after.children_user + after.children_system - before.children_user - before.children_system}


def summary(values):
    digits = 1 if statistics.median(values) >= 10 else 3
    return f"{statistics.median(values):.{digits}f} [{min(values):.{digits}f}, {max(values):.{digits}f}]"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--stop-time", type=float, default=100.0)
    parser.add_argument("--before", default=None, help="another checkout, run alternately with this one")
    parser.add_argument("--fmu-dir", default=None, help="the FMUs of every tree (default: each tree's fmus/)")
    parser.add_argument("--profile", action="store_true", help="the stages of one run of this tree")
    args = parser.parse_args()
    trees = {"this tree": ROOT} | ({"before": Path(args.before).resolve()} if args.before else {})
    print(f"rdob run --native --format parquet --topology rdob1-gamma0.9 --stop-time {args.stop_time:g}; "
          f"load average {os.getloadavg()[0]:.1f}")
    for tree in trees.values():
        one_run(tree, 0.2, args.fmu_dir)                              # the FMUs built, the caches warm
    times = {name: [] for name in trees}
    loads = [os.getloadavg()[0]]
    for k in range(args.repeat):
        for name, tree in (trees.items() if k % 2 == 0 else reversed(trees.items())):
            times[name].append(one_run(tree, args.stop_time, args.fmu_dir))
        loads.append(os.getloadavg()[0])
    print(f"load average {min(loads):.1f}-{max(loads):.1f} over the runs; medians [range]")
    print(f"{'code':10s} {'run RTF (its JSON)':>24s} {'command wall [s]':>24s} {'command CPU [s]':>24s} "
          f"{'main() wall [s]':>24s} {'main() CPU [s]':>24s} {'RTF by main() CPU':>18s}")
    for name, runs in times.items():
        column = {key: [r[key] for r in runs] for key in runs[0]}
        print(f"{name:10s} {summary(column['rtf']):>24s} {summary(column['command_wall']):>24s} "
              f"{summary(column['command_cpu']):>24s} {summary(column['main_wall']):>24s} "
              f"{summary(column['main_cpu']):>24s} {args.stop_time / statistics.median(column['main_cpu']):18.1f}")
    if args.before:
        def ratio(key):
            return (statistics.median(r[key] for r in times["before"])
                    / statistics.median(r[key] for r in times["this tree"]))
        print(f"before / this tree: run RTF {1 / ratio('rtf'):.2f}x (this tree's over before's), command wall "
              f"{ratio('command_wall'):.2f}x, command CPU {ratio('command_cpu'):.2f}x, main() CPU "
              f"{ratio('main_cpu'):.2f}x (before's over this tree's); load average now {os.getloadavg()[0]:.1f}")
    if args.profile:
        profile(args.stop_time, args.fmu_dir or ROOT / "fmus")


def profile(stop, fmu_dir):
    """The largest stages of main() by cumulative time, one run in this process."""
    import cProfile
    import pstats

    from orchestrator.cli import main as cli
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        cProfile.runctx("cli(['run', '--native', '--format', 'parquet', '--topology', 'rdob1-gamma0.9', "
                        f"'--stop-time', '{stop}', '--out', out, '--fmu-dir', fmu_dir])",
                        globals(), {"cli": cli, "out": out, "fmu_dir": str(fmu_dir)}, str(Path(out) / "prof"))
        print(f"profiled run: {time.perf_counter() - start:.2f} s")
        pstats.Stats(str(Path(out) / "prof")).sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    main()
