"""Benchmark of `rdob report`: the whole command, and where its time goes.

Each configuration runs the report in a new process, ``--repeat`` times, interleaved (so a
change of the machine's load falls on all of them alike). Per configuration: the median wall
time and the median CPU time (user + system of the process and its children: the report's second
process included), and their ratio to the first configuration measured. Configurations:

* ``baseline``: ``python -m orchestrator.cli report`` in another checkout (``--baseline DIR``,
  e.g. a worktree of an earlier commit), with its own defaults;
* ``pythonfmu-serial``: this code, the pythonfmu FMUs, one process;
* ``native-serial``: this code, the native FMUs, one process;
* ``native-2``: the same with the frequency-domain sections in a second process;
* ``default``: ``rdob report`` as a user runs it (native FMUs, a second process when a core is
  free: orchestrator.report.free_cores).

Then, with ``--breakdown``, one native serial run in this process gives the CPU and wall time
of each section and the part of it spent drawing and writing its figures. Every run's
summary.json is compared with the first one's (all keys but report_seconds): they must be equal.

    python benchmarks/bench_report.py [--repeat 3] [--configs default,native-serial] [--baseline DIR]
                                      [--fmu-dir fmus] [--breakdown]
"""
import argparse
import importlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUILD = "import sys; from orchestrator.report import build; build(sys.argv[1], sys.argv[2], native={}, processes={})"
CONFIGS = {
    "pythonfmu-serial": ("-c", BUILD.format(False, 1)),
    "native-serial": ("-c", BUILD.format(True, 1)),
    "native-2": ("-c", BUILD.format(True, 2)),
    "default": ("-m", "orchestrator.cli", "report", "--out", "{out}", "--fmu-dir", "{fmus}"),
}


def command(config, out, fmus):
    """(argv, cwd) of one report run."""
    if config == "baseline":
        return [sys.executable, "-m", "orchestrator.cli", "report", "--out", out, "--fmu-dir", fmus], ARGS.baseline
    argv = [a.format(out=out, fmus=fmus) for a in CONFIGS[config]]
    if argv[0] == "-c":
        argv += [out, fmus]
    return [sys.executable] + argv, str(ROOT)


def timed_run(config, out, fmus):
    """(wall, CPU) seconds of one report in a new process."""
    argv, cwd = command(config, out, fmus)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": cwd})
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode:
        sys.exit(f"bench_report: {config} failed: {proc.stderr.strip().splitlines()[-1:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def summary_of(out):
    summary = json.loads((Path(out) / "summary.json").read_text())
    summary.pop("report_seconds")
    return summary


def breakdown(fmus):
    """{section: (CPU s, wall s, figures CPU s)} of one native serial report in this process."""
    from orchestrator.report import SECTIONS, build, common
    spent = {"figures": 0.0}
    save = common.save

    def timed_save(*args, **kwargs):
        start = time.process_time()
        try:
            return save(*args, **kwargs)
        finally:
            spent["figures"] += time.process_time() - start
    common.save = timed_save
    for _, _, module, _ in SECTIONS:
        mod = importlib.import_module(f"orchestrator.report.{module}")
        if hasattr(mod, "save"):
            mod.save = timed_save
    marks = []

    def progress(i, n, name):
        marks.append((name, time.process_time(), time.perf_counter(), spent["figures"]))
    with tempfile.TemporaryDirectory() as out:
        build(out, fmus, progress=progress, native=True, processes=1)
    return {a[0]: (b[1] - a[1], b[2] - a[2], b[3] - a[3]) for a, b in zip(marks, marks[1:])}


def main():
    configs = (["baseline"] if ARGS.baseline else []) + ARGS.configs.split(",")
    times = {c: [] for c in configs}
    reference = None
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(ARGS.repeat):
            for config in configs:
                out = os.path.join(tmp, f"{config}-{k}")
                times[config].append(timed_run(config, out, str(Path(ARGS.fmu_dir).resolve())))
                summary = summary_of(out)
                reference = reference or summary
                if summary != reference:
                    sys.exit(f"bench_report: {config}'s summary.json differs from {configs[0]}'s")
    load = os.getloadavg()[0]
    print(f"rdob report, {ARGS.repeat} runs each, interleaved; load average {load:.1f} at the end; every "
          "summary.json equal but for report_seconds")
    print(f"| configuration | wall [s], median [min, max] | CPU [s], median | wall / {configs[0]} "
          f"| CPU / {configs[0]} |")
    print("|---|---|---|---|---|")
    first = [statistics.median(x) for x in zip(*times[configs[0]])]
    for config in configs:
        wall, cpu = (statistics.median(x) for x in zip(*times[config]))
        walls = [w for w, _ in times[config]]
        print(f"| {config} | {wall:.1f} [{min(walls):.1f}, {max(walls):.1f}] | {cpu:.1f} | "
              f"{wall / first[0]:.2f} | {cpu / first[1]:.2f} |")
    if ARGS.breakdown:
        print("\n| section (native, one process) | CPU [s] | of which figures [s] | wall [s] |\n|---|---|---|---|")
        for name, (cpu, wall, figures) in breakdown(ARGS.fmu_dir).items():
            print(f"| {name} | {cpu:.2f} | {figures:.2f} | {wall:.2f} |")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--configs", default="pythonfmu-serial,native-serial,default",
                        help="comma-separated, of " + ", ".join(CONFIGS))
    parser.add_argument("--baseline", default=None, help="another checkout to run first (its own defaults)")
    parser.add_argument("--fmu-dir", default="fmus")
    parser.add_argument("--breakdown", action="store_true")
    ARGS = parser.parse_args()
    main()
