"""Benchmark of the compiled step executor (orchestrator/cosim/executor.py): rdob1-gamma0.9
over 1 s at 10 kHz, every signal recorded, on the native (C) and the pythonfmu FMUs.

Everything is measured in this one run (the machines are shared and noisy: read
the ratios; each figure is the median of --repeat interleaved runs):
  1. the real-time factor of the simulation alone (CoSimulation.run's wall
     time: plan, tables, loop, record) with the C executor and the Python loop,
     with the master's junctions and with Sum FMUs, and with the FMUs' logging
     switched off explicitly (orchestrator.cosim.fmu.Instance already instantiates
     with logging off unless events are asked for: with it on, each CgLp reset
     event goes through the Python logger callback, ~15 us per event);
  2. the split of a C-executor step: FMU computation (real run - no-op FMI
     functions), call overhead (no-op functions - no calls), recording into the
     buffer (no calls - no calls and no recording) and the executor itself (no
     calls, no recording: copies, junctions, runaway check, chunk returns);
     then the output files per step (orchestrator.observer.results.write_csv, sink.ParquetRows
     as `rdob run --format parquet` writes them, and csv.writer's float repr, the CSV
     text before results.csv_lines wrote pyarrow's);
  3. the same loop in libcosim on the exported native SSP, every port recorded
     (its start-up taken out: the time of a 1 s run minus that of a 0.01 s run),
     and the time per FMU step of fmpy.simulate_fmu on one FMU (HinfController)
     beside ours (fmpy cannot wire a loop).

With --before PATH (another checkout, its native FMUs built in PATH/fmus/native, e.g. by a run of its
bench_long_run.py), part 1 also runs the C executor on those FMUs, alternating with this tree's in the same
process, so that both see the same load.

    python benchmarks/bench_executor.py [--fmu-dir fmus] [--repeat 5] [--before PATH]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")    # idle BLAS threads spin on the 2nd core otherwise

import argparse                                      # noqa: E402
import csv                                           # noqa: E402
import statistics                                    # noqa: E402
import tempfile                                      # noqa: E402
import time                                          # noqa: E402
from pathlib import Path                             # noqa: E402

import numpy as np                                   # noqa: E402
from fmpy import simulate_fmu                        # noqa: E402

from orchestrator.cosim import executor as X  # noqa: E402
from orchestrator.cosim.master import CoSimulation  # noqa: E402
from orchestrator.cosim.plan import Record, Runaway  # noqa: E402
from orchestrator.observer.results import write_csv  # noqa: E402
from orchestrator.observer.sink import ParquetRows  # noqa: E402
from orchestrator.experiment import DEFAULTS, ensure_fmus, experiment_overrides, resolve  # noqa: E402

RUN = "rdob1-gamma0.9"
STOP, TS = 1.0, DEFAULTS["step"]
N = int(round(STOP / TS)) + 1
SPLIT = {"real": (False, 0), "no-op FMI functions": (True, 0), "no FMI calls": (True, X.SKIP_CALLS),
         "no calls, no recording": (True, X.SKIP_CALLS | X.SKIP_RECORD)}


def _simulation(paths, junctions=True):
    topo, extra = resolve(RUN)
    params = experiment_overrides(topo, DEFAULTS["ref_freq"], DEFAULTS["ref_amp"], DEFAULTS["noise"],
                                  DEFAULTS["hysteresis"], DEFAULTS["seed"], extra)
    return CoSimulation(topo, paths, junctions=junctions, overrides=params)


def run_time(paths, executor, junctions=True, quiet=False):
    """Wall time [s] of CoSimulation.run over STOP, and its columns. ``quiet``: the FMUs'
    logging off (fmi2SetDebugLogging(False)); measurement only, as FMI errors then
    come without the FMU's reason."""
    sim = _simulation(paths, junctions)
    try:
        for inst in sim.instances.values() if quiet else ():
            inst.fmu.setDebugLogging(False, [])
        columns, status = sim.run(STOP, TS, executor=executor)
    finally:
        sim.close()
    assert status["status"] == "ok" and status["executor"] == executor
    return status["wall_time"], columns


