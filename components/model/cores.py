"""Each FMU's numeric core, built from its FMI parameters and stepped as the FMU
steps it: the one place where parameter names meet the cores.

``INTERFACES`` holds one table per model: its parameters (default, unit,
description), inputs and outputs (unit, description, the inputs an output
depends on now). The pythonfmu slaves (components/fmi) declare their variables
from it and hold the ``Core`` built here; the native FMUs' variable tables are
generated from those slaves (components/packaging/native_build.py);
``orchestrator.cosim.core_loop`` (a topology evaluated on the cores alone, the
tests' reference) and the checks of ``rdob run`` / ``rdob export-ssp``
(every instance's parameters validated before anything runs) use ``make``.
No FMI and no pythonfmu here.

A ``Core`` has ``inputs`` and ``outputs`` (names), ``feedthrough``
({output: inputs it depends on}), ``Ts`` (the sampling period [s], None for the
continuous plant) and ``k`` (the steps committed); ``output(name, u)`` for the
inputs u(k) ({name: value}) at sample k without committing, ``advance(u, dt)``,
which commits sample k and holds u over dt [s] (a whole number of Ts for the
discrete blocks), and for those ``commit(u, n)``, n samples. ``snapshot`` /
``restore`` and ``nonfinite_state`` let an FMU refuse a step that would make a
state Inf or NaN and keep the state it had.
"""
from __future__ import annotations

import inspect
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from . import paper
from .cglp import CgLp
from .lti import MAX_ORDER, DiscreteTF, padded, z_inverse
from .plant import PiezoPlant, nominal_tf
from .sources import Reference, Sum
from .validation import positive, step_count


class Parameter(NamedTuple):
    """An FMI parameter: the default's type (bool, int, float) is its FMI type (Boolean, Integer, Real)."""
    default: bool | int | float
    unit: str | None
    description: str


class Port(NamedTuple):
    """An input, or an output with the inputs it depends on at the same instant and its type (int: Integer)."""
    unit: str | None
    description: str
    depends_on: tuple[str, ...] = ()
    kind: type = float


@dataclass(frozen=True)
class Interface:
    """The variables of one model, in the order of their value references."""
    parameters: dict[str, Parameter]
    inputs: dict[str, Port]
    outputs: dict[str, Port]

    @property
    def discrete(self) -> bool:
        """Sampled at Ts (the plant is not)."""
        return "Ts" in self.parameters


DEFAULT_TF = {"HinfController": z_inverse(*paper.hinf_controller()), "LinearFilter": z_inverse(*paper.q_filter())}
"""Default (b, a) of the filter FMUs: C of eq. eq_controller1 and Q of eq. Q-filter."""

SAMPLED = {"Ts": Parameter(paper.TS, "s", "Sampling period of the discrete block")}

CGLP_PARAMETERS = {   # the paper's config-1 (section 5.4)
    "omega_r": Parameter(paper.CGLP_CONFIG1["omega_r"], "rad/s", "SORE corner frequency"),
    "zeta_r": Parameter(paper.CGLP_CONFIG1["zeta_r"], None, "SORE damping"),
    "omega_f": Parameter(paper.CGLP_CONFIG1["omega_f"], "rad/s", "Lead termination frequency"),
    "alpha": Parameter(paper.CGLP_ALPHA, None, "Lead zero offset, omega_ra = alpha*omega_r"),
    "gamma": Parameter(0.0, None, "Reset factor: x_R -> gamma*x_R (0 = full reset)"),
    # the trigger and the discretisation (components/model/reset_element.py); 0 / false: off
    "reset_band": Parameter(0.0, "V",
                            "Reset band delta: reset when the input enters [-delta, delta] (0: zero crossing)"),
    "dwell_time": Parameter(0.0, "s", "No reset less than dwell_time after the last reset"),
    "reset_period": Parameter(0.0, "s", "Fixed-instant resets every reset_period (0: off; else >= Ts)"),
    "reset_phase": Parameter(0.0, "s", "First fixed reset instant, from the start time"),
    "external_reset": Parameter(False, None, "The trigger watches input u_reset instead of u"),
    "method": Parameter(0, None, "0: exact between samples, resets inside the sample; 1: sampled (trapezoid)"),
}

