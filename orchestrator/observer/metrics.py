"""The metrics of a run, declared once: REGISTRY.

As libcosim declares its observers, each ``Metric`` says what it is (name, unit,
label in words, its column and format in the printed table), which signals of
the run it reads (``needs``, the names of SIGNALS and of the ANALYSES made from
them) and the function that computes it from an ``Observed`` run. Everything
that lists metrics derives from here: ``orchestrator.run``'s ``metrics`` and
the order of a run's JSON, the sweep spec's choices and table columns
(orchestrator.sweep.spec), the heat maps' labels (orchestrator.sweep.figures),
the table ``rdob run`` prints, and what the streamed sink keeps of the rows
(orchestrator.observer.sink). Adding a metric is one entry here.

A metric whose needs include an analysis (the periodogram, the harmonic fit:
the costly ones) is computed only when it is asked for, or when its analysis
is made anyway (a streamed run's CPSD file needs the periodogram); the others
come with every run. A metric has the same bits whichever others are asked.
"""
from __future__ import annotations

import functools
import math
from collections.abc import Callable, Collection, Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .results import ErrorWindow

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ..topologies import Topology

SIGNALS = {
    "e": "the error e = r - y [sensor V] at every step (the topology's signal e)",
    "u_p": "the plant's command u_p [V] at every step (the topology's signal u_p)",
    "resets": "the last value of every CgLp instance's reset_count",
    "volts": "the largest |value| of every signal its FMU declares in volts, and when",
    "status": "the outcome's evidence (orchestrator.observer.outcome.classify, from e and u_p)",
}
"""What a metric may read of a run (its ``needs``), as the in-memory run and the streamed sink keep it."""
ANALYSES = {
    "periodogram": "the one-sided periodogram of e after settling (results.power_spectrum)",
    "harmonic fit": "the joint least-squares fit of e after settling at the harmonics of f0 (results.harmonic_fit)",
}
"""The costly analyses of e: made only for a metric asked that needs one (or for the CPSD file)."""
RESET_MODEL, RESET_VARIABLE = "CgLp", "reset_count"
"""The instances whose resets are counted, and their output counting them."""
SERIES = ("e", "u_p")
"""The signals kept at every step (the others are folded into a value as the rows come)."""


@dataclass(frozen=True)
class Metric:
    """One metric: ``name`` (its key in a run's ``metrics``), ``unit`` (None: a count or a ratio),
    ``label`` in words for figures (with ``{key}`` for a keyed metric, a {field: label} for a
    metric of fields), ``needs`` (SIGNALS and ANALYSES), ``value(observed)``; ``heading`` and
    ``fmt`` (a format spec or a function of the value) of its column in ``rdob run``'s table
    (None: not printed); ``keyed`` for a {key: value} metric, one table column name.<key> per key
    (``indexed``: the keys are 1, 2, ..., every one up to the largest gets a column); ``fields``
    for a metric of fixed fields, columns name_<field>; ``applies(topology)``: whether a topology
    has it."""
    name: str
    unit: str | None
    label: str | Mapping[str, str]
    needs: frozenset[str]
    value: Callable[[Observed], Any]
    heading: str | None = None
    fmt: str | Callable[[Any], str] = ".4g"
    keyed: bool = False
    indexed: bool = False
    fields: tuple[str, ...] = ()
    applies: Callable[[Topology], bool] = lambda topology: True

    @property
    def costly(self) -> bool:
        """True when it needs an analysis: computed only when asked (or when that analysis is made anyway)."""
        return not self.needs.isdisjoint(ANALYSES)

    def columns(self) -> tuple[str, ...]:
        """Its table columns when it has fixed ones: itself, or name_<field> per field (keyed: none)."""
        if self.keyed:
            return ()
        return tuple(f"{self.name}_{f}" for f in self.fields) or (self.name,)

    def column_label(self, column: str) -> str:
        """The label of one of its table columns (name, name.<key> or name_<field>)."""
        if self.keyed:
            return self.label.format(key=column.partition(".")[2])
        if self.fields:
            return self.label.get(column[len(self.name) + 1:], column)
        return self.label


class Observed:
    """What the metrics read of one run: ``time`` and the SERIES at every step, ``step`` [s], ``f0``
    [Hz], ``resets`` {instance: count}, ``largest`` (outcome.largest_voltage's dict) and ``evidence``
    (outcome.classify's); the analyses of e are made on first use, once (results.ErrorWindow)."""

    def __init__(self, time: np.ndarray, e: np.ndarray, u_p: np.ndarray, step: float, f0: float,
                 resets: Mapping[str, int], largest: Mapping[str, Any], evidence: Mapping[str, Any]) -> None:
        self.time, self.e, self.u_p, self.step, self.f0 = time, e, u_p, step, f0
        self.resets, self.largest, self.evidence = dict(resets), dict(largest), dict(evidence)

    @functools.cached_property
    def error(self) -> ErrorWindow:
        return ErrorWindow(self.time, self.e, self.step, self.f0)


