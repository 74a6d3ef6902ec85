"""The sweep's figures: per topology, a heat map of one metric for every pair of swept
names (a scatter where a name is drawn at random), each point or cell marked with its
status when that is not ok; a line for a single swept name.

Where more names are swept than the pair, a cell shows the median of the metric over
the other names' values and the worst of their statuses.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..observer import metrics as registry
from .spec import Spec

if TYPE_CHECKING:
    from fmpy.model_description import ModelVariable
    from matplotlib.colors import Colormap

STATUS_ORDER = ("ok", "too-short", "saturated", "growing", "diverged", "failed")
MARKERS = {"ok": "o", "too-short": ".", "saturated": "s", "growing": "^", "diverged": "X", "failed": "x"}

OTHER_LABELS = {"wall_time": "wall time per point [s]"}
"""Labels of the table's columns that are not metrics (those come from orchestrator.observer.metrics)."""
SETTING_LABELS = {
    "stop_time": "simulated time [s]", "ref_freq": "reference frequency [Hz]",
    "ref_amp": "reference amplitude [V]", "noise": "sensor noise std [V]", "seed": "noise seed",
    "step": "communication step [s]", "bound": "runaway bound [V]", "hysteresis": "hysteresis",
    "native": "native FMUs", "master": "master algorithm",
}


def metric_label(metric: str) -> str:
    return OTHER_LABELS.get(metric) or registry.label(metric)


def label(name: str, variables: Mapping[str, ModelVariable]) -> str:
    """Axis label in words, with the unit: 'Reset factor (cglp.gamma)', 'Lead termination
    frequency (cglp.omega_f) [rad/s]'."""
    if name in SETTING_LABELS:
        return SETTING_LABELS[name]
    variable = variables.get(name)
    if variable is None:
        return name
    words = re.split(r"[:,;]", variable.description or "", maxsplit=1)[0].strip() or name
    unit = variable.unit or (variable.declaredType.unit if variable.declaredType is not None else None)
    return f"{words} ({name})" + (f" [{unit}]" if unit else "")


def _tick(value, name, variables):
    variable = variables.get(name)
    unit = variable.unit if variable is not None else None
    if isinstance(value, float) and unit == "rad/s":
        return f"{value:.5g}\n({value / (2 * math.pi):.4g} Hz)"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _topology_title(name):
    from ..experiment import resolve
    head = resolve(name)[0].description.split(":", 1)[0]
    return head if head.lower().replace("-", "") == name.replace("-", "") else f"{head} ({name})"


def _safe(text):
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(text))


def _worst(statuses):
    return max(statuses, key=STATUS_ORDER.index)


def _median(values):
    values = sorted(v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v)))
    if not values:
        return math.nan
    mid = len(values) // 2
    return values[mid] if len(values) % 2 else 0.5 * (values[mid - 1] + values[mid])


def heat_maps(out: str | Path, spec: Spec, rows: Sequence[Mapping[str, Any]], metric: str = "rms_error_nm",
              variables: Mapping[str, ModelVariable] | None = None) -> list[str]:
    """Write the figures into ``out``; returns their file names."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    variables = variables or {}
    swept = [n for n in spec.swept if len({repr(r.get(n)) for r in rows}) > 1]
    names = []
    for topology in spec.topologies:
        mine = [r for r in rows if r["topology"] == topology]
        if not mine:
            continue
        pairs = [(a, b) for i, a in enumerate(swept) for b in swept[i + 1:]]
        for a, b in pairs or ([(swept[0], None)] if swept else []):
            fig, ax = plt.subplots(figsize=(7.2, 5.0))
            others = [n for n in swept if n not in (a, b)]
            grid = b is None or (a in spec.grid and b in spec.grid)
            if b is None:
                _line(ax, mine, a, metric, variables)
                name = f"sweep_{_safe(topology)}_{_safe(a)}.png"
            elif grid:
                _grid(fig, ax, mine, a, b, metric, variables)
                name = f"sweep_{_safe(topology)}_{_safe(a)}_{_safe(b)}.png"
            else:
                _scatter(fig, ax, mine, a, b, metric, variables)
                name = f"sweep_{_safe(topology)}_{_safe(a)}_{_safe(b)}.png"
            title = f"{_topology_title(topology)}: {metric_label(metric)}"
            if others:
                title += (f"\nmedian over {', '.join(others)}; worst status shown" if grid
                          else f"\nevery point (also swept: {', '.join(others)})")
            ax.set_title(title, fontsize=10)
            if grid:
                fig.text(0.01, 0.01, "status ok unless named", fontsize=7, color="0.4")
            fig.tight_layout()
            fig.savefig(Path(out) / name, dpi=110)
            plt.close(fig)
            names.append(name)
    return names


def _values(rows, name):
    seen = list(dict.fromkeys(r.get(name) for r in rows))     # the values in their first order, once each
    try:
        return sorted(seen)
    except TypeError:
        return seen


def _groups(rows, key):
    """{key(row): [rows]}, in the rows' order."""
    groups = {}
    for r in rows:
        groups.setdefault(key(r), []).append(r)
    return groups


