"""Benchmark of the in-process per-run overhead: what `orchestrator.run` costs beyond the
simulation and the metrics when one process runs many (a sweep worker, a script).

For rdob1, 0.5 s at 10 kHz, native FMUs, rows kept in memory: after a warm-up, each of
``--runs`` runs is timed whole (orchestrator.run), and inside it the simulation (the C step
loop, master.run_c) and the metrics (metrics.compute: every metric of the registry, the periodogram,
CPSD rows and harmonic fit among them) are timed as they run, by wrapping the two calls. The overhead is
whole - simulation - metrics, per run; the figure is the median over the runs (target <= 5 ms),
in wall time and in CPU time (time.process_time: on a loaded machine the wall time also counts
the moments the process waited for a core, the CPU time does not).

Also, medians over the same runs (wall time): the pieces of the overhead, called alone (the
Experiment's checks, the up-to-date check of the FMUs, building and closing the master), the
metrics' pieces (the periodogram, the joint harmonic fit with its normal matrix cached as in
a sweep, and without: a new window or f0), and the first run of the process, which loads the FMUs.

    python benchmarks/bench_overhead.py [--runs 25] [--fmu-dir fmus]
"""
import argparse
import statistics
import time

T0 = time.perf_counter()

import orchestrator  # noqa: E402  (timed: the first run's cost includes nothing of the imports)
from orchestrator import experiment  # noqa: E402
from orchestrator.cosim import master  # noqa: E402
from orchestrator.observer import metrics as registry  # noqa: E402
from orchestrator.observer import results  # noqa: E402

IMPORTS_S = time.perf_counter() - T0
STOP_S, STEP_S = 0.5, 1e-4


def timed(function, *args, **kwargs):
    """(result, seconds) of one call."""
    start = time.perf_counter()
    value = function(*args, **kwargs)
    return value, time.perf_counter() - start


class Clock:
    """Wall and CPU seconds of the calls made through ``wrap`` since the last ``take``."""

    def __init__(self):
        self.wall = self.cpu = 0.0

    def wrap(self, function):
        def timed_call(*args, **kwargs):
            wall, cpu = time.perf_counter(), time.process_time()
            try:
                return function(*args, **kwargs)
            finally:
                self.wall += time.perf_counter() - wall
                self.cpu += time.process_time() - cpu
        return timed_call

    def take(self):
        spent, self.wall, self.cpu = (self.wall, self.cpu), 0.0, 0.0
        return spent


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=25, help="timed runs after the warm-up (>= 20)")
    parser.add_argument("--fmu-dir", default="fmus", help="where the FMUs are (built when missing)")
    args = parser.parse_args(argv)
    settings = {"stop_time": STOP_S, "native": True, "fmu_dir": args.fmu_dir}
    experiment.ensure_fmus(args.fmu_dir, native=True)        # a build is not part of any run
    _, first = timed(orchestrator.run, "rdob1", **settings)
    for _ in range(3):
        orchestrator.run("rdob1", **settings)
    simulation, metrics = Clock(), Clock()
    master.run_c = simulation.wrap(master.run_c)                  # the step loop, as CoSimulation.run calls it
    registry.compute = metrics.wrap(registry.compute)               # every metric, as experiment calls it
    rows = {k: [] for k in ("wall", "simulation", "metrics", "overhead", "cpu", "simulation cpu", "metrics cpu",
                            "overhead cpu", "experiment", "ensure_fmus", "master", "periodogram", "harmonic fit",
                            "harmonic fit, new window")}
    for i in range(args.runs):
        simulation.take(), metrics.take()
        wall, cpu = time.perf_counter(), time.process_time()
        result = orchestrator.run("rdob1", seed=i, **settings)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        (sim_wall, sim_cpu), (metrics_wall, metrics_cpu) = simulation.take(), metrics.take()
        for key, value in (("wall", wall), ("simulation", sim_wall), ("metrics", metrics_wall),
                           ("overhead", wall - sim_wall - metrics_wall), ("cpu", cpu), ("simulation cpu", sim_cpu),
                           ("metrics cpu", metrics_cpu), ("overhead cpu", cpu - sim_cpu - metrics_cpu)):
            rows[key].append(value)
        exp, seconds = timed(experiment.Experiment.of, "rdob1", seed=i, **settings)
        rows["experiment"].append(seconds)
        paths, seconds = timed(experiment.ensure_fmus, args.fmu_dir, True)
        rows["ensure_fmus"].append(seconds)
        start = time.perf_counter()
        experiment.simulation(exp, paths).close()
        rows["master"].append(time.perf_counter() - start)
        t, e = result.signals["time"], result.signals["e"]
        f0 = result.status["spectra"]["reference_frequency_hz"]
        e_nm = results.settled_nm(t, e)
        rows["periodogram"].append(timed(results.power_spectrum, e_nm, STEP_S)[1])
        rows["harmonic fit"].append(timed(results.harmonic_fit, e_nm, STEP_S, f0)[1])
        for cached in (results._normal_matrix, results._phasors, results._substitution_tables,
                       results._block_phases):
            cached.cache_clear()
        rows["harmonic fit, new window"].append(timed(results.harmonic_fit, e_nm, STEP_S, f0)[1])
    ms = {k: 1e3 * statistics.median(v) for k, v in rows.items()}
    print(f"rdob1, {STOP_S:g} s, native, in memory: medians of {args.runs} runs after a warm-up [ms]")
    print(f"  {'imports (once)':<42} {1e3 * IMPORTS_S:8.2f}")
    print(f"  {'first run of the process (loads the FMUs)':<42} {1e3 * first:8.2f}")
    print(f"  {'':<42} {'wall':>8} {'CPU':>8}")
    for key, label in (("wall", "orchestrator.run"), ("simulation", "  simulation (step loop)"),
                       ("metrics", "  metrics (metrics.compute)"), ("overhead", "  overhead = the rest")):
        print(f"  {label:<42} {ms[key]:8.2f} {ms[key.replace('wall', 'cpu') if key == 'wall' else key + ' cpu']:8.2f}")
    for key, label in (("experiment", "    Experiment checks"), ("ensure_fmus", "    ensure_fmus (up to date?)"),
                       ("master", "    master built and closed"), ("periodogram", "  metrics: periodogram"),
                       ("harmonic fit", "  metrics: harmonic fit"),
                       ("harmonic fit, new window", "  metrics: harmonic fit, new window")):
        print(f"  {label:<42} {ms[key]:8.2f}")
    verdict = "met" if ms["overhead"] <= 5.0 else "NOT met"
    print(f"per-run overhead {ms['overhead']:.2f} ms wall, {ms['overhead cpu']:.2f} ms CPU: target <= 5 ms "
          f"{verdict} (wall); overhead / whole run = {ms['overhead'] / ms['wall']:.2f}")


if __name__ == "__main__":
    main()