PLANT_KEYWORDS = {"bw_alpha": "alpha", "bw_beta": "beta", "bw_gamma": "gamma"}
"""FMI name -> PiezoPlant keyword, where the two differ."""
_PLANT_DEFAULTS = {name: p.default for name, p in inspect.signature(PiezoPlant).parameters.items()}
PLANT_PARAMETERS = {   # the defaults are PiezoPlant's own
    name: Parameter(_PLANT_DEFAULTS[PLANT_KEYWORDS.get(name, name)], unit, text) for name, unit, text in (
        ("u_max", "V", "Amplifier limit; the input saturates at +-u_max"),
        ("hysteresis", None, "Bouc-Wen hysteresis on (false: linear plant P_n)"),
        ("bw_alpha", None, "Bouc-Wen alpha (dh/du gain)"),
        ("bw_beta", "1/V", "Bouc-Wen beta"),
        ("bw_gamma", "1/V", "Bouc-Wen gamma, |gamma| <= beta"),
        ("asymmetry", None, "Loop asymmetry: alpha*(1 +- asymmetry) rising/falling"),
        ("noise_std", "V", "Sensor noise standard deviation (1e-4 V = 0.5 nm)"),
        ("seed", None, "Seed of the sensor noise"),
        # the amplifier and the plant mismatch (components/model/plant.py); 0: off, the paper's plant
        ("amp_bandwidth", "Hz", "Amplifier bandwidth: pole 2 pi amp_bandwidth rad/s (0: ideal)"),
        ("slew_rate", "V/s", "Amplifier slew-rate limit on the clipped command (0: unlimited)"),
        ("gain_error", None, "Plant gain error: P = (1 + gain_error) P_n M, > -1"),
        ("mode_frequency", "Hz", "Extra mode M(s) not in P_n: its frequency"),
        ("mode_damping", None, "Extra mode M(s): damping of its poles"),
        ("mode_gain", None, "Extra mode M(s): peak |M| = 1 + mode_gain at mode_frequency (0: off)"),
    )}
# P_n of eq. plantnominal, as printed: K (s^2 + z1 s + z0) / ((s^2 + a1 s + a0)(s^2 + b1 s + b0))
PLANT_NOMINAL = {
    "Pn_K": Parameter(float(paper.P_N_GAIN), None, "P_n gain K (eq. plantnominal)"),
    "Pn_z1": Parameter(float(paper.P_N_ZEROS[0][1]), "rad/s", "P_n zeros: s^2 + z1 s + z0"),
    "Pn_z0": Parameter(float(paper.P_N_ZEROS[0][2]), "rad2/s2", "P_n zeros: s^2 + z1 s + z0"),
    "Pn_a1": Parameter(float(paper.P_N_POLES[0][1]), "rad/s", "P_n first mode: s^2 + a1 s + a0"),
    "Pn_a0": Parameter(float(paper.P_N_POLES[0][2]), "rad2/s2", "P_n first mode: s^2 + a1 s + a0"),
    "Pn_b1": Parameter(float(paper.P_N_POLES[1][1]), "rad/s", "P_n second mode: s^2 + b1 s + b0"),
    "Pn_b0": Parameter(float(paper.P_N_POLES[1][2]), "rad2/s2", "P_n second mode: s^2 + b1 s + b0"),
    "sensor_gain": Parameter(float(paper.SENSOR_GAIN), "V/um", "Capacitive sensor sensitivity"),
}
_FMI_NAMES = {key: name for name, key in PLANT_KEYWORDS.items()}
_CORE_NAME = re.compile(r"\b(%s)\b" % "|".join(_FMI_NAMES))

_REFERENCE_DEFAULTS = {name: p.default for name, p in inspect.signature(Reference).parameters.items()}
REFERENCE_PARAMETERS = {   # the defaults are Reference's own: the paper's 30 Hz sine
    name: Parameter(_REFERENCE_DEFAULTS[name], unit, text) for name, unit, text in (
        ("amplitude", "V", "Sine amplitude (sensor volts; 0.2 V = 1 um)"),
        ("frequency", "Hz", "Sine frequency"),
        ("offset", "V", "Constant offset"),
        ("phase", "rad", "Sine phase at t = 0"),
        ("step_height", "V", "Height of an added step"),
        ("step_time", "s", "Time at which the step starts"),
    )}