def split_time(paths, noop, flags):
    """Wall time [s] of the C executor's loop alone, with no-op FMI functions and/or flags."""
    sim = _simulation(paths)
    try:
        for inst in sim.instances.values():
            inst.initialize(0.0)
        record, plan = Record(N, len(sim.slots)), sim.plan()
        runaway = Runaway(sim.slots, sim.units, DEFAULTS["bound"])
        start = time.perf_counter()
        X.run_c(plan, len(sim.slots), record, runaway, N, TS, None, sim.instances, noop=noop, flags=flags)
        return time.perf_counter() - start
    finally:
        sim.close()


def median(measure, repeat):
    return statistics.median(measure() for _ in range(repeat))


def output_times(columns):
    """Per-step time [us] of writing the columns as CSV (results.write_csv), as Parquet
    (sink.ParquetRows, the writer of `rdob run --format parquet`), and as CSV by Python's
    csv.writer (float repr: the formatter results.csv_lines replaced; same doubles)."""
    rows = np.column_stack([np.asarray(v) for v in columns.values()])
    with tempfile.TemporaryDirectory() as tmp:
        warm = ParquetRows(Path(tmp) / "warm.parquet", ["x"], "warm-up")    # pyarrow's first call
        warm.write(np.zeros((3, 1)))
        warm.close()
        t0 = time.perf_counter()
        write_csv(Path(tmp) / "r.csv", columns)
        t1 = time.perf_counter()
        parquet = ParquetRows(Path(tmp) / "r.parquet", list(columns), "benchmark")
        parquet.write(rows)
        parquet.close()
        t2 = time.perf_counter()
        with open(Path(tmp) / "repr.csv", "w", newline="") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(list(columns))
            writer.writerows(rows.tolist())
        t3 = time.perf_counter()
    return (t1 - t0) / N * 1e6, (t2 - t1) / N * 1e6, (t3 - t2) / N * 1e6


LIBCOSIM_STOP = 0.5
"""libcosim's time-series observer keeps 10000 samples per variable: a run of 5001."""


def libcosim_step_us(fmu_dir, ports):
    """libcosim's time per step [us] of RUN on the native SSP, its start-up subtracted
    (a LIBCOSIM_STOP run minus a 0.01 s run)."""
    from orchestrator.export.engines import run_libcosim
    from orchestrator.export.ssp import export_ssp
    with tempfile.TemporaryDirectory() as tmp:
        ssp = export_ssp(RUN, Path(tmp) / "rdob1.ssp", stop_time=LIBCOSIM_STOP, fmu_dir=fmu_dir, native=True)

        def wall(stop):
            t0 = time.perf_counter()
            run_libcosim(ssp, stop, TS, record=ports)
            return time.perf_counter() - t0
        short, full = wall(0.01), wall(LIBCOSIM_STOP)
    return (full - short) / (round(LIBCOSIM_STOP / TS) - 100) * 1e6, full