def _largest_text(value: Mapping[str, Any]) -> str:
    return f"{value['signal']} {value['value_v']:.4g}"


def _several_cglps(topology: Topology) -> bool:
    return len(reset_ports(topology)) > 1


def _has_cglp(topology: Topology) -> bool:
    return bool(reset_ports(topology))


def _m(name, unit, label, needs, value, **kw):
    return Metric(name, unit, label, frozenset(needs), value, **kw)


REGISTRY = (
    _m("rms_error_nm", "nm", "RMS tracking error [nm]", {"e"}, lambda o: o.error.rms,
       heading="RMS e [nm]", fmt=".2f"),
    _m("max_abs_error_nm", "nm", "largest |tracking error| [nm]", {"e"}, lambda o: o.error.max_abs,
       heading="max|e| [nm]", fmt=".2f"),
    _m("error_energy_below_200hz_nm2", "nm^2", "tracking error energy below 200 Hz [nm²]", {"e", "periodogram"},
       lambda o: o.error.energy_below, heading="E<200Hz [nm2]", fmt=".1f"),
    _m("error_energy_above_200hz_nm2", "nm^2", "tracking error energy above 200 Hz [nm²]", {"e", "periodogram"},
       lambda o: o.error.energy_above, heading="E>200Hz [nm2]", fmt=".1f"),
    _m("harmonics_nm2", "nm^2", "tracking error power at harmonic {key} of the reference [nm²]",
       {"e", "harmonic fit"}, lambda o: o.error.harmonics, keyed=True, indexed=True),
    _m("overtone_power_nm2", "nm^2", "tracking error power at the harmonics >= 2 [nm²]", {"e", "harmonic fit"},
       lambda o: o.error.overtone),
    _m("broadband_power_nm2", "nm^2", "tracking error power besides the harmonics [nm²]", {"e", "harmonic fit"},
       lambda o: o.error.broadband),
    _m("reset_count", None, "number of resets", {"resets"}, lambda o: sum(o.resets.values()),
       heading="resets", fmt="d", applies=_has_cglp),
    _m("clip_fraction", None, "fraction of time the amplifier clips", {"status"},
       lambda o: o.evidence["clip_fraction"], heading="clip [%]", fmt=".1%"),
    _m("growth_ratio", None, "error growth ratio (last / first window)", {"status"},
       lambda o: o.evidence["growth_ratio"]),
    _m("max_abs_u_p_v", "V", "largest |u_p| [V]", {"u_p"},
       lambda o: float(np.abs(o.u_p).max()) if o.u_p.size else 0.0, heading="max|u_p| [V]", fmt=".4g"),
    _m("largest_internal", "V", {"value_v": "largest internal signal [V]",
                                 "time_s": "time of the largest internal signal [s]"},
       {"volts"}, lambda o: o.largest, heading="largest signal [V]", fmt=_largest_text,
       fields=("signal", "value_v", "time_s")),
    _m("reset_counts", None, "number of resets of {key}", {"resets"}, lambda o: dict(o.resets),
       keyed=True, applies=_several_cglps),
)
"""Every metric, in the order of a run's ``metrics`` and of the sweep's columns."""
BY_NAME = {m.name: m for m in REGISTRY}


def check_names(names: Iterable[str]) -> set[str]:
    """The metric names asked (run's ``metrics``), each one of REGISTRY; ValueError naming an unknown one."""
    asked = set(names)
    unknown = sorted(asked - set(BY_NAME))
    if unknown:
        raise ValueError(f"unknown metric {unknown[0]!r} (metrics: {', '.join(BY_NAME)})")
    return asked


def chosen(topology: Topology | None, wanted: Collection[str] | None, made: Collection[str] = ()) -> list[Metric]:
    """The metrics a run of ``topology`` computes (None: whatever applies): every one it has when
    ``wanted`` is None, else the ones asked, the free ones and those of the analyses made anyway: the
    ones ``made`` and those of the metrics asked (asking for one energy gives the other)."""
    applies = None if topology is None else tuple(m.applies(topology) for m in REGISTRY)
    return list(_chosen(applies, None if wanted is None else frozenset(wanted), frozenset(made)))


@functools.lru_cache(maxsize=64)            # a sweep's points ask the same
def _chosen(applies: tuple[bool, ...] | None, wanted: frozenset[str] | None,
            made: frozenset[str]) -> tuple[Metric, ...]:
    """chosen, with ``applies`` whether each metric of REGISTRY applies to the topology (None: all)."""
    if wanted is not None:
        made = set(made).union(*(BY_NAME[name].needs & set(ANALYSES) for name in wanted))
    return tuple(m for i, m in enumerate(REGISTRY) if (applies is None or applies[i])
                 and (wanted is None or m.name in wanted or m.needs & set(ANALYSES) <= made))