SUM_INPUTS = ("u1", "u2", "u3", "u4")


def _filter_parameters(model: str) -> dict[str, Parameter]:
    """b[i], a[i] (i = 0..MAX_ORDER) of the u path, and for LinearFilter b_b[i], a_b[i] of the u_b path (F_b = 0)."""
    b, a = DEFAULT_TF[model]
    paths = [("u", {"b": b, "a": a})]
    if model == "LinearFilter":
        paths.append(("u_b", {"b_b": [0.0], "a_b": [1.0]}))
    return {f"{c}[{i}]": Parameter(v, None, f"{'numerator' if c.startswith('b') else 'denominator'} "
                                            f"coefficient of z^-{i} on the {path} path")
            for path, coefficients in paths for c, values in coefficients.items() for i, v in enumerate(padded(values))}


# y(k) never depends on u_b(k): that path is strictly proper by construction
_FILTER_OUTPUT = {"y": Port("V", "Filter output", ("u",))}
INTERFACES = {
    "PiezoPlant": Interface(
        {**PLANT_PARAMETERS, **PLANT_NOMINAL},
        {"u": Port("V", "Amplifier voltage")},
        {"y": Port("V", "Sensor voltage, with noise"),
         "displacement": Port("um", "Displacement, without noise"),
         "h": Port("V", "Hysteresis disturbance over the coming step", ("u",)),
         "u_amp": Port("V", "Amplifier output voltage at t_k: clipped, slew-limited, after its pole (what a DOB "
                            "measures)", ("u",))}),
    "HinfController": Interface(
        {**SAMPLED, **_filter_parameters("HinfController")},
        {"u": Port("V", "Filter input")},
        _FILTER_OUTPUT),
    "LinearFilter": Interface(
        {**SAMPLED, **_filter_parameters("LinearFilter")},
        {"u": Port("V", "Filter input"), "u_b": Port("V", "Second input, strictly proper path F_b(z)")},
        _FILTER_OUTPUT),
    "CgLp": Interface(
        {**SAMPLED, **CGLP_PARAMETERS},
        {"u": Port("V", "Reset element input; the trigger watches it unless external_reset"),
         "u_reset": Port("V", "Reset trigger signal, watched instead of u when external_reset")},
        {"y": Port("V", "Element output", ("u", "u_reset")),
         "reset_count": Port(None, "Number of resets so far", ("u", "u_reset"), int)}),
    "Sum": Interface(
        {**SAMPLED, **{f"sign{i}": Parameter(s, None, f"Weight of input u{i} (+1, -1 or 0)")
                       for i, s in enumerate(Sum.DEFAULT_SIGNS, start=1)}},
        {name: Port("V", f"Summand {i}") for i, name in enumerate(SUM_INPUTS, start=1)},
        {"y": Port("V", "Weighted sum", SUM_INPUTS)}),
    "Reference": Interface(
        {**SAMPLED, **REFERENCE_PARAMETERS},
        {},
        {"y": Port("V", "Reference signal")}),
}


def interface(model: str) -> Interface:
    """The table of ``model``; ValueError for a model without a core."""
    try:
        return INTERFACES[model]
    except KeyError:
        raise ValueError(f"no numeric core for model {model}") from None


def defaults(model: str) -> dict[str, bool | int | float]:
    """{FMI parameter name: default} of ``model``, typed as the parameter (Parameter)."""
    return {name: p.default for name, p in interface(model).parameters.items()}


