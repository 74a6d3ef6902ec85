"""Points per second of `rdob sweep` on the local cluster: 40- and 400-point sweeps, and their difference.

rdob1, 0.5 s points, native FMUs, the points drawn at random (cglp.gamma in [0, 0.9],
``[random] n = N``), a LocalCluster of one worker per core, each sweep a new process (as `rdob sweep`
starts) into a fresh temporary folder (nothing resumed). Two specs in the same run: one naming two
metrics (rms_error_nm, error_energy_above_200hz_nm2) and one naming none (every metric: the harmonic
fit, the periodogram, 166 harmonics' columns), targets >= 100 and >= 200 points/s. Prints, per sweep,
the whole command's time, the points' time (first submission to last result, from sweep.json) and the
cluster's start-up; then the rate over the difference of the two sweeps, (400 - 40) / (T400 - T40),
in which start-up and the tables' fixed cost cancel: the sweep's steady rate, and the CPU time per
point over the difference (all processes: the client, the scheduler, the workers), which the load of a
shared machine moves less than the wall time, and its part while the points run in the client's main thread
(the journal, the progress), its event loop (the client's and the local scheduler's messages) and the
workers (psutil). With --repeat N the pairs are run N times, in turn
for every spec (and tree), and the medians and ranges printed, with the load average.
With --before PATH (another checkout, e.g. main in a temporary git worktree) every sweep is also run
with that code (PYTHONPATH), alternating with this tree's, so that both see the same load, and the
ratios of the medians are printed.

--random N runs one N-point sweep instead and prints its wall time and the peak resident
memory of the process tree (the sweep's process, with the local scheduler, and the workers),
sampled every 0.1 s (printed for the pair's sweeps too). --profile N runs N points in this
process, one orchestrator.run each, and prints where a point's time goes. --worker N runs a worker's
part alone: N points of the every-metric spec in tasks of 25 (runner.run_points, as a worker runs them) in a
new process, the CPU time per point of each task after a first one (the minimum and the median over the
tasks); with --before PATH alternately with that code, --repeat times each.

    python benchmarks/bench_sweep.py [--sizes 40 400] [--repeat 1] [--only two|every] [--before PATH]
                                     [--chunk-max K] [--fmu-dir fmus]
    python benchmarks/bench_sweep.py --random 10000
    python benchmarks/bench_sweep.py --profile 20 [--all-metrics]
    python benchmarks/bench_sweep.py --worker 300 [--repeat 3] [--before PATH]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SPEC = """\
topology = "rdob1"
stop_time = 0.5
native = true
{metrics}
[random]
n = {n}
draw_seed = 1
"cglp.gamma" = {{ low = 0.0, high = 0.9 }}
"""
SPECS = {"two": 'metrics = ["rms_error_nm", "error_energy_above_200hz_nm2"]', "every": ""}
TARGETS = {"two": 100, "every": 200}
WORKER = """
import json, os, statistics, sys, tempfile, time
from pathlib import Path
from orchestrator.sweep import runner
n, fmu_dir = int(sys.argv[1]), sys.argv[2]
with tempfile.TemporaryDirectory() as tmp:
    spec_path = Path(tmp) / "bench.toml"
    spec_path.write_text(sys.argv[3])
    spec, points, files, _ = runner.prepare(spec_path, fmu_dir, True)
key = runner.digest(files)
runner.unpack(files, key)
wanted = runner.run_metrics(spec)
runner.run_points(points[:25], key, wanted)          # the FMUs loaded, the fit's tables made
per = []
for i in range(25, n + 25, 25):
    start = time.process_time()
    outcomes = runner.run_points(points[i:i + 25], key, wanted)
    per.append((time.process_time() - start) / len(outcomes))
    assert all("row" in o for o in outcomes), outcomes
print(json.dumps(per))
"""
DRIVER = """
import json, resource, sys, threading, time
from pathlib import Path


