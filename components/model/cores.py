"""Each FMU's numeric core, built from its FMI parameters and stepped as the FMU
steps it: the one place where parameter names meet the cores.

The pythonfmu wrappers (components/fmi) build their cores here, so do
``orchestrator.cosim.core_loop`` (a topology evaluated on the cores alone, the
tests' reference) and the checks of ``rdob run`` / ``rdob export-ssp``
(every instance's parameters validated before anything runs). No FMI and no
pythonfmu here.

A ``Core`` has ``inputs`` and ``outputs`` (names), ``feedthrough``
({output: inputs it depends on}), ``output(name, u)`` for the inputs u(k)
({name: value}) at sample k without committing, and ``advance(u, dt)``,
which commits sample k and holds u over dt [s] (a whole number of Ts for
the discrete blocks).
"""
import inspect
import re

from . import paper
from .cglp import CgLp
from .lti import MAX_ORDER, DiscreteTF, padded, z_inverse
from .plant import PiezoPlant, nominal_tf
from .sources import Reference, Sum
from .validation import positive, step_count

DEFAULT_TF = {"HinfController": z_inverse(*paper.hinf_controller()), "LinearFilter": z_inverse(*paper.q_filter())}
"""Default (b, a) of the filter FMUs: C of eq. eq_controller1 and Q of eq. Q-filter."""

CGLP_PARAMETERS = {   # FMI name -> (default, unit, description); the paper's config-1 (section 5.4)
    "omega_r": (paper.CGLP_CONFIG1["omega_r"], "rad/s", "SORE corner frequency"),
    "zeta_r": (paper.CGLP_CONFIG1["zeta_r"], None, "SORE damping"),
    "omega_f": (paper.CGLP_CONFIG1["omega_f"], "rad/s", "Lead termination frequency"),
    "alpha": (paper.CGLP_ALPHA, None, "Lead zero offset, omega_ra = alpha*omega_r"),
    "gamma": (0.0, None, "Reset factor: x_R -> gamma*x_R (0 = full reset)"),
    # the trigger and the discretisation (components/model/reset_element.py); 0 / false: off
    "reset_band": (0.0, "V", "Reset band delta: reset when the input enters [-delta, delta] (0: zero crossing)"),
    "dwell_time": (0.0, "s", "No reset less than dwell_time after the last reset"),
    "reset_period": (0.0, "s", "Fixed-instant resets every reset_period (0: off; else >= Ts)"),
    "reset_phase": (0.0, "s", "First fixed reset instant, from the start time"),
    "external_reset": (False, None, "The trigger watches input u_reset instead of u"),
    "method": (0, None, "0: exact between samples, resets inside the sample; 1: sampled (trapezoid)"),
}

_PLANT_DEFAULTS = {name: p.default for name, p in inspect.signature(PiezoPlant).parameters.items()}
PLANT_PARAMETERS = {   # FMI name -> (core keyword, unit, description)
    "u_max": ("u_max", "V", "Amplifier limit; the input saturates at +-u_max"),
    "hysteresis": ("hysteresis", None, "Bouc-Wen hysteresis on (false: linear plant P_n)"),
    "bw_alpha": ("alpha", None, "Bouc-Wen alpha (dh/du gain)"),
    "bw_beta": ("beta", "1/V", "Bouc-Wen beta"),
    "bw_gamma": ("gamma", "1/V", "Bouc-Wen gamma, |gamma| <= beta"),
    "asymmetry": ("asymmetry", None, "Loop asymmetry: alpha*(1 +- asymmetry) rising/falling"),
    "noise_std": ("noise_std", "V", "Sensor noise standard deviation (1e-4 V = 0.5 nm)"),
    "seed": ("seed", None, "Seed of the sensor noise"),
    # the amplifier and the plant mismatch (components/model/plant.py); 0: off, the paper's plant
    "amp_bandwidth": ("amp_bandwidth", "Hz", "Amplifier bandwidth: pole 2 pi amp_bandwidth rad/s (0: ideal)"),
    "slew_rate": ("slew_rate", "V/s", "Amplifier slew-rate limit on the clipped command (0: unlimited)"),
    "gain_error": ("gain_error", None, "Plant gain error: P = (1 + gain_error) P_n M, > -1"),
    "mode_frequency": ("mode_frequency", "Hz", "Extra mode M(s) not in P_n: its frequency"),
    "mode_damping": ("mode_damping", None, "Extra mode M(s): damping of its poles"),
    "mode_gain": ("mode_gain", None, "Extra mode M(s): peak |M| = 1 + mode_gain at mode_frequency (0: off)"),
}
# P_n of eq. plantnominal, as printed: K (s^2 + z1 s + z0) / ((s^2 + a1 s + a0)(s^2 + b1 s + b0))
PLANT_NOMINAL = {   # FMI name -> (default, unit, description)
    "Pn_K": (paper.P_N_GAIN, None, "P_n gain K (eq. plantnominal)"),
    "Pn_z1": (paper.P_N_ZEROS[0][1], "rad/s", "P_n zeros: s^2 + z1 s + z0"),
    "Pn_z0": (paper.P_N_ZEROS[0][2], "rad2/s2", "P_n zeros: s^2 + z1 s + z0"),
    "Pn_a1": (paper.P_N_POLES[0][1], "rad/s", "P_n first mode: s^2 + a1 s + a0"),
    "Pn_a0": (paper.P_N_POLES[0][2], "rad2/s2", "P_n first mode: s^2 + a1 s + a0"),
    "Pn_b1": (paper.P_N_POLES[1][1], "rad/s", "P_n second mode: s^2 + b1 s + b0"),
    "Pn_b0": (paper.P_N_POLES[1][2], "rad2/s2", "P_n second mode: s^2 + b1 s + b0"),
    "sensor_gain": (paper.SENSOR_GAIN, "V/um", "Capacitive sensor sensitivity"),
}
_FMI_NAMES = {key: name for name, (key, *_) in PLANT_PARAMETERS.items() if key != name}
_CORE_NAME = re.compile(r"\b(%s)\b" % "|".join(_FMI_NAMES))


