"""Instructions per step of the C step executor's loop on the native FMUs (rdob1-gamma0.9, as
bench_executor.py runs it), by callgrind: per FMU library and per function, without the load's noise.

The FMUs are built for linux64 alone with their symbols kept (the build's flags without -s, with -g), the
loop runs under `valgrind --tool=callgrind` twice, over a short and a long run, and the difference of the two
profiles over the difference of their steps is the cost of a step (the start-up, the imports and the loading
cancel). The executor's own code is attributed to whatever library valgrind maps at its address (here
libffi). With --before PATH (another checkout) its FMUs are profiled too and printed beside.

    python benchmarks/bench_callgrind.py [--steps 2000 22000] [--before /tmp/main] [--functions 30]

Needs valgrind; takes a minute or two per tree (the two runs in parallel).
"""
import argparse
import collections
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def build(tree, out):
    """The native FMUs of ``tree`` for linux64 with symbols, into ``out``, in a new process on ``tree``'s code."""
    script = ("import sys\nfrom pathlib import Path\n"
              "from components.packaging import native_build as nb\n"
              "from components.packaging.toolchains import PLATFORM\n"
              "from components.packaging.files import write_atomically\n"
              "plat = PLATFORM['x86_64-linux']\n"
              "plat = plat._replace(flags=tuple(f for f in plat.flags if f != '-s') + ('-g',))\n"
              "out = Path(sys.argv[1])\nout.mkdir(parents=True, exist_ok=True)\n"
              "for model in nb._slaves():\n"
              "    write_atomically(out / f'{model}.fmu', nb.archive_bytes(nb.fmu_entries(model, [plat])))\n")
    subprocess.run([sys.executable, "-c", script, str(out)], cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)},
                   check=True)


def drive(tree, fmu_dir, steps):
    """The loop of bench_executor.split_time (real FMI functions) over ``steps`` points; run under valgrind."""
    sys.path[:0] = [str(tree), str(tree / "benchmarks")]
    import bench_executor as bench
    from orchestrator.cosim import executor
    from orchestrator.cosim.plan import Record, Runaway
    from orchestrator.experiment import DEFAULTS
    sim = bench._simulation({p.stem: p for p in Path(fmu_dir).glob("*.fmu")})
    try:
        for inst in sim.instances.values():
            inst.initialize(0.0)
        record, plan = Record(steps, len(sim.slots)), sim.plan()
        runaway = Runaway(sim.slots, sim.units, DEFAULTS["bound"])
        executor.run_c(plan, len(sim.slots), record, runaway, steps, bench.TS, None, sim.instances)
    finally:
        sim.close()


NAME = re.compile(r"^(c?)(ob|fl|fi|fe|fn)=\((\d+)\)(?: (.*))?$")


def self_costs(path):
    """{(library, function): instructions spent in it} of a callgrind profile (its own, not its callees')."""
    names = {"ob": {}, "fn": {}}
    cost = collections.Counter()
    ob = fn = None
    after_call = False
    with open(path) as f:
        for line in f:
            m = NAME.match(line.rstrip("\n"))
            if m:
                called, kind, index, name = m.groups()
                if kind in names:
                    if name is not None:
                        names[kind][index] = name
                    if not called:
                        if kind == "ob":
                            ob = Path(names["ob"].get(index, "?")).name
                        else:
                            fn = names["fn"].get(index, index)
                continue
            if line.startswith("calls="):
                after_call = True                    # the next cost line is the callee's inclusive cost
            elif line[:1].isdigit() or line[:1] in "+-*":
                if after_call:
                    after_call = False
                elif len(line.split()) >= 2:
                    cost[(ob, fn)] += int(line.split()[1])
    return cost


def profile(tree, steps, work):
    """{(library, function): instructions a step} of ``tree``'s FMUs."""
    fmus = work / "fmus"
    build(tree, fmus)
    env = {**os.environ, "RDOB_CACHE_DIR": str(work / "cache"), "OPENBLAS_NUM_THREADS": "1"}
    runs = []
    for n in steps:
        out = work / f"callgrind.{n}"
        runs.append((out, subprocess.Popen(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, __file__, "--drive",
             str(tree), str(fmus), str(n)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)))
    for out, proc in runs:
        if proc.wait():
            raise SystemExit(f"valgrind failed on {tree} ({out})")
    short, long_ = (self_costs(out) for out, _ in runs)
    return {key: (long_[key] - short.get(key, 0)) / (steps[1] - steps[0]) for key in long_}


def by_library(costs):
    total = collections.Counter()
    for (library, _), value in costs.items():
        total[library] += value
    return total


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, nargs=2, default=(2000, 22000))
    parser.add_argument("--before", default=None, help="another checkout, profiled beside this one")
    parser.add_argument("--functions", type=int, default=30, help="the most costly functions to list")
    parser.add_argument("--drive", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.drive:
        drive(Path(args.drive[0]), args.drive[1], int(args.drive[2]))
        return
    if shutil.which("valgrind") is None:
        raise SystemExit("valgrind is not installed")
    trees = {"this tree": ROOT} | ({"before": Path(args.before).resolve()} if args.before else {})
    with tempfile.TemporaryDirectory() as tmp:
        costs = {}
        for k, (name, tree) in enumerate(trees.items()):
            (Path(tmp) / str(k)).mkdir()
            costs[name] = profile(tree, args.steps, Path(tmp) / str(k))
    libraries = by_library(costs["this tree"])
    for name in trees:
        libraries.update({lib: 0 for lib in by_library(costs[name]) if lib not in libraries})
    print(f"instructions per step (callgrind, {args.steps[1]} - {args.steps[0]} steps)")
    print(f"{'library':32s}" + "".join(f"{name:>12s}" for name in trees))
    rows = [("all", {name: sum(c.values()) for name, c in costs.items()})]
    rows += [(lib, {name: by_library(c)[lib] for name, c in costs.items()}) for lib, _ in libraries.most_common()]
    for lib, values in rows:
        if max(abs(v) for v in values.values()) >= 5:
            print(f"{lib:32s}" + "".join(f"{values[name]:12.0f}" for name in trees))
    for name, c in costs.items():
        print(f"\n{name}: the {args.functions} most costly functions")
        for (lib, fn), value in sorted(c.items(), key=lambda kv: -kv[1])[:args.functions]:
            print(f"{value:8.0f}  {lib:24s} {fn}")


if __name__ == "__main__":
    main()
