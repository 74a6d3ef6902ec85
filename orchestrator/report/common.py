"""What every report section hands back, and the figure conventions."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import matplotlib
import numpy as np

matplotlib.use("Agg")                       # files only, no display needed
import matplotlib.pyplot as plt            # noqa: E402

if TYPE_CHECKING:
    from pathlib import Path

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..experiment import Overrides, RunResult

HOLDS, FAILS, NOT_COMPARABLE = "holds", "does not hold", "not comparable"

STORED_DIGITS, STORED_DECIMALS = 10, 9
"""What the frequency-domain sections store: 10 significant digits, none finer than 1e-9. Their
numbers pass through LAPACK (describing functions, eigenvalues, matrix exponentials), whose last
bits follow the BLAS kernel (OPENBLAS_CORETYPE): measured up to 5e-12 relative, or 2e-11 absolute
for numbers near zero (dB, degrees), apart between two kernels."""
PEAK_DIGITS = 5
"""Significant digits of where a refined maximum sits: at a smooth peak |f(x)| changes by the
square of the step, so last-bit noise in |f| moves its location by ~2e-7 relative."""
RESIDUAL_QUANTUM = 1e-9
"""Absolute resolution of differences of numbers near 1 (eigenvalue magnitudes): measured 2e-11
apart between kernels; one below this is reported as below it, not as its noise digits."""


def kernel_independent(value: Any, peaks: tuple[str, ...] = (), residuals: tuple[str, ...] = ()) -> Any:
    """``value`` (a summary: dicts, lists, floats) with every float rounded to STORED_DIGITS
    significant digits and STORED_DECIMALS decimals, those under a key in ``peaks`` to PEAK_DIGITS
    and those under a key in ``residuals`` to multiples of RESIDUAL_QUANTUM: the digits no BLAS kernel changes."""
    def walk(v: Any, rule: str) -> Any:
        if isinstance(v, dict):
            return {k: walk(x, "peak" if k in peaks else "residual" if k in residuals else rule)
                    for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return type(v)(walk(x, rule) for x in v)
        if isinstance(v, (bool, int, str)) or v is None or not isinstance(v, (float, np.floating)):
            return v
        v = float(v)
        if not math.isfinite(v):
            return v
        if rule == "residual":
            return round(v / RESIDUAL_QUANTUM) * RESIDUAL_QUANTUM + 0.0
        if rule == "peak":
            return float(f"{v:.{PEAK_DIGITS}g}")
        return round(float(f"{v:.{STORED_DIGITS}g}"), STORED_DECIMALS) + 0.0
    return walk(value, "")


@dataclass
class Claim:
    """One row of the report's table: the paper's claim beside this project's number."""
    claim: str        # what the paper says, with its figure/equation label
    paper: str        # the paper's number as printed ("" if it gives none)
    ours: str         # this project's number, computed in this run
    verdict: str      # HOLDS, FAILS or NOT_COMPARABLE
    why: str = ""     # one sentence: how compared, or why not comparable


@dataclass
class Section:
    title: str
    summary: dict                                  # merged into summary.json
    claims: list = field(default_factory=list)
    figures: list = field(default_factory=list)    # (file name, caption)
    notes: list = field(default_factory=list)      # paragraphs: settings and choices


def verdict(ok: bool) -> str:
    return HOLDS if ok else FAILS


LEGENDS = {}
"""{figure file: its legend entries}, of the report being built (summary.json's figure_legends)."""


DPI = 130


def save(fig: Figure, out_dir: Path, name: str) -> str:
    """Write ``fig`` as out_dir/name (PNG, DPI), note its legend entries and close it; returns name."""
    fig.set_dpi(DPI)        # lay out at the resolution it is drawn at: the text sizes measured once serve both
    fig.tight_layout()
    fig.savefig(out_dir / name, dpi=DPI)
    LEGENDS[name] = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    plt.close(fig)
    return name


def bode_axes(title: str) -> tuple[Figure, Axes, Axes]:
    """Figure with magnitude [dB] and phase [deg] axes over frequency [Hz]."""
    fig, (mag, ph) = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
    mag.set_title(title)
    mag.set_ylabel("magnitude [dB]")
    ph.set_ylabel("phase [deg]")
    ph.set_xlabel("frequency [Hz]")
    for ax in (mag, ph):
        ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    return fig, mag, ph


_RUNS = {}
"""Runs of the report being built (report.build empties it before and after)."""
KIND = {"native": True}
"""The FMUs the report co-simulates: the native ones in <fmu_dir>/native (built when missing; their
step loop is the compiled executor) unless report.build is asked for the pythonfmu ones."""


def run(name: str, fmu_dir: str | Path = "fmus", **settings: Any) -> RunResult:
    """orchestrator.run(name, ...) on the report's FMUs (KIND)."""
    from ..experiment import run as run_experiment
    return run_experiment(name, fmu_dir=fmu_dir, **{**KIND, **settings})


def cosimulate(name: str, fmu_dir: str | Path, overrides: Overrides | None = None, **settings: Any) -> RunResult:
    """orchestrator.run(name, ...) once per report: sections that need the same run share it
    (a variant and its topology with the same overrides are the same run)."""
    from ..defaults import DEFAULTS
    from ..experiment import resolve
    from ..topologies import VARIANTS
    topology, merged = resolve(name, overrides)
    key = (topology.name, str(fmu_dir), repr(sorted((merged or {}).items())),
           repr(sorted({**DEFAULTS, **KIND, **settings}.items())))
    if key not in _RUNS:
        # the run is named by what it is, whoever asks first: a documented variant's settings
        # on its topology is that variant (rdob1 with gamma 0.9 is rdob1-gamma0.9)
        variant = next((v for v, (t, s) in VARIANTS.items() if t == topology.name and s == merged), None)
        _RUNS[key] = (run(variant, fmu_dir=fmu_dir, **settings) if variant else
                      run(name, fmu_dir=fmu_dir, overrides=overrides, **settings))
    return _RUNS[key]