def plant_defaults():
    """{FMI name: default} of PiezoPlant."""
    return {**{n: _PLANT_DEFAULTS[key] for n, (key, *_) in PLANT_PARAMETERS.items()},
            **{n: v for n, (v, *_) in PLANT_NOMINAL.items()}}


def make_plant(p):
    """PiezoPlant core from FMI parameters ``p`` (all of plant_defaults' names)."""
    try:
        nominal = nominal_tf(*(p[n] for n in ("Pn_K", "Pn_z1", "Pn_z0", "Pn_a1", "Pn_a0", "Pn_b1", "Pn_b0")))
        return PiezoPlant(nominal=nominal, sensor_gain=p["sensor_gain"],
                          **{key: p[name] for name, (key, *_) in PLANT_PARAMETERS.items()})
    except ValueError as exc:     # the core says 'alpha', the FMU's parameter is 'bw_alpha'
        raise ValueError(_CORE_NAME.sub(lambda m: _FMI_NAMES[m.group(1)], str(exc))) from None


def make_filters(coefficients, name, second_input):
    """(F,) or (F, F_b) of a filter FMU from {"b": [...], "a": [...], "b_b": ..., "a_b": ...}."""
    main = DiscreteTF(coefficients["b"], coefficients["a"], name=f"{name} (u path)")
    if not second_input:
        return (main,)
    if coefficients["b_b"][0] != 0.0:
        raise ValueError(f"{name}: b_b[0] = {coefficients['b_b'][0]:g} must be 0, the u_b "
                         f"path has no direct feedthrough (it closes the DOB loop)")
    return main, DiscreteTF(coefficients["b_b"], coefficients["a_b"], name=f"{name} (u_b path)")


def cglp_defaults():
    """{FMI name: default} of CgLp, typed (bool, int, float) as its FMI type."""
    return {n: d if type(d) in (bool, int) else float(d) for n, (d, *_) in CGLP_PARAMETERS.items()}


def make_cglp(p, Ts):
    return CgLp(Ts=Ts, **{n: p[n] for n in CGLP_PARAMETERS})


# ------------------------------------------------------------------ stepping
class _Core:
    inputs, outputs, feedthrough = (), ("y",), {"y": ()}

    def __init__(self, Ts):
        self.Ts = positive("Ts", Ts)
        self.k = 0

    def samples(self, dt):
        return step_count(dt, self.Ts)


class PlantCore(_Core):
    inputs, outputs = ("u",), ("y", "displacement", "h", "u_amp")
    feedthrough = {"y": (), "displacement": (), "h": ("u",), "u_amp": ("u",)}

    def __init__(self, p):
        self.core = make_plant(p)

    def output(self, name, u):
        if name == "u_amp":
            return self.core.amplifier(u.get("u", 0.0))
        return self.core.outputs(u.get("u", 0.0))[self.outputs.index(name)]

    def advance(self, u, dt):
        self.core.step(u.get("u", 0.0), dt)


class FilterCore(_Core):
    def __init__(self, model, p, name):
        super().__init__(p.get("Ts", paper.TS))
        b, a = DEFAULT_TF[model]
        coefficients = {c: padded(default) for c, default in (("b", b), ("a", a), ("b_b", [0.0]), ("a_b", [1.0]))}
        for c in coefficients:
            for i in range(MAX_ORDER + 1):
                coefficients[c][i] = float(p.get(f"{c}[{i}]", coefficients[c][i]))
        second = model == "LinearFilter"
        self.inputs = ("u", "u_b") if second else ("u",)
        self.feedthrough = {"y": ("u",)}
        self.paths = make_filters(coefficients, name, second)

    def output(self, name, u):
        y = self.paths[0].output(u.get("u", 0.0))
        if len(self.paths) > 1:
            y += self.paths[1].output(u.get("u_b", 0.0))
        return y

    def advance(self, u, dt):
        for _ in range(self.samples(dt)):
            self.paths[0].update(u.get("u", 0.0))
            if len(self.paths) > 1:
                self.paths[1].update(u.get("u_b", 0.0))


