"""The ``rdob sweep`` spec: TOML read, checked and expanded into points.

    topology = "rdob1"              # or topologies = ["dob", "rdob1"]
    stop_time = 0.5                 # any experiment setting of `rdob run` (SETTINGS)
    metrics = ["rms_error_nm"]      # optional: the metric columns of the table (default: all)
    [set]                           # fixed overrides, as --set
    "cglp.omega_f" = 15708.0
    [grid]                          # every combination of these lists
    "cglp.gamma" = [0.0, 0.5, 0.9]
    seed = [0, 1, 2]
    [random]                        # optional: n draws, reproducible from draw_seed
    n = 50
    draw_seed = 1
    "cglp.dwell_time" = { low = 0.0, high = 0.005 }
    "cglp.omega_r" = { low = 300.0, high = 3000.0, log = true }

The points are every topology x every grid combination x every random draw
(the n draws are made once, in the order the ranges are written, and shared
by all grid combinations). A name with a dot is an instance parameter,
checked against the topology's blocks and the FMU's model description; a
name without one is an experiment setting. Every error is a SpecError whose
one-line message starts with the key.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ..defaults import DEFAULTS
from ..observer import metrics as registry
from ..topologies import choices

try:
    import tomllib
except ModuleNotFoundError:          # Python 3.10
    import tomli as tomllib

if TYPE_CHECKING:
    from collections.abc import Collection, Mapping
    from pathlib import Path

    from fmpy.model_description import ModelDescription, ModelVariable

    from ..topologies import Topology


class SpecError(ValueError):
    """A bad spec; the message is one line that names the key."""


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SpecError(f"{key}: {value!r} is not a finite number")
    return value


def _positive(key: str, value: Any) -> float:
    if _number(key, value) <= 0:
        raise SpecError(f"{key}: {value!r} must be > 0")
    return value


def _non_negative(key: str, value: Any) -> float:
    if _number(key, value) < 0:
        raise SpecError(f"{key}: {value!r} must be >= 0")
    return value


def _seed(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise SpecError(f"{key}: {value!r} must be an integer >= 0")
    return value


def _bool(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise SpecError(f"{key}: {value!r} is not true or false")
    return value


def _master(key: str, value: Any) -> str:
    if value not in ("gauss-seidel", "jacobi"):
        raise SpecError(f"{key}: {value!r} is not 'gauss-seidel' or 'jacobi'")
    return value


SETTINGS = {"stop_time": _positive, "ref_freq": _non_negative, "ref_amp": _number, "noise": _non_negative,
            "seed": _seed, "hysteresis": _bool, "native": _bool, "master": _master, "step": _positive,
            "bound": _positive}
"""The experiment settings of ``rdob run`` (keyword arguments of orchestrator.run) and their checks."""
RUN_DEFAULTS = {**DEFAULTS, "native": False}

METRICS = registry.flat_columns()
"""The metric columns of fixed name (orchestrator.observer.metrics.REGISTRY, largest_internal flattened as
largest_internal_<field>); a keyed metric's columns are <metric>.<key> (the harmonics' powers harmonics_nm2.<k>,
every CgLp's resets reset_counts.<instance>) in every table besides (orchestrator.sweep.runner.columns)."""

HARMONICS = "harmonics_nm2"
"""The nested metric {k: power}: one column per harmonic in the table, harmonics_nm2.1, .2, ... (as many as
the row with the most; empty where a point has fewer, e.g. at a higher reference frequency)."""
KEYED = tuple(m.name for m in registry.REGISTRY if m.keyed)
"""The keyed metrics (harmonics_nm2, reset_counts): asking for one asks for every key's column."""


ALL_METRICS = METRICS + KEYED
"""What a spec that names no metrics gets: every metric column and every key of the keyed ones."""

TOP_KEYS = {"topology", "topologies", "set", "grid", "random", "metrics"} | set(SETTINGS)
RANDOM_KEYS = {"n", "draw_seed"}
RANGE_KEYS = {"low", "high", "log"}