def fmpy_step_us(path):
    """fmpy.simulate_fmu's time per FMU step [us] on one FMU driven by a sine input."""
    t = np.arange(0, STOP + TS / 2, TS)
    signal = np.array(list(zip(t, 1e-3 * np.sin(2 * np.pi * 30 * t))), dtype=[("time", float), ("u", float)])
    t0 = time.perf_counter()
    simulate_fmu(str(path), stop_time=STOP, output_interval=TS, input=signal, output=["y"], validate=False)
    return (time.perf_counter() - t0) / len(t) * 1e6


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default="fmus")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--before", default=None, help="another checkout whose native FMUs run beside these")
    args = parser.parse_args()
    if X.library() is None:
        raise SystemExit("no C compiler: the C executor cannot be built")
    kinds = {"native": ensure_fmus(args.fmu_dir, True), "pythonfmu": ensure_fmus(args.fmu_dir, False)}
    n_fmus = len(_simulation(kinds["native"]).instances)
    print(f"{RUN}, {STOP:g} s at {1 / TS:.0f} Hz, every signal recorded; median of {args.repeat} runs")
    print(f"\n1. real-time factor, simulation alone\n  {'FMUs':<10} {'C executor':>10} {'C, Sum FMUs':>11} "
          f"{'Python loop':>11} {'C / Python':>10} {'C step [us]':>11} {'C, logging off':>14}")
    results = {}
    for kind, paths in kinds.items():
        repeat = args.repeat if kind == "native" else max(1, args.repeat // 2)
        c = median(lambda: run_time(paths, "c")[0], repeat)
        c_sums = median(lambda: run_time(paths, "c", junctions=False)[0], repeat)
        py = median(lambda: run_time(paths, "python")[0], repeat)
        quiet = median(lambda: run_time(paths, "c", quiet=True)[0], repeat)
        results[kind] = c
        print(f"  {kind:<10} {STOP / c:10.1f} {STOP / c_sums:11.1f} {STOP / py:11.2f} {py / c:10.1f} "
              f"{c / N * 1e6:11.3f} {STOP / quiet:14.1f}")
    if args.before:
        before_dir = Path(args.before) / "fmus" / "native"
        before = {p.stem: p for p in before_dir.glob("*.fmu")}
        if set(before) != set(kinds["native"]):
            raise SystemExit(f"--before: {before_dir} lacks native FMUs ({', '.join(sorted(kinds['native']))})")
        times = {"this tree": [], "before": []}
        for k in range(args.repeat):                      # alternated: both see the same load
            for name in (("this tree", "before") if k % 2 == 0 else ("before", "this tree")):
                times[name].append(run_time(kinds["native"] if name == "this tree" else before, "c")[0])
        print(f"  native FMUs, C executor, alternated with {before_dir} (load average {os.getloadavg()[0]:.1f}):")
        for name, values in times.items():
            c = statistics.median(values)
            print(f"    {name:<10} RTF {STOP / c:6.1f} [{STOP / max(values):.1f}, {STOP / min(values):.1f}], "
                  f"{c / N * 1e6:.3f} us/step")
        ratio = statistics.median(times["before"]) / statistics.median(times["this tree"])
        print(f"    before / this tree: {ratio:.2f}x")

    print("\n2. per-step split of the C executor [us]")
    print(f"  {'FMUs':<10} {'total':>7} {'FMU computation':>15} {'call overhead':>13} {'recording':>9} "
          f"{'executor':>8} | {'CSV out':>7} {'Parquet out':>11} {'CSV by float repr':>17}")
    for kind, paths in kinds.items():
        repeat = args.repeat if kind == "native" else max(1, args.repeat // 2)
        t = {name: median(lambda: split_time(paths, *how), repeat) / N * 1e6 for name, how in SPLIT.items()}
        csv_us, parquet_us, repr_us = output_times(run_time(paths, "c")[1])
        print(f"  {kind:<10} {t['real']:7.3f} {t['real'] - t['no-op FMI functions']:15.3f} "
              f"{t['no-op FMI functions'] - t['no FMI calls']:13.3f} "
              f"{t['no FMI calls'] - t['no calls, no recording']:9.3f} {t['no calls, no recording']:8.3f} | "
              f"{csv_us:7.2f} {parquet_us:11.3f} {repr_us:17.2f}")

    print("\n3. the same loop elsewhere")
    ports = list(_simulation(kinds["native"], junctions=False).slots)
    lib_us, lib_full = libcosim_step_us(args.fmu_dir, ports)
    c_sums = median(lambda: run_time(kinds["native"], "c", junctions=False)[0], args.repeat) / N * 1e6
    print(f"  libcosim, native SSP ({len(ports)} ports recorded): {lib_us:.2f} us/step (RTF {100 / lib_us:.2f}; "
          f"{lib_full:.2f} s for {LIBCOSIM_STOP:g} s with start-up) vs C executor with Sum FMUs {c_sums:.3f} us/step "
          f"-> {lib_us / c_sums:.0f}x")
    for kind, paths in kinds.items():
        ours = results[kind] / (N * n_fmus) * 1e6
        theirs = fmpy_step_us(paths["HinfController"])
        print(f"  per FMU step, {kind:<9}: fmpy.simulate_fmu(HinfController) {theirs:.2f} us, "
              f"C executor on rdob1 {ours:.3f} us -> {theirs / ours:.0f}x")


if __name__ == "__main__":
    main()