def state_nominals(model: str, p: Mapping[str, Any]) -> tuple[float, ...]:
    """Nominal magnitude of each Model Exchange state of ``model`` (the ``nominal`` attribute, an
    importer's absolute tolerance rtol * nominal): the size a state reaches for an input of its
    scale. CgLp (an input of 1 V) of eq. Arhocglp: x_R 1 and omega_r, the lead's x_L 1/omega_f^2
    and 1/omega_f, or 1 / |c_i| where less (c = C_r: y is ~1 V and an error of the nominal in x_i shows
    in y as c_i times it; y = C_r x nearly cancels x_R[0] against x_L, c_0 = (omega_f / omega_ra)^2).
    components/native/models/cglp.c repeats these operations. The other models have no continuous
    state (PiezoPlant's Model Exchange is the held-input closed form between its samples): ()."""
    if model != "CgLp":
        return ()
    w_f, w_ra, zeta = float(p["omega_f"]), float(p["alpha"]) * float(p["omega_r"]), float(p["zeta_r"])
    wf2, w_ra2 = w_f * w_f, w_ra * w_ra   # C_r of eq. Arhocglp, as cglp.c's output_row multiplies it
    c = (wf2 / w_ra2, 0.0, wf2 - wf2 * wf2 / w_ra2, 2.0 * wf2 * zeta / w_ra - 2.0 * wf2 * w_f / w_ra2)
    sizes = (1.0, float(p["omega_r"]), 1.0 / (w_f * w_f), 1.0 / w_f)
    return tuple(1.0 / abs(ci) if abs(ci) * size > 1.0 else size for ci, size in zip(c, sizes))


def make_plant(p: Mapping[str, Any]) -> PiezoPlant:
    """PiezoPlant core from FMI parameters ``p`` (all of the PiezoPlant table's names)."""
    try:
        nominal = nominal_tf(*(p[n] for n in ("Pn_K", "Pn_z1", "Pn_z0", "Pn_a1", "Pn_a0", "Pn_b1", "Pn_b0")))
        return PiezoPlant(nominal=nominal, sensor_gain=p["sensor_gain"],
                          **{PLANT_KEYWORDS.get(name, name): p[name] for name in PLANT_PARAMETERS})
    except ValueError as exc:     # the core says 'alpha', the FMU's parameter is 'bw_alpha'
        raise ValueError(_CORE_NAME.sub(lambda m: _FMI_NAMES[m.group(1)], str(exc))) from None


def make_filters(coefficients: Mapping[str, list[float]], name: str,
                 second_input: bool) -> tuple[DiscreteTF, ...]:
    """(F,) or (F, F_b) of a filter FMU from {"b": [...], "a": [...], "b_b": ..., "a_b": ...}."""
    main = DiscreteTF(coefficients["b"], coefficients["a"], name=f"{name} (u path)")
    if not second_input:
        return (main,)
    if coefficients["b_b"][0] != 0.0:
        raise ValueError(f"{name}: b_b[0] = {coefficients['b_b'][0]:g} must be 0, the u_b "
                         f"path has no direct feedthrough (it closes the DOB loop)")
    return main, DiscreteTF(coefficients["b_b"], coefficients["a_b"], name=f"{name} (u_b path)")


def make_cglp(p: Mapping[str, Any], Ts: float) -> CgLp:
    """CgLp core from FMI parameters ``p`` (all of CGLP_PARAMETERS' names) at Ts [s]."""
    return CgLp(Ts=Ts, **{n: p[n] for n in CGLP_PARAMETERS})


# ------------------------------------------------------------------ stepping
Log = Callable[[str], Any]
"""Where a core tells its discrete events (one line each), e.g. an FMU's log."""


def _nonfinite(states: Iterable[tuple[str, str, Sequence[float]]]) -> str | None:
    """'the <name>[i]<where> (= x)' of the first state x that is not finite, or None."""
    for name, where, values in states:
        for i, x in enumerate(values):
            if not math.isfinite(x):
                return f"the {name}[{i}]{where} (= {x})"
    return None


