"""Which settings make the published RDOB designs run on this plant?

As published (CgLp gamma = 0, omega_f = 2 pi 5 kHz) both RDOBs leave the
+-3500 V bound within 15 ms. This sweeps the reset factor gamma and the
lead termination omega_f of the CgLp (hysteresis and noise on, 30 Hz
reference, 0.5 s) and prints status and RMS error beside the hinf and dob
baselines; the README quotes its output.

    python benchmarks/rdob_settings_sweep.py [--stop-time 0.5] [--fmu-dir fmus]
"""
import argparse
import itertools
import math

from orchestrator import run


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=0.5)
    parser.add_argument("--fmu-dir", default="fmus")
    args = parser.parse_args()
    print(f"{'run':<10} {'gamma':>5} {'f_f [Hz]':>8}  {'status':<9} {'RMS e [nm]':>10} {'detail'}")
    for name in ("hinf", "dob"):
        r = run(name, stop_time=args.stop_time, fmu_dir=args.fmu_dir)
        print(f"{name:<10} {'':>5} {'':>8}  {r.status['status']:<9} {r.metrics['rms_error_nm']:10.1f}")
    for name, gamma, f_f in itertools.product(("rdob1", "rdob2"), (0.0, 0.3, 0.6, 0.9),
                                              (5000.0, 2500.0, 1250.0)):
        r = run(name, stop_time=args.stop_time, fmu_dir=args.fmu_dir,
                overrides={"cglp": {"gamma": gamma, "omega_f": 2 * math.pi * f_f}})
        s = r.status
        detail = (f"{s['signal']} = {s['value']:.3g} at {s['time'] * 1e3:.1f} ms"
                  if s["status"] == "diverged" else f"{r.metrics.get('reset_count', 0)} resets")
        rms = r.metrics["rms_error_nm"] if s["status"] == "ok" else float("nan")
        print(f"{name:<10} {gamma:5.1f} {f_f:8.0f}  {s['status']:<9} {rms:10.1f} {detail}")


if __name__ == "__main__":
    main()
