"""Points per second of `rdob sweep` on the local cluster: 40- and 400-point sweeps, and their difference.

rdob1, 0.5 s points, native FMUs, the points drawn at random (cglp.gamma in [0, 0.9],
``[random] n = N``), two metrics (rms_error_nm, error_energy_above_200hz_nm2; --all-metrics
for every one), a LocalCluster of one worker per core, each sweep into a fresh temporary
folder (nothing resumed). Prints, per sweep, the whole command's time, the points' time
(first submission to last result, from sweep.json) and the cluster's start-up; then the
rate over the difference of the two sweeps, (400 - 40) / (T400 - T40), in which start-up
and the tables' fixed cost cancel: the sweep's steady rate, target >= 100 points/s.
With --repeat N the pair is run N times and the median rate printed (the machine may be
shared: load is printed too).

--random N runs one N-point sweep instead and prints its wall time and the peak resident
memory of the process tree (this process, with the local scheduler, and the workers),
sampled every 0.1 s (printed for the pair's sweeps too). --profile N runs N points in this
process, one orchestrator.run each, and prints where a point's time goes.

    python benchmarks/bench_sweep.py [--sizes 40 400] [--repeat 1] [--all-metrics] [--chunk-max K] [--fmu-dir fmus]
    python benchmarks/bench_sweep.py --random 10000
    python benchmarks/bench_sweep.py --profile 20
"""
import argparse
import json
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path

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
TWO = 'metrics = ["rms_error_nm", "error_energy_above_200hz_nm2"]'


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs=2, default=(40, 400), metavar=("SMALL", "LARGE"))
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--all-metrics", action="store_true")
    parser.add_argument("--random", type=int, default=None, metavar="N", help="one N-point sweep: wall time, peak RSS")
    parser.add_argument("--profile", type=int, default=None, metavar="N", help="a point's time, over N in-process runs")
    parser.add_argument("--chunk-max", type=int, default=None, metavar="K",
                        help="at most K points per task (runner.CHUNK_MAX; 1: a task per point)")
    parser.add_argument("--fmu-dir", default="fmus")
    args = parser.parse_args()
    if args.chunk_max:
        from orchestrator.sweep import runner
        runner.CHUNK_MAX = args.chunk_max
    metrics = "" if args.all_metrics else TWO
    print(f"cores: {os.cpu_count()}; rdob1, 0.5 s points, native FMUs, "
          f"{'every metric' if args.all_metrics else 'two metrics'}")
    if args.profile:
        return profile(args.profile, args.fmu_dir, args.all_metrics)
    if args.random:
        whole, record, peak = one_sweep(args.random, metrics, args.fmu_dir)
        print(f"{args.random} points: {whole:.1f} s ({args.random / whole:.1f} points/s; points alone "
              f"{record['timing']['points_seconds']:.1f} s; CPU {record['cpu_seconds']:.0f} s), peak RSS of the "
              f"process tree {peak / 2 ** 20:.0f} MiB, statuses {record['statuses']}")
        return
    small, large = args.sizes
    rates = []
    for attempt in range(args.repeat):
        print(f"pair {attempt + 1} (load average {os.getloadavg()[0]:.2f})")
        print(f"{'points':>7} {'command [s]':>12} {'points [s]':>11} {'cluster start [s]':>18} {'points/s':>9} "
              f"{'CPU [s]':>8} {'per task':>9} {'peak RSS [MiB]':>15}")
        timing = {}
        for n in (small, large):
            whole, record, peak = one_sweep(n, metrics, args.fmu_dir)
            points = record["timing"]["points_seconds"]
            timing[n] = (whole, points, record["cpu_seconds"])
            print(f"{n:>7} {whole:12.2f} {points:11.2f} {record['timing']['cluster_seconds']:18.2f} "
                  f"{n / whole:9.1f} {record['cpu_seconds']:8.1f} {record['timing']['points_per_task']:>9} "
                  f"{peak / 2 ** 20:15.0f}")
        rate = (large - small) / (timing[large][0] - timing[small][0])
        rates.append(rate)
        cpu = (timing[large][2] - timing[small][2]) / (large - small)
        print(f"rate over the difference: {rate:.1f} points/s (points alone: "
              f"{(large - small) / (timing[large][1] - timing[small][1]):.1f}); target 100")
        print(f"CPU per point over the difference: {cpu * 1e3:.1f} ms, all processes: at most "
              f"{os.cpu_count() / cpu:.1f} points/s on {os.cpu_count()} idle cores")
    if len(rates) > 1:
        print(f"median over {len(rates)} pairs: {statistics.median(rates):.1f} points/s")


def cpu_seconds():
    """CPU time [s] of this process and its finished children (the local cluster's processes)."""
    import resource
    return sum(resource.getrusage(who).ru_utime + resource.getrusage(who).ru_stime
               for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))


def one_sweep(n, metrics, fmu_dir):
    """(command seconds, sweep.json with 'cpu_seconds' added, peak RSS of the process tree in bytes) of
    an n-point sweep into a fresh folder."""
    from orchestrator.sweep.runner import sweep
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "bench.toml"
        spec.write_text(SPEC.format(metrics=metrics, n=n))
        sampler = RssSampler()
        start, cpu = time.monotonic(), cpu_seconds()
        status = sweep(spec, Path(tmp) / "out", fmu_dir=fmu_dir)
        whole = time.monotonic() - start
        peak = sampler.stop()
        record = json.loads((Path(tmp) / "out" / "sweep.json").read_text())
        record["cpu_seconds"] = cpu_seconds() - cpu
        assert status == 0 and record["points"] == n, record
    return whole, record, peak


class RssSampler:
    """The largest sum of resident memory over this process and its descendants, sampled in a thread."""

    def __init__(self, every=0.1):
        import psutil
        self.me, self.every, self.peak = psutil.Process(), every, 0
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        import psutil
        while not self.done.is_set():
            total = 0
            for proc in [self.me] + self.me.children(recursive=True):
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