def _norm(values):
    from matplotlib.colors import LogNorm, Normalize
    finite = [v for v in values if v is not None and math.isfinite(v)]
    if not finite:
        return Normalize(0, 1)
    low, high = min(finite), max(finite)
    if low > 0 and high / low > 20:
        return LogNorm(low, high)
    return Normalize(low, high if high > low else low + 1)


def _grid(fig, ax, rows, a, b, metric, variables):
    import numpy as np
    xs, ys = _values(rows, a), _values(rows, b)
    z = np.full((len(ys), len(xs)), np.nan)
    status = [["failed"] * len(xs) for _ in ys]
    cells = _groups(rows, lambda r: (r.get(a), r.get(b)))
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            cell = cells.get((x, y))
            if cell:
                z[j, i] = _median(r.get(metric) for r in cell)
                status[j][i] = _worst(r["status"] for r in cell)
    norm = _norm(z.ravel().tolist())
    cmap = matplotlib_cmap()
    image = ax.imshow(np.ma.masked_invalid(z), origin="lower", aspect="auto", cmap=cmap, norm=norm)
    ax.set_facecolor("0.85")
    for j in range(len(ys)):
        for i in range(len(xs)):
            value = z[j, i]
            text = "" if math.isnan(value) else _cell(value)
            if status[j][i] != "ok":
                text += ("\n" if text else "") + status[j][i]
            shade = 0.5 if math.isnan(value) else norm(value)
            ax.text(i, j, text, ha="center", va="center", fontsize=8,
                    color="white" if shade < 0.5 else "black",
                    fontweight="normal" if status[j][i] == "ok" else "bold")
    ax.set_xticks(range(len(xs)), [_tick(x, a, variables) for x in xs], fontsize=8)
    ax.set_yticks(range(len(ys)), [_tick(y, b, variables) for y in ys], fontsize=8)
    ax.set_xlabel(label(a, variables))
    ax.set_ylabel(label(b, variables))
    fig.colorbar(image, ax=ax, label=metric_label(metric))


def _cell(value):
    return f"{value:.0f}" if 1e3 <= abs(value) < 1e6 else f"{value:.3g}"


def matplotlib_cmap() -> Colormap:
    import matplotlib
    return matplotlib.colormaps["viridis"].with_extremes(bad="0.85")


def _scatter(fig, ax, rows, a, b, metric, variables):
    values = [r.get(metric) for r in rows]
    norm = _norm(values)
    image = None
    for status in STATUS_ORDER:
        mine = [r for r in rows if r["status"] == status]
        if not mine:
            continue
        finite = [r for r in mine if r.get(metric) is not None and math.isfinite(r.get(metric))]
        if finite:
            image = ax.scatter([r[a] for r in finite], [r[b] for r in finite],
                               c=[r[metric] for r in finite], cmap=matplotlib_cmap(), norm=norm,
                               marker=MARKERS[status], s=40, edgecolors="k", linewidths=0.4, label=status)
        rest = [r for r in mine if r.get(metric) is None or not math.isfinite(r.get(metric))]
        if rest:
            ax.scatter([r[a] for r in rest], [r[b] for r in rest], c="0.5", marker=MARKERS[status],
                       s=40, label=f"{status} (no value)")
    for axis, name in ((ax.xaxis, a), (ax.yaxis, b)):
        box = _range_of(rows, name)
        if box and box[0] > 0 and box[1] / box[0] > 20:
            (ax.set_xscale if axis is ax.xaxis else ax.set_yscale)("log")
    ax.set_xlabel(label(a, variables))
    ax.set_ylabel(label(b, variables))
    ax.legend(title="status", fontsize=8)
    if image is not None:
        fig.colorbar(image, ax=ax, label=metric_label(metric))


def _range_of(rows, name):
    values = [r.get(name) for r in rows if isinstance(r.get(name), (int, float))]
    return (min(values), max(values)) if values else None


def _line(ax, rows, a, metric, variables):
    xs = _values(rows, a)
    at = _groups(rows, lambda r: r.get(a))
    ys = [_median(r.get(metric) for r in at[x]) for x in xs]
    numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in xs)
    positions = xs if numeric else list(range(len(xs)))
    ax.plot(positions, ys, "-", color="0.6")
    marks = {}                                           # status -> its points, one marker line each
    for x, p, y in zip(xs, positions, ys):
        status = _worst(r["status"] for r in at[x])
        marks.setdefault(status, []).append((p, y if math.isfinite(y) else 0))
        if status != "ok":
            ax.annotate(status, (p, y if math.isfinite(y) else 0), textcoords="offset points",
                        xytext=(0, 6), ha="center", fontsize=8)
    for status, points in marks.items():
        ax.plot([p for p, _ in points], [y for _, y in points], MARKERS[status], color="C0" if status == "ok" else "C3")
    if not numeric:
        ax.set_xticks(positions, [_tick(x, a, variables) for x in xs])
    ax.set_xlabel(label(a, variables))
    ax.set_ylabel(metric_label(metric))