class Core:
    """The common part: the table's names, Ts (None: continuous) and k, the steps committed."""

    def __init__(self, model: str, p: Mapping[str, Any], start_time: float = 0.0) -> None:
        table = INTERFACES[model]
        self.inputs = tuple(table.inputs)
        self.outputs = tuple(table.outputs)
        self.feedthrough = {name: port.depends_on for name, port in table.outputs.items()}
        self.Ts = float(p["Ts"]) if table.discrete else None    # make refuses Ts <= 0; an FMU takes it as set
        self.k = 0
        self.start_time = start_time

    @property
    def time(self) -> float:
        """Time [s] of step k."""
        raise NotImplementedError

    def output(self, name: str, u: Mapping[str, float], frac: float = 0.0) -> float:
        """Output ``name`` for the inputs u, read frac samples after step k (0 <= frac < 1: a discrete
        block between sample instants, where only CgLp's reset_count moves, at its fixed reset instants)."""
        raise NotImplementedError

    def advance(self, u: Mapping[str, float], dt: float, log: Log | None = None) -> None:
        """Commit step k and hold u over dt [s]; ``log`` gets a line for each discrete event."""
        raise NotImplementedError

    def snapshot(self) -> Any:
        """Everything ``advance`` changes, or None (no state an input can make non-finite)."""
        return None

    def restore(self, saved: Any) -> None:
        raise NotImplementedError

    def nonfinite_state(self) -> str | None:
        """The name of a state that is not finite, with its value, or None."""
        return None


class SampledCore(Core):
    """A discrete block: k counts samples of Ts from start_time."""

    @property
    def time(self) -> float:
        return self.start_time + self.k * self.Ts

    def advance(self, u: Mapping[str, float], dt: float, log: Log | None = None) -> None:
        """Commit sample k and hold u over dt [s], a whole number of Ts."""
        self.commit(u, step_count(dt, self.Ts), log)

    def commit(self, u: Mapping[str, float], n: int, log: Log | None = None) -> None:
        """Commit n samples with u held (a stateless block only counts them)."""
        self.k += n


class PlantCore(Core):
    def __init__(self, model: str, p: Mapping[str, Any], start_time: float = 0.0) -> None:
        super().__init__(model, p, start_time)
        self.core = make_plant(p)
        self.core.to_rest(start_time)
        self._cache = (None, None)        # (k, u), core.outputs(u): y, displacement and h are read one by one

    @property
    def time(self) -> float:
        return self.core.time

    def output(self, name: str, u: Mapping[str, float], frac: float = 0.0) -> float:
        v = u.get("u", 0.0)
        if name == "u_amp":
            return self.core.amplifier(v)
        key = (self.k, v)
        if self._cache[0] != key:
            self._cache = (key, self.core.outputs(v))
        return self._cache[1][self.outputs.index(name)]

    def advance(self, u: Mapping[str, float], dt: float, log: Log | None = None) -> None:
        self.core.step(u.get("u", 0.0), dt)
        self.k += 1


class FilterCore(SampledCore):
    def __init__(self, model: str, p: Mapping[str, Any], name: str, start_time: float = 0.0) -> None:
        super().__init__(model, p, start_time)
        second = model == "LinearFilter"
        names = ("b", "a", "b_b", "a_b") if second else ("b", "a")
        coefficients = {c: [float(p[f"{c}[{i}]"]) for i in range(MAX_ORDER + 1)] for c in names}
        self.paths = make_filters(coefficients, name, second)

    def output(self, name: str, u: Mapping[str, float], frac: float = 0.0) -> float:
        y = self.paths[0].output(u.get("u", 0.0))
        if len(self.paths) > 1:
            y += self.paths[1].output(u.get("u_b", 0.0))
        return y

    def commit(self, u: Mapping[str, float], n: int, log: Log | None = None) -> None:
        main, *second = self.paths
        for _ in range(n):
            main.update(u.get("u", 0.0))
            if second:
                second[0].update(u.get("u_b", 0.0))
        self.k += n

    def snapshot(self) -> Any:
        return self.k, [list(f.state) for f in self.paths]

    def restore(self, saved: Any) -> None:
        self.k, states = saved
        for f, state in zip(self.paths, states):
            f.state[:] = state

    def nonfinite_state(self) -> str | None:
        return _nonfinite(("state x", f" of the {path} path", f.state) for f, path in zip(self.paths, ("u", "u_b")))