@dataclass
class Spec:
    raw: dict[str, Any]                             # the TOML as read
    topologies: list[str]
    settings: dict[str, Any]                        # top-level experiment settings
    fixed: dict[str, Any]                           # [set]: name -> value
    grid: dict[str, list[Any]]                      # name -> list of values
    ranges: dict[str, tuple[float, float, bool]] = field(default_factory=dict)   # name -> (low, high, log)
    n: int = 0
    draw_seed: int = 0
    metrics: tuple[str, ...] = ALL_METRICS          # as asked: METRICS names, keyed metrics [.key]

    def wants(self, column: str) -> bool:
        """True when the table keeps the metric column ``column`` (harmonics_nm2 asks for every .k)."""
        keyed = registry.keyed_of(column)
        return column in self.metrics or (keyed is not None and keyed[0].name in self.metrics)

    @property
    def swept(self) -> list[str]:
        """The swept names, grid first, in the order written."""
        return list(self.grid) + list(self.ranges)

    @property
    def columns(self) -> list[str]:
        """The parameter columns: top-level settings, [set], then the swept names, as written."""
        return list(self.settings) + list(self.fixed) + self.swept


def load(path: str | Path) -> Spec:
    """Read and check the structure of the spec at ``path`` (the instance parameters are
    checked against the FMUs by ``check_parameters``)."""
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not TOML: {exc}") from None
    return parse(raw)


