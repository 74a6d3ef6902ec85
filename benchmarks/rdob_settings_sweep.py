"""What do the CgLp's reset factor and lead termination do to the RDOBs on this plant?

Sweeps gamma and omega_f of the CgLp (hysteresis and noise on, 30 Hz
reference, 0.5 s by default) and prints each run's status (orchestrator.outcome)
with its metrics, beside the hinf and dob baselines; the README quotes its
output. A status is a result: every run is printed with all its numbers.

    python benchmarks/rdob_settings_sweep.py [--stop-time 0.5] [--fmu-dir fmus]
"""
import argparse
import itertools
import math

from orchestrator import run

GAMMAS = (0.0, 0.15, 0.3, 0.45, 0.6, 0.75, 0.9)
LEAD_ENDS_HZ = (5000.0, 2500.0, 1250.0)


def row(name, gamma, f_f, r):
    m, s = r.metrics, r.status
    big = m["largest_internal"]
    return (f"{name:<6} {gamma:>5} {f_f:>8}  {s['status']:<9} {m['rms_error_nm']:10.1f} "
            f"{m['error_energy_above_200hz_nm2']:10.1f} {100 * m['clip_fraction']:7.1f} "
            f"{m['max_abs_u_p_v']:12.4g} {m.get('reset_count', '-'):>6}  {big['signal']} {big['value_v']:.4g}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=0.5)
    parser.add_argument("--fmu-dir", default="fmus")
    args = parser.parse_args()
    print(f"{'run':<6} {'gamma':>5} {'f_f [Hz]':>8}  {'status':<9} {'RMS e [nm]':>10} {'E>200 [nm2]':>10} "
          f"{'clip [%]':>7} {'max|u_p| [V]':>12} {'resets':>6}  largest signal [V]")
    for name in ("hinf", "dob"):
        print(row(name, "", "", run(name, stop_time=args.stop_time, fmu_dir=args.fmu_dir)))
    for name, gamma, f_f in itertools.product(("rdob1", "rdob2"), GAMMAS, LEAD_ENDS_HZ):
        r = run(name, stop_time=args.stop_time, fmu_dir=args.fmu_dir,
                overrides={"cglp": {"gamma": gamma, "omega_f": 2 * math.pi * f_f}})
        print(row(name, f"{gamma:.2f}", f"{f_f:.0f}", r))


if __name__ == "__main__":
    main()
