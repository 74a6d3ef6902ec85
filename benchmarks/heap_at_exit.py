"""The heap-corruption check of tests/test_heap_at_exit.py in fresh processes,
where the corruption shows: each process starts Python, imports fmpy, loads both kinds of PiezoPlant,
HinfController and CgLp (the pythonfmu ones import scipy after pythonfmu's runtime is
loaded, the order in which the corruption shows), refuses NaN/Inf inputs (every other
process), steps, frees and exits; 8 at a time beside two busy loops.

Forked children of a driver that has imported scipy (the CI test, which must fit in CI
time) do not show the pre-fix corruption; fresh processes do (7 of 120 aborted with
"corrupted double-linked list" on FMUs built without the C front's reset of the runtime's
shared_ptr). About 1 s of CPU per process.

    python benchmarks/heap_at_exit.py [--processes 400] [--fmu-dir fmus]
"""
import argparse
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

DRIVER = Path(__file__).resolve().parents[1] / "tests" / "hosts" / "lifecycles.py"
MODELS = ("PiezoPlant", "HinfController", "CgLp")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", type=int, default=400)
    parser.add_argument("--fmu-dir", default="fmus")
    args = parser.parse_args()
    from orchestrator.experiment import ensure_fmus
    paths = [str(ensure_fmus(args.fmu_dir, native)[m]) for native in (False, True) for m in MODELS]

    def one(i):
        proc = subprocess.run([sys.executable, str(DRIVER), json.dumps(paths), "--fresh",
                               "refuse" if i % 2 == 0 else "plain"],
                              capture_output=True, text=True)
        return i % 2 == 0, proc.returncode, proc.stderr.strip().splitlines()[-1:] if proc.returncode else []

    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    started = time.perf_counter()
    try:
        with ThreadPoolExecutor(8) as pool:
            results = list(pool.map(one, range(args.processes)))
    finally:
        for p in busy:
            p.kill()
    failed = [r for r in results if r[1] != 0]
    print(f"{args.processes} fresh processes ({sum(r[0] for r in results)} with NaN/Inf refusals), "
          f"8 at a time beside 2 busy loops, {time.perf_counter() - started:.0f} s: {len(failed)} ended "
          f"abnormally {[(code, last) for _, code, last in failed[:5]]}")


if __name__ == "__main__":
    main()
