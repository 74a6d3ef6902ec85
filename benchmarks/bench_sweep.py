"""Speed-up of `rdob sweep` with 2 local workers over 1, on a 20-point sweep, in one run.

rdob1, cglp.gamma (10 values) x cglp.omega_f (2 values), pythonfmu FMUs by default: the
same spec is run with a LocalCluster of 1, then of 2 worker processes (each into a fresh
temporary folder, so that nothing is resumed). Reports the whole command's time and the
time of the points alone (from the first submission to the last result, the cluster's
start-up apart), both from sweep.json, and checks that the tables are equal. With
--repeat N the pair (1 worker, 2 workers) is run N times, alternating, and each pair's
ratio is printed with their median (the machine may be shared: load is printed too).

    python benchmarks/bench_sweep.py [--stop-time 1.0] [--native] [--repeat 1] [--fmu-dir fmus]
"""
import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from orchestrator.sweep.runner import read_table, sweep

SPEC = """\
topology = "rdob1"
stop_time = {stop_time!r}
native = {native}
[grid]
"cglp.gamma" = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
"cglp.omega_f" = [31415.926535897932, 7853.981633974483]
"""
SAME = ("point_id", "status", "rms_error_nm", "error_energy_above_200hz_nm2", "max_abs_u_p_v")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=1.0)
    parser.add_argument("--native", action="store_true")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--fmu-dir", default="fmus")
    args = parser.parse_args()
    print(f"cores: {os.cpu_count()}; 20 points of rdob1, {args.stop_time:g} s each, "
          f"{'native' if args.native else 'pythonfmu'} FMUs")
    ratios = []
    for attempt in range(args.repeat):
        timing = one_pair(args)
        print(f"pair {attempt + 1} (load average {os.getloadavg()[0]:.2f})")
        print(f"{'workers':>7} {'command [s]':>12} {'points [s]':>11} {'cluster start [s]':>18}")
        for workers, (whole, points, cluster) in timing.items():
            print(f"{workers:>7} {whole:12.2f} {points:11.2f} {cluster:18.2f}")
        ratios.append((timing[1][1] / timing[2][1], timing[1][0] / timing[2][0]))
        print(f"speed-up of 2 workers over 1: points {ratios[-1][0]:.2f}, whole command {ratios[-1][1]:.2f} "
              f"(tables equal)")
    if len(ratios) > 1:
        points = sorted(r[0] for r in ratios)
        whole = sorted(r[1] for r in ratios)
        print(f"median over {len(ratios)} pairs: points {points[len(points) // 2]:.2f}, "
              f"whole command {whole[len(whole) // 2]:.2f}")


def one_pair(args):
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "bench.toml"
        spec.write_text(SPEC.format(stop_time=args.stop_time, native=str(args.native).lower()))
        timing, tables = {}, {}
        for workers in (1, 2):
            out = Path(tmp) / f"w{workers}"
            start = time.monotonic()
            status = sweep(spec, out, workers=workers, fmu_dir=args.fmu_dir)
            whole = time.monotonic() - start
            record = json.loads((out / "sweep.json").read_text())
            timing[workers] = (whole, record["timing"]["points_seconds"], record["timing"]["cluster_seconds"])
            table = read_table(out / "results.parquet")
            tables[workers] = {k: table[k] for k in SAME}
            assert status == 0 and record["points"] == 20, record
            assert record["timing"]["workers"] == workers, record["timing"]
        assert tables[1] == tables[2], "1 and 2 workers gave different tables"
    return timing


if __name__ == "__main__":
    main()