def split():
    import psutil
    me, names = psutil.Process(), {t.native_id: t.name for t in threading.enumerate()}
    out = {"client, main thread": 0.0, "client and scheduler, event loop": 0.0, "workers": 0.0}
    for t in me.threads():
        out["client, main thread" if names.get(t.id) == "MainThread" else "client and scheduler, event loop"] += \
            t.user_time + t.system_time
    for child in me.children(recursive=True):
        try:
            times = child.cpu_times()
            out["workers"] += times.user + times.system
        except psutil.Error:
            pass
    return out


if __name__ == "__main__":
    from orchestrator.sweep import runner
    if sys.argv[4] != "0":
        runner.CHUNK_MAX = int(sys.argv[4])
    points, inner = {}, runner._submit_all

    def submit_all(*args, **kwargs):       # the CPU of each kind of process while the points run
        before = split()
        inner(*args, **kwargs)
        points.update({k: v - before[k] for k, v in split().items()})
    runner._submit_all = submit_all
    start = time.monotonic()
    status = runner.sweep(sys.argv[1], sys.argv[2], fmu_dir=sys.argv[3], stream=sys.stderr)
    whole = time.monotonic() - start
    cpu = sum(resource.getrusage(who).ru_utime + resource.getrusage(who).ru_stime
              for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    print(json.dumps({"status": status, "whole": whole, "cpu": cpu, "split": points}))
"""


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs=2, default=(40, 400), metavar=("SMALL", "LARGE"))
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--only", choices=tuple(SPECS), default=None, help="one of the two specs")
    parser.add_argument("--all-metrics", action="store_true", help="--profile and --random: every metric")
    parser.add_argument("--before", default=None, help="another checkout, run alternately with this one")
    parser.add_argument("--random", type=int, default=None, metavar="N", help="one N-point sweep: wall time, peak RSS")
    parser.add_argument("--profile", type=int, default=None, metavar="N", help="a point's time, over N in-process runs")
    parser.add_argument("--worker", type=int, default=None, metavar="N", help="a worker's CPU per point, N points")
    parser.add_argument("--chunk-max", type=int, default=0, metavar="K",
                        help="at most K points per task (runner.CHUNK_MAX; 1: a task per point)")
    parser.add_argument("--fmu-dir", default=None,
                        help="the FMUs of every tree (default: each tree's fmus/, built from its own sources)")
    args = parser.parse_args()
    print(f"cores: {os.cpu_count()}; rdob1, 0.5 s points, native FMUs")
    own = args.fmu_dir is None       # one folder for two trees: each tree's run would rebuild the other's FMUs
    args.fmu_dir = args.fmu_dir or str(ROOT / "fmus")
    if args.profile:
        return profile(args.profile, args.fmu_dir, args.all_metrics)
    if args.worker:
        return worker(args.worker, args.fmu_dir, args.repeat, args.before)
    if args.random:
        metrics = SPECS["every" if args.all_metrics else "two"]
        whole, record, peak = one_sweep(ROOT, args.random, metrics, args.fmu_dir, args.chunk_max)
        print(f"{args.random} points: {whole:.1f} s ({args.random / whole:.1f} points/s; points alone "
              f"{record['timing']['points_seconds']:.1f} s; CPU {record['cpu_seconds']:.0f} s), peak RSS of the "
              f"process tree {peak / 2 ** 20:.0f} MiB, statuses {record['statuses']}")
        return
    trees = {"this tree": ROOT} | ({"before": Path(args.before).resolve()} if args.before else {})
    specs = [args.only] if args.only else list(SPECS)
    small, large = args.sizes
    rates = {(tree, spec): [] for tree in trees for spec in specs}
    for attempt in range(args.repeat):
        for spec in specs:
            order = list(trees.items()) if attempt % 2 == 0 else list(trees.items())[::-1]
            for name, tree in order:
                print(f"pair {attempt + 1}, {spec} metrics, {name} (load average {os.getloadavg()[0]:.2f})")
                print(f"{'points':>7} {'command [s]':>12} {'points [s]':>11} {'cluster start [s]':>18} "
                      f"{'points/s':>9} {'CPU [s]':>8} {'per task':>9} {'peak RSS [MiB]':>15}")
                timing = {}
                for n in (small, large):
                    whole, record, peak = one_sweep(tree, n, SPECS[spec], str(tree / "fmus") if own else args.fmu_dir,
                                                    args.chunk_max)
                    points = record["timing"]["points_seconds"]
                    timing[n] = (whole, points, record["cpu_seconds"], record["cpu_split"])
                    print(f"{n:>7} {whole:12.2f} {points:11.2f} {record['timing']['cluster_seconds']:18.2f} "
                          f"{n / whole:9.1f} {record['cpu_seconds']:8.1f} {record['timing']['points_per_task']:>9} "
                          f"{peak / 2 ** 20:15.0f}")
                rate = (large - small) / (timing[large][0] - timing[small][0])
                cpu = (timing[large][2] - timing[small][2]) / (large - small)
                parts = {k: (timing[large][3][k] - timing[small][3].get(k, 0.0)) / (large - small) * 1e3
                         for k in timing[large][3]}
                rates[name, spec].append((rate, cpu, parts))
                print("CPU per point while the points run, over the difference: "
                      + ", ".join(f"{k} {v:.2f} ms" for k, v in parts.items()))
                print(f"rate over the difference: {rate:.1f} points/s (points alone: "
                      f"{(large - small) / (timing[large][1] - timing[small][1]):.1f}); target {TARGETS[spec]}; "
                      f"CPU per point {cpu * 1e3:.1f} ms: at most {os.cpu_count() / cpu:.0f} points/s on "
                      f"{os.cpu_count()} idle cores")
    print(f"\nover {args.repeat} pair(s); load average now {os.getloadavg()[0]:.2f}")
    print(f"{'code':10s} {'metrics':8s} {'points/s, median [range]':>28s} {'CPU ms per point':>26s} "
          f"{'idle-core bound':>16s}")
    for (name, spec), values in rates.items():
        r, c = [v[0] for v in values], [v[1] * 1e3 for v in values]
        print(f"{name:10s} {spec:8s} {statistics.median(r):10.1f} [{min(r):.1f}, {max(r):.1f}]{'':6s} "
              f"{statistics.median(c):8.2f} [{min(c):.2f}, {max(c):.2f}]{'':4s} "
              f"{os.cpu_count() * 1e3 / statistics.median(c):10.0f}")
        print(f"{'':19s} while the points run, medians: " + ", ".join(
            f"{k} {statistics.median(v[2][k] for v in values):.2f} ms" for k in values[0][2]))
    if args.before:
        for spec in specs:
            mine, theirs = rates["this tree", spec], rates["before", spec]
            rate = statistics.median(v[0] for v in mine) / statistics.median(v[0] for v in theirs)
            cpu = statistics.median(v[1] for v in theirs) / statistics.median(v[1] for v in mine)
            print(f"{spec} metrics, this tree over before: {rate:.2f}x the points/s, {cpu:.2f}x less CPU a point")


def worker(n, fmu_dir, repeat, before):
    """A worker's CPU time per point (runner.run_points over tasks of 25), each tree in new processes, alternated."""
    trees = {"this tree": ROOT} | ({"before": Path(before).resolve()} if before else {})
    found = {name: [] for name in trees}
    spec = SPEC.format(metrics=SPECS["every"], n=n + 25)
    for attempt in range(repeat):
        for name, tree in (list(trees.items()) if attempt % 2 == 0 else list(trees.items())[::-1]):
            out = subprocess.run([sys.executable, "-c", WORKER, str(n), str(fmu_dir), spec], cwd=tree,
                                 env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True, text=True,
                                 check=True).stdout
            per = [v * 1e3 for v in json.loads(out.strip().splitlines()[-1])]
            found[name].append((min(per), statistics.median(per)))
            print(f"{name:10s} CPU a point: min {min(per):.2f} ms, median {statistics.median(per):.2f} ms over "
                  f"{len(per)} tasks (load average {os.getloadavg()[0]:.2f})")
    for name, values in found.items():
        print(f"{name:10s} medians over {repeat} processes: min {statistics.median(v[0] for v in values):.2f} ms, "
              f"median {statistics.median(v[1] for v in values):.2f} ms")


def one_sweep(tree, n, metrics, fmu_dir, chunk_max=0):
    """(command seconds, sweep.json with 'cpu_seconds' added, peak RSS of the process tree in bytes) of
    an n-point sweep into a fresh folder, in a new process running the code of ``tree``."""
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "bench.toml"
        spec.write_text(SPEC.format(metrics=metrics, n=n))
        env = {**os.environ, "PYTHONPATH": str(tree)}
        proc = subprocess.Popen([sys.executable, "-c", DRIVER, str(spec), str(Path(tmp) / "out"), str(fmu_dir),
                                 str(chunk_max)], env=env, cwd=tree, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True)
        sampler = RssSampler(proc.pid)
        out, _ = proc.communicate()
        peak = sampler.stop()
        result = json.loads(out.strip().splitlines()[-1])
        record = json.loads((Path(tmp) / "out" / "sweep.json").read_text())
        record["cpu_seconds"], record["cpu_split"] = result["cpu"], result["split"]
        assert result["status"] == 0 and record["points"] == n, record
    return result["whole"], record, peak


class RssSampler:
    """The largest sum of resident memory over a process and its descendants, sampled in a thread."""

    def __init__(self, pid, every=0.1):
        import psutil
        self.me, self.every, self.peak = psutil.Process(pid), every, 0
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        import psutil
        while not self.done.is_set():
            total = 0
            try:
                tree = [self.me] + self.me.children(recursive=True)
            except psutil.Error:                     # the sweep's process has ended
                tree = []
            for proc in tree:
                try:
                    total += proc.memory_info().rss
                except psutil.Error:                 # gone between the listing and the reading
                    pass
            self.peak = max(self.peak, total)
            self.done.wait(self.every)

    def stop(self):
        self.done.set()
        self.thread.join()
        return self.peak


def profile(n, fmu_dir, all_metrics):
    """Where an in-process point's time goes: the stages of orchestrator.run, timed by wrapping them."""
    import collections

    import orchestrator.experiment as experiment
    from orchestrator.cosim import master
    from orchestrator.observer import results
    spent = collections.Counter()

    def timed(owner, name, label):
        inner = getattr(owner, name)

        def wrapper(*a, **k):
            start = time.perf_counter()
            try:
                return inner(*a, **k)
            finally:
                spent[label] += time.perf_counter() - start
        setattr(owner, name, wrapper)
    stages = [(experiment, "ensure_fmus", "ensure_fmus (up-to-date check)"),
              (experiment, "simulation", "CoSimulation() (extract, XML, load)"),
              (master.CoSimulation, "run", "simulation (master run)"),
              (master.CoSimulation, "close", "close (free, remove extraction)"),
              (experiment, "_summary", "run summary (versions, parameters)"),
              (results, "power_spectrum", "periodogram"),
              (results, "harmonic_fit", "harmonic fit")]
    for owner, name, label in stages:
        timed(owner, name, label)
    wanted = None if all_metrics else {"rms_error_nm", "error_energy_above_200hz_nm2"}
    experiment.run("rdob1", stop_time=0.5, native=True, fmu_dir=fmu_dir, metrics=wanted)   # built, imported
    spent.clear()
    start = time.perf_counter()
    for k in range(n):
        experiment.run("rdob1", stop_time=0.5, native=True, fmu_dir=fmu_dir, metrics=wanted,
                       overrides={"cglp": {"gamma": 0.9 * k / n}})
    total = (time.perf_counter() - start) / n
    for _, _, label in stages:
        print(f"{label:40s} {spent[label] / n * 1e3:8.2f} ms")
    print(f"{'rest':40s} {(total - sum(spent.values()) / n) * 1e3:8.2f} ms")
    print(f"{'a point, in all':40s} {total * 1e3:8.2f} ms  ({2 / total:.1f} points/s on 2 cores at best)")


if __name__ == "__main__":
    main()