class CgLpCore(SampledCore):
    def __init__(self, model: str, p: Mapping[str, Any], start_time: float = 0.0) -> None:
        super().__init__(model, p, start_time)
        self.core = make_cglp(p, self.Ts)

    def output(self, name: str, u: Mapping[str, float], frac: float = 0.0) -> float:
        e, r = u.get("u", 0.0), u.get("u_reset", 0.0)
        return self.core.output(e, r) if name == "y" else self.core.pending_resets(e, r, frac)

    def commit(self, u: Mapping[str, float], n: int, log: Log | None = None) -> None:
        """n samples; ``log`` gets a line for each reset, at the sample it counts from."""
        e, r = u.get("u", 0.0), u.get("u_reset", 0.0)
        for _ in range(n):
            count = self.core.reset_count
            self.core.update(e, r)
            if log is not None:
                for number in range(count + 1, self.core.reset_count + 1):
                    log(f"reset #{number} at t = {self.time:.6f} s (input {e:.4g})")
            self.k += 1

    def snapshot(self) -> Any:
        return self.k, self.core.snapshot()

    def restore(self, saved: Any) -> None:
        self.k, core = saved
        self.core.restore(core)

    def nonfinite_state(self) -> str | None:
        return _nonfinite((("SORE state x", "", self.core.x), ("lead state", "", self.core.lead.state)))


class SumCore(SampledCore):
    def __init__(self, model: str, p: Mapping[str, Any], start_time: float = 0.0) -> None:
        super().__init__(model, p, start_time)
        self.core = Sum([p[f"sign{i}"] for i in range(1, len(SUM_INPUTS) + 1)])

    def output(self, name: str, u: Mapping[str, float], frac: float = 0.0) -> float:
        return self.core.output(*(u.get(n, 0.0) for n in SUM_INPUTS))


class ReferenceCore(SampledCore):
    def __init__(self, model: str, p: Mapping[str, Any], start_time: float = 0.0) -> None:
        super().__init__(model, p, start_time)
        self.core = Reference(**{name: p[name] for name in REFERENCE_PARAMETERS})

    def output(self, name: str, u: Mapping[str, float], frac: float = 0.0) -> float:
        return self.core.output(self.time)


INT32 = (-2 ** 31, 2 ** 31 - 1)
"""An FMI 2.0 Integer is a C int: a value outside cannot be set, so it is refused, never wrapped."""


def check_types(model: str, parameters: Mapping[str, Any], name: str | None = None) -> None:
    """Refuse a value whose type is not the parameter's (a Boolean for a Real, 1.5 for an Integer)."""
    table = defaults(model)
    for key, value in parameters.items():
        kind = type(table.get(key, 0.0))
        ok = (type(value) is bool) if kind is bool else (
            type(value) is int or (type(value) is float and value.is_integer())) if kind is int else (
            type(value) in (int, float))
        if not ok:
            raise ValueError(f"{name or model}.{key} = {value!r} must be "
                             f"{ {bool: 'true or false', int: 'an integer', float: 'a number'}[kind] }")
        if kind is int and not INT32[0] <= value <= INT32[1]:
            raise ValueError(f"{name or model}.{key} = {value!r} is outside the FMI Integer range "
                             f"[{INT32[0]}, {INT32[1]}]")


def build(model: str, parameters: Mapping[str, Any], name: str, start_time: float = 0.0) -> Core:
    """The Core of FMU ``model`` from all its FMI ``parameters``, typed as FMI types them, at
    ``start_time`` [s]; a ValueError says what the core refuses (an FMU prefixes its instance)."""
    if model == "PiezoPlant":
        return PlantCore(model, parameters, start_time)
    if model in DEFAULT_TF:
        return FilterCore(model, parameters, name, start_time)
    return {"CgLp": CgLpCore, "Sum": SumCore, "Reference": ReferenceCore}[model](model, parameters, start_time)


def make(model: str, parameters: Mapping[str, Any] | None = None, name: str | None = None) -> Core:
    """The Core of FMU ``model`` with FMI ``parameters`` (defaults for the rest).
    Raises ValueError naming the parameter for an unknown name or an invalid value."""
    p = dict(parameters or {})
    name = name or model
    table = defaults(model)
    unknown = sorted(set(p) - set(table))
    if unknown:
        raise ValueError(f"{name}: no parameter {', '.join(unknown)} in {model}")
    check_types(model, p, name)
    p = {**table, **p}
    try:
        if interface(model).discrete:
            positive("Ts", p["Ts"])
        return build(model, p, name)
    except ValueError as exc:
        message = str(exc)
        raise ValueError(message if message.startswith(name) else f"{name}: {message}") from None
