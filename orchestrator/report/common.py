"""What every report section hands back, and the figure conventions."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")                       # files only, no display needed
import matplotlib.pyplot as plt            # noqa: E402

if TYPE_CHECKING:
    from pathlib import Path

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..experiment import Overrides, RunResult

HOLDS, FAILS, NOT_COMPARABLE = "holds", "does not hold", "not comparable"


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


def save(fig: Figure, out_dir: Path, name: str) -> str:
    """Write ``fig`` as out_dir/name (PNG, 130 dpi), note its legend entries and close it; returns name."""
    fig.tight_layout()
    fig.savefig(out_dir / name, dpi=130)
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
KIND = {"native": False}
"""The FMU kind of the report being built, passed to every run (report.build sets it)."""


def cosimulate(name: str, fmu_dir: str | Path, overrides: Overrides | None = None, **settings: Any) -> RunResult:
    """orchestrator.run(name, ...) once per report: sections that need the same run share it
    (a variant and its topology with the same overrides are the same run)."""
    from ..defaults import DEFAULTS
    from ..experiment import resolve, run
    from ..topologies import VARIANTS
    topology, merged = resolve(name, overrides)
    key = (topology.name, str(fmu_dir), repr(sorted((merged or {}).items())),
           repr(sorted({**DEFAULTS, **settings}.items())))
    if key not in _RUNS:
        # the run is named by what it is, whoever asks first: a documented variant's settings
        # on its topology is that variant (rdob1 with gamma 0.9 is rdob1-gamma0.9)
        variant = next((v for v, (t, s) in VARIANTS.items() if t == topology.name and s == merged), None)
        _RUNS[key] = (run(variant, fmu_dir=fmu_dir, **KIND, **settings) if variant else
                      run(name, fmu_dir=fmu_dir, overrides=overrides, **KIND, **settings))
    return _RUNS[key]