def parse(raw: dict[str, Any]) -> Spec:
    """A Spec from the TOML's dict."""
    unknown = [k for k in raw if k not in TOP_KEYS and "." not in k]
    if unknown:
        raise SpecError(f"{unknown[0]}: unknown key (top-level keys: {', '.join(sorted(TOP_KEYS))})")
    dotted = [k for k in raw if "." in k]
    if dotted:
        raise SpecError(f"{dotted[0]}: instance parameters go under [set], [grid] or [random]")
    if "topology" in raw and "topologies" in raw:
        raise SpecError("topologies: give topology or topologies, not both")
    if "topologies" in raw:
        topologies = raw["topologies"]
        if not isinstance(topologies, list) or not topologies:
            raise SpecError("topologies: must be a non-empty list of topology names")
        key = "topologies"
    else:
        topologies, key = [raw.get("topology", "rdob1")], "topology"
    for name in topologies:
        if name not in choices():
            raise SpecError(f"{key}: unknown topology {name!r} (choose from {', '.join(choices())})")
    if len(set(topologies)) != len(topologies):
        raise SpecError(f"{key}: a topology is listed twice")
    settings = {k: SETTINGS[k](k, v) for k, v in raw.items() if k in SETTINGS}

    fixed = _table(raw, "set")
    for name, value in fixed.items():
        if "." not in name:
            raise SpecError(f"set.{name}: [set] holds instance parameters (inst.param); "
                            f"experiment settings are top-level keys")
        _value(f"set.{name}", value)

    grid = _table(raw, "grid")
    for name, values in grid.items():
        if not isinstance(values, list):
            raise SpecError(f"grid.{name}: must be a list of values")
        if not values:
            raise SpecError(f"grid.{name}: empty grid")
        for value in values:
            _value(f"grid.{name}", value)
        if len({_canonical(v) for v in values}) != len(values):
            raise SpecError(f"grid.{name}: a value is listed twice")

    random = _table(raw, "random")
    ranges, n, draw_seed = {}, 0, 0
    if random:
        if "n" not in random:
            raise SpecError("random.n: missing (the number of draws)")
        n = random["n"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise SpecError(f"random.n: {n!r} must be an integer >= 1")
        draw_seed = _seed("random.draw_seed", random.get("draw_seed", 0))
        for name, box in random.items():
            if name in RANDOM_KEYS:
                continue
            ranges[name] = _range(f"random.{name}", box)
        if not ranges:
            raise SpecError("random: no range to draw (name = { low = ..., high = ... })")

    seen = {}
    for section, names in (("top level", settings), ("set", fixed), ("grid", grid), ("random", ranges)):
        for name in names:
            if name in seen:
                raise SpecError(f"{section}.{name}: already given in {seen[name]}")
            seen[name] = section
    for section, names in (("grid", grid), ("random", ranges)):
        for name in names:
            if "." not in name and name not in SETTINGS:
                raise SpecError(f"{section}.{name}: unknown experiment setting (settings: "
                                f"{', '.join(SETTINGS)}; instance parameters are inst.param)")
    for name in grid:
        if name in SETTINGS:
            for value in grid[name]:
                SETTINGS[name](f"grid.{name}", value)
    for name, (low, high, _) in ranges.items():
        if name in SETTINGS:
            if SETTINGS[name] in (_bool, _master):
                raise SpecError(f"random.{name}: cannot be drawn from a range")
            for value in (low, high):
                SETTINGS[name](f"random.{name}", value)

    metrics = raw.get("metrics", list(ALL_METRICS))
    if not isinstance(metrics, list) or not metrics:
        raise SpecError("metrics: must be a non-empty list of metric names")
    wanted = []
    for name in metrics:
        metric = registry.BY_NAME.get(name) if isinstance(name, str) else None
        expanded = list(metric.columns()) if metric is not None and metric.fields else [name]
        for m in expanded:
            if m not in ALL_METRICS and not (isinstance(m, str) and registry.keyed_of(m) is not None):
                raise SpecError(f"metrics: unknown metric {name!r} (metrics: {', '.join(METRICS)}, "
                                f"{HARMONICS} for every harmonic's power, {HARMONICS}.<k> for one, "
                                f"reset_counts for every CgLp's resets, reset_counts.<instance> for one)")
            if m not in wanted:
                wanted.append(m)
    return Spec(raw, list(topologies), settings, fixed, grid, ranges, n, draw_seed, tuple(wanted))


def _table(raw: Mapping[str, Any], name: str) -> dict[str, Any]:
    table = raw.get(name, {})
    if not isinstance(table, dict):
        raise SpecError(f"{name}: must be a table ([{name}])")
    return table


def _value(key: str, value: Any) -> bool | str | float:
    if isinstance(value, (bool, str)):
        return value
    return _number(key, value)


def _range(key: str, box: Any) -> tuple[float, float, bool]:
    if not isinstance(box, dict):
        raise SpecError(f"{key}: a range is {{ low = ..., high = ... }} (optional log = true)")
    extra = set(box) - RANGE_KEYS
    if extra:
        raise SpecError(f"{key}.{sorted(extra)[0]}: unknown range key (low, high, log)")
    for side in ("low", "high"):
        if side not in box:
            raise SpecError(f"{key}: bad range: missing {side}")
        _number(f"{key}.{side}", box[side])
    low, high, log = box["low"], box["high"], box.get("log", False)
    if not isinstance(log, bool):
        raise SpecError(f"{key}.log: {log!r} is not true or false")
    if not low < high:
        raise SpecError(f"{key}: bad range: low = {low!r} is not below high = {high!r}")
    if log and low <= 0:
        raise SpecError(f"{key}: bad range: log = true needs low > 0 (low = {low!r})")
    return low, high, log


def parameter_names(spec: Spec) -> list[tuple[str, str, str]]:
    """[(section key, instance, parameter)] of every dotted name in the spec."""
    names = []
    for section, table in (("set", spec.fixed), ("grid", spec.grid), ("random", spec.ranges)):
        for name in table:
            if "." not in name:                   # an experiment setting
                continue
            instance, parameter = name.split(".", 1)
            names.append((f"{section}.{name}", instance, parameter))
    return names


def check_parameters(spec: Spec, topologies: Mapping[str, Topology],
                     descriptions: Mapping[str, ModelDescription]) -> dict[str, ModelVariable]:
    """Every inst.param of the spec names an instance of every topology and a parameter of its
    FMU's model description. ``topologies`` = {name: Topology}; ``descriptions`` = {model: md}.
    Returns {name: model variable} of the names (for their types, descriptions and units)."""
    met = {}
    for key, instance, parameter in parameter_names(spec):
        for name in spec.topologies:
            topo = topologies[name]
            if instance not in topo.blocks:
                raise SpecError(f"{key}: no instance '{instance}' in topology '{name}' "
                                f"(has: {', '.join(topo.blocks)})")
            model = topo.blocks[instance].model
            variables = {v.name: v for v in descriptions[model].modelVariables if v.causality == "parameter"}
            if parameter not in variables:
                raise SpecError(f"{key}: {model} (instance '{instance}' of '{name}') has no parameter "
                                f"'{parameter}' (parameters: {', '.join(variables)})")
            variable = variables[parameter]
            met[key.split(".", 1)[1]] = variable
            section = key.split(".", 1)[0]
            values = {"set": [spec.fixed.get(key[4:])], "grid": spec.grid.get(key[5:], []),
                      "random": list(spec.ranges.get(key[7:], ())[:2])}[section]
            for value in values:
                if (variable.type == "Boolean") != isinstance(value, bool) or isinstance(value, str) \
                        or (variable.type == "Integer" and not isinstance(value, int)):
                    raise SpecError(f"{key}: {value!r} is not a {variable.type} value")
    return met


def _canonical(value: Any) -> bool | str | float:
    """A value as hashed: numbers as floats (0 and 0.0 are one point), bools and strings as they are."""
    if isinstance(value, bool) or isinstance(value, str):
        return value
    return float(value)


@dataclass
class Point:
    index: int
    topology: str
    values: dict[str, Any]                  # column name (as written) -> value
    settings: dict[str, Any]                # every keyword setting of orchestrator.run, defaults filled in
    overrides: dict[str, dict[str, Any]]    # instance -> {parameter: value}
    point_id: str


def draws(spec: Spec, integer: Collection[str] = ()) -> dict[str, list[float | int]]:
    """{name: [n values]} drawn from draw_seed, one range after the other as written;
    names in ``integer`` are drawn as integers in [low, high]."""
    import numpy as np

    from components.model import detmath
    rng = np.random.default_rng(spec.draw_seed)
    out = {}
    for name, (low, high, log) in spec.ranges.items():
        u = rng.random(spec.n)
        if name in integer:
            out[name] = [int(min(high, math.floor(low + x * (high - low + 1)))) for x in u]
        elif log:       # detmath's exp and log: the same draws whatever the machine's libm
            lo, hi = detmath.log(low), detmath.log(high)
            out[name] = [detmath.exp(lo + x * (hi - lo)) for x in u.tolist()]
        else:
            out[name] = [float(low + x * (high - low)) for x in u]
    return out


def points(spec: Spec, integer: Collection[str] = (), native: bool = RUN_DEFAULTS["native"]) -> list[Point]:
    """Every point of the spec, in order: topologies, then grid combinations (the last name
    varying fastest), then random draws; ``native`` where the spec does not set it."""
    drawn = draws(spec, integer)
    combos = list(itertools.product(*spec.grid.values())) if spec.grid else [()]
    randoms = [{name: drawn[name][i] for name in drawn} for i in range(spec.n)] if spec.ranges else [{}]
    out = []
    for topology in spec.topologies:
        for combo in combos:
            for draw in randoms:
                values = {**spec.settings, **spec.fixed, **dict(zip(spec.grid, combo)), **draw}
                settings = {**RUN_DEFAULTS, "native": native}
                overrides = {}
                for name, value in values.items():
                    if "." in name:
                        instance, parameter = name.split(".", 1)
                        overrides.setdefault(instance, {})[parameter] = value
                    else:
                        settings[name] = value
                out.append(Point(len(out), topology, values, settings, overrides,
                                 point_id(topology, settings, overrides)))
    return out


def point_id(topology: str, settings: Mapping[str, Any], overrides: Mapping[str, Mapping[str, Any]]) -> str:
    """The hash of a point's parameters: the topology, every setting, every override."""
    identity = {"topology": topology, "settings": {k: _canonical(v) for k, v in settings.items()},
                "overrides": {i: {p: _canonical(v) for p, v in params.items()} for i, params in overrides.items()}}
    text = json.dumps(identity, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]