class CgLpCore(_Core):
    inputs, outputs = ("u", "u_reset"), ("y", "reset_count")
    feedthrough = {"y": inputs, "reset_count": inputs}

    def __init__(self, p):
        super().__init__(p.get("Ts", paper.TS))
        self.core = make_cglp({n: p.get(n, d) for n, (d, *_) in CGLP_PARAMETERS.items()}, self.Ts)

    def output(self, name, u):
        e, r = u.get("u", 0.0), u.get("u_reset", 0.0)
        return self.core.output(e, r) if name == "y" else self.core.pending_resets(e, r)

    def advance(self, u, dt):
        for _ in range(self.samples(dt)):
            self.core.update(u.get("u", 0.0), u.get("u_reset", 0.0))


class SumCore(_Core):
    inputs = ("u1", "u2", "u3", "u4")
    feedthrough = {"y": inputs}

    def __init__(self, p):
        super().__init__(p.get("Ts", paper.TS))
        self.core = Sum([p.get(f"sign{i}", s) for i, s in enumerate(Sum.DEFAULT_SIGNS, start=1)])

    def output(self, name, u):
        return self.core.output(*(u.get(n, 0.0) for n in self.inputs))

    def advance(self, u, dt):
        self.samples(dt)


class ReferenceCore(_Core):
    def __init__(self, p):
        super().__init__(p.get("Ts", paper.TS))
        self.core = Reference(**{name: p.get(name, default) for name, default, *_ in Reference.PARAMETERS})

    def output(self, name, u):
        return self.core.output(self.k * self.Ts)

    def advance(self, u, dt):
        self.k += self.samples(dt)


def parameter_defaults(model):
    """{FMI parameter name: default} of ``model``; the default's type (bool, int, float)
    is the parameter's FMI type (Boolean, Integer, Real)."""
    ts = {"Ts": paper.TS}
    if model == "PiezoPlant":
        return plant_defaults()
    if model == "CgLp":
        return {**cglp_defaults(), **ts}
    if model == "Sum":
        return {**{f"sign{i}": s for i, s in enumerate(Sum.DEFAULT_SIGNS, start=1)}, **ts}
    if model == "Reference":
        return {**{name: float(default) for name, default, *_ in Reference.PARAMETERS}, **ts}
    if model in DEFAULT_TF:
        b, a = DEFAULT_TF[model]
        paths = {"b": b, "a": a}
        if model == "LinearFilter":
            paths.update(b_b=[0.0], a_b=[1.0])
        return {**{f"{c}[{i}]": v for c, values in paths.items() for i, v in enumerate(padded(values))}, **ts}
    raise ValueError(f"no numeric core for model {model}")


INT32 = (-2 ** 31, 2 ** 31 - 1)
"""An FMI 2.0 Integer is a C int: a value outside cannot be set, so it is refused, never wrapped."""


def check_types(model, parameters, name=None):
    """Refuse a value whose type is not the parameter's (a Boolean for a Real, 1.5 for an Integer)."""
    defaults = parameter_defaults(model)
    for key, value in parameters.items():
        kind = type(defaults.get(key, 0.0))
        ok = (type(value) is bool) if kind is bool else (
            type(value) is int or (type(value) is float and value.is_integer())) if kind is int else (
            type(value) in (int, float))
        if not ok:
            raise ValueError(f"{name or model}.{key} = {value!r} must be "
                             f"{ {bool: 'true or false', int: 'an integer', float: 'a number'}[kind] }")
        if kind is int and not INT32[0] <= value <= INT32[1]:
            raise ValueError(f"{name or model}.{key} = {value!r} is outside the FMI Integer range "
                             f"[{INT32[0]}, {INT32[1]}]")


def make(model, parameters=None, name=None):
    """The Core of FMU ``model`` with FMI ``parameters`` (defaults for the rest).
    Raises ValueError naming the parameter for an unknown name or an invalid value."""
    p = dict(parameters or {})
    name = name or model
    unknown = sorted(set(p) - set(parameter_defaults(model)))
    if unknown:
        raise ValueError(f"{name}: no parameter {', '.join(unknown)} in {model}")
    check_types(model, p, name)
    try:
        if model == "PiezoPlant":
            return PlantCore({**plant_defaults(), **p})
        if model in DEFAULT_TF:
            return FilterCore(model, p, name)
        return {"CgLp": CgLpCore, "Sum": SumCore, "Reference": ReferenceCore}[model](p)
    except ValueError as exc:
        message = str(exc)
        raise ValueError(message if message.startswith(name) else f"{name}: {message}") from None
