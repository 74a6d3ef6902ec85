"""``rdob report``: the paper's analysis and results regenerated from this
project's own code — figures, summary.json and a README with the claims
table. Every number is computed in the run that writes it."""
import importlib
import time
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from pathlib import Path
from typing import Any

from components.packaging.files import strict_json, write_atomically

from . import common

SECTIONS = (      # (paper section, label, module, co-simulates); module.section(out_dir[, fmu_dir])
    ("§3.2, §3.4", "describing functions", "describing", False),
    ("§2.2, §4", "introductory example", "intro_example", False),
    ("§5.1-5.4", "piezo designs", "piezo_design", False),
    ("§3.3, §4.1, §5.6", "stability", "stability", True),
    ("§5.7", "co-simulated experiment", "experiment", True),
    ("§5.7", "what beats the DOB", "what_beats_dob", True),
)
SUMMARY_KEYS = ("describing_function", "intro_example", "stability", "piezo", "beats_dob")


def compute(modules: tuple[str, ...], out_dir: Path, fmu_dir: str | Path, native: bool = True,
            progress: Callable[[str], object] | None = None) -> list[tuple[common.Section, dict]]:
    """[(Section, its figures' legends)] of the named section modules, computed in this process
    in that order; the co-simulating ones share their runs (common.cosimulate)."""
    common._RUNS.clear()
    common.KIND["native"] = native
    done = []
    try:
        for module in modules:
            if progress:
                progress(module)
            cosimulates = next(c for _, _, m, c in SECTIONS if m == module)
            section = importlib.import_module(f"{__name__}.{module}")
            common.LEGENDS.clear()
            done.append((section.section(out_dir, fmu_dir=fmu_dir) if cosimulates else section.section(out_dir),
                         dict(common.LEGENDS)))
    finally:
        common._RUNS.clear()
        common.LEGENDS.clear()
    return done


def _warm() -> None:
    """Import every section's modules and draw a log-scaled tick label once: what both processes
    need is then loaded before the fork, once (scipy, the fonts, the mathtext parser)."""
    for _, _, module, _ in SECTIONS:
        importlib.import_module(f"{__name__}.{module}")
    fig, ax = common.plt.subplots()
    ax.set_xscale("log")
    fig.canvas.draw()
    common.plt.close(fig)


def _helper(modules: tuple[str, ...], *args: Any) -> Future | None:
    """compute(modules, *args) started in a second process, or None where there is none to be had.
    Forked when this process runs no other thread (what it has loaded serves the child), else spawned."""
    import multiprocessing
    import threading
    from concurrent.futures import ProcessPoolExecutor
    method = "fork" if threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods() \
        else "spawn"
    if method == "fork":
        _warm()
    try:
        pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context(method))
        future = pool.submit(compute, modules, *args)
    except OSError:
        return None
    pool.shutdown(wait=False)
    return future


def free_cores() -> float:
    """Cores not in use now: the CPU count less the last minute's load average."""
    import os
    return (os.cpu_count() or 1) - (os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0)


def build(out_dir: str | Path = "report", fmu_dir: str | Path = "fmus",
          progress: Callable[[int, int, str], object] | None = None, native: bool = True,
          processes: int | None = None) -> dict[str, Any]:
    """Compute every section, write figures, summary.json and README.md; returns the summary.

    ``native``: co-simulate with the native FMUs (<fmu_dir>/native, through the compiled step
    executor), else the pythonfmu ones. With ``processes`` 2 the frequency-domain sections run in
    a second process beside the co-simulating ones (the same numbers: sections are independent);
    the default takes 2 when a core is free (free_cores), else 1: on a busy machine a second
    process only adds its own start."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    processes = processes or (2 if free_cores() >= 1.0 else 1)
    here = tuple(m for _, _, m, cosimulates in SECTIONS if cosimulates or processes < 2)
    there = tuple(m for _, _, m, _ in SECTIONS if m not in here)
    future = _helper(there, out, fmu_dir, native) if there else None
    if future is None:
        here, there = tuple(m for _, _, m, _ in SECTIONS), ()
    labels = {m: (i, name) for i, (_, name, m, _) in enumerate(SECTIONS)}
    tell = (lambda m: progress(labels[m][0], len(SECTIONS), labels[m][1])) if progress else None
    results = dict(zip(here, compute(here, out, fmu_dir, native, tell)))
    if future is not None:
        results |= dict(zip(there, future.result()))
    sections, summary, legends = [], {}, {}
    for item, _, module, _ in SECTIONS:
        section, figures = results[module]
        sections.append((item, section))
        summary.update(section.summary)
        legends.update(figures)
    missing = [k for k in SUMMARY_KEYS if k not in summary]
    if missing:
        raise RuntimeError(f"report sections left out summary keys {missing}")
    summary["figure_legends"] = legends
    summary["report_seconds"] = time.perf_counter() - started
    write_atomically(out / "summary.json", (strict_json(summary, indent=2) + "\n").encode())
    write_atomically(out / "README.md", render(sections, summary).encode())
    if progress:
        progress(len(SECTIONS), len(SECTIONS), "done")
    return summary


def render(sections: list[tuple[str, common.Section]], summary: Mapping[str, Any]) -> str:
    lines = ["# RDOB paper reproduction report", "",
             "Generated by `rdob report` from rdob-cosim's own code; every number below and in "
             "`summary.json` was computed in this run "
             f"({summary['report_seconds']:.0f} s). Paper: Saikumar, Sinha, HosseinNia, "
             "*Resetting Disturbance Observers* (`../shared/paper/rdob-paper.tex`).", "",
             "Verdicts: **holds**, **does not hold**, or **not comparable** (with why).", "",
             "| paper § | paper's claim | paper | this project | verdict | how / why |",
             "|---|---|---|---|---|---|"]
    for item, s in sections:
        for c in s.claims:
            cells = [item, c.claim, c.paper, c.ours, f"**{c.verdict}**", c.why]
            lines.append("| " + " | ".join(x.replace("|", "\\|") for x in cells) + " |")
    for item, s in sections:
        lines += ["", f"## {s.title}", ""]
        lines += [n + "\n" for n in s.notes]
        for name, caption in s.figures:
            lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    return "\n".join(lines) + "\n"