def chosen_for_error(wanted: Collection[str] | None) -> list[Metric]:
    """The metrics of ``chosen`` that read e alone (spectral_analysis)."""
    return [m for m in chosen(None, wanted) if m.needs <= {"e", *ANALYSES}]


def compute(metrics: Iterable[Metric], observed: Observed) -> dict[str, Any]:
    """{name: value} of ``metrics`` on the run ``observed``, in REGISTRY order."""
    return {m.name: m.value(observed) for m in metrics}


def reset_ports(topology: Topology) -> list[str]:
    """The ports whose last value the metric 'resets' signal reads: <instance>.reset_count of every CgLp."""
    return [f"{name}.{RESET_VARIABLE}" for name, block in topology.blocks.items() if block.model == RESET_MODEL]


def ports_needed(topology: Topology) -> list[str]:
    """The instance ports the metrics read beyond the topology's recorded signals (their slots in the run)."""
    return reset_ports(topology)


def resets_of(last: Mapping[str, float]) -> dict[str, int]:
    """{instance: resets} from {<instance>.reset_count: its last value}."""
    return {port.split(".", 1)[0]: int(value) for port, value in last.items()}


# --- the metrics as table columns (the sweep's) -------------------------------------------------
def flat_columns() -> tuple[str, ...]:
    """The fixed columns of every metric, in order (a keyed metric has its columns per run)."""
    return tuple(c for m in REGISTRY for c in m.columns())


@functools.lru_cache(maxsize=4096)         # a sweep's table asks of every column of every row
def keyed_of(column: str) -> tuple[Metric, str] | None:
    """(metric, key) of a column name.<key> of a keyed metric (indexed: key 1, 2, ...), else None."""
    name, dot, key = column.partition(".")
    metric = BY_NAME.get(name)
    if not dot or metric is None or not metric.keyed or not key:
        return None
    if metric.indexed and not (key.isdigit() and int(key) >= 1):
        return None
    return metric, key


@functools.lru_cache(maxsize=4096)         # a sweep's every point has the same 166 harmonics' columns
def keyed_column(name: str, key: str) -> str:
    """The table column name.<key> of a keyed metric, one string object per name and key: a task's rows share
    them (pickled once per task)."""
    return f"{name}.{key}"


def owner(column: str) -> Metric | None:
    """The metric a table column comes from (itself, name_<field> or name.<key>), None for another column."""
    keyed = keyed_of(column)
    if keyed is not None:
        return keyed[0]
    for m in REGISTRY:
        if column in m.columns():
            return m
    return None


def as_columns(values: Mapping[str, Any]) -> dict[str, Any]:
    """A run's metrics as table columns: fields as name_<field>, keyed ones as name.<key>."""
    row = {}
    for name, value in values.items():
        metric = BY_NAME[name]
        if metric.fields:
            row |= {f"{name}_{k}": value.get(k) for k in metric.fields}
        elif metric.keyed:
            row |= {keyed_column(name, k): v for k, v in value.items()}
        else:
            row[name] = value
    return row


def label(column: str) -> str:
    """The label in words of a metric column, the column's name for another."""
    metric = owner(column)
    return column if metric is None else metric.column_label(column)


# --- the table of `rdob run` -----------------------------------------------------------------------
def table() -> tuple[tuple[str, str, str | Callable[[Any], str]], ...]:
    """(heading, metric, format) of the columns of `rdob run`'s table, in order."""
    return tuple((m.heading, m.name, m.fmt) for m in REGISTRY if m.heading)


def cell(value: Any, fmt: str | Callable[[Any], str]) -> str:
    """A metric's cell in `rdob run`'s table: '-' where it does not apply or has no settled data."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return fmt(value) if callable(fmt) else format(value, fmt).replace("%", "")


def spectral_analysis(time: ArrayLike, e: ArrayLike, Ts: float, ref_freq: float = 0.0,
                      wanted: Collection[str] | None = None) -> tuple[dict[str, Any],
                                                                     tuple[np.ndarray, np.ndarray] | None]:
    """(metrics, (f, cumulative power)) of the sensor-volt error e = r - y after settling
    (results.ErrorWindow): the metrics of REGISTRY that read e alone, ``wanted``
    (default all) and the free ones; the CPSD when the periodogram was made, else None."""
    observed = Observed(time, e, np.zeros(0), Ts, ref_freq, {}, {}, {})
    values = compute(chosen_for_error(wanted), observed)
    return values, observed.error.cpsd if observed.error.periodogram_made else None
