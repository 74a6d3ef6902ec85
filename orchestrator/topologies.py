"""The paper's four set-ups as data: FMU instances, parameters, connections.

A connection is ("instance.output", "instance.input"). Sums are ordinary
``Sum`` blocks, so every topology can be exported as pure FMU connections;
the master may compute them itself as junctions. ``signals`` names the
recorded columns (time is added by the master).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from components.model import designs, paper
from components.model.lti import padded

COLUMNS = ("r", "y", "e", "u", "u_p", "d_hat", "displacement")
Overrides = Mapping[str, Mapping[str, float]]
"""{instance: {parameter: value}}: parameters set on top of a topology's own."""


@dataclass(frozen=True)
class Block:
    model: str
    parameters: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Topology:
    name: str
    description: str
    blocks: dict
    connections: tuple
    signals: dict          # column -> "instance.variable" (None: constant 0)


def tf_parameters(f: tuple[Iterable[float], Iterable[float]],
                  fb: tuple[Iterable[float], Iterable[float]] | None = None) -> dict[str, float]:
    """LinearFilter/HinfController parameters of F = (b, a) and F_b, zero-padded
    so that no coefficient of the FMU's default survives."""
    params = {}
    for prefix, (b, a) in (("", f), ("_b", fb)) if fb else (("", f),):
        params |= {f"b{prefix}[{i}]": v for i, v in enumerate(padded(b))}
        params |= {f"a{prefix}[{i}]": v for i, v in enumerate(padded(a))}
    return params


def _cglp(config):
    return Block("CgLp", {**config, "alpha": paper.CGLP_ALPHA, "gamma": 0.0})


def _feedback(controller_in="controller.u"):
    """reference -> err = r - y -> ..., shared by all four set-ups."""
    blocks = {"reference": Block("Reference"), "err": Block("Sum", {"sign1": 1.0, "sign2": -1.0}),
              "plant": Block("PiezoPlant")}
    conns = (("reference.y", "err.u1"), ("plant.y", "err.u2"), ("err.y", controller_in))
    return blocks, conns


def _dob(estimator, front_end):
    """u_p = u - d_hat; ``estimator`` takes plant.y on u and u_p on u_b."""
    blocks = {"up": Block("Sum", {"sign1": 1.0, "sign2": -1.0})}
    conns = (("controller.y", "up.u1"), ("up.y", "plant.u"),
             ("plant.y", f"{estimator}.u"), ("up.y", f"{estimator}.u_b"), (front_end, "up.u2"))
    return blocks, conns


def _signals(**extra):
    base = {"r": "reference.y", "y": "plant.y", "e": "err.y", "u": "controller.y",
            "u_p": "up.y", "d_hat": "up.u2", "displacement": "plant.displacement"}
    return {**base, **extra}


def hinf() -> Topology:
    blocks, conns = _feedback()
    blocks["controller"] = Block("HinfController")
    return Topology("hinf", "H-infinity controller C alone (paper Fig. fig:CPSD2 baseline)", blocks,
                    conns + (("controller.y", "plant.u"),),
                    _signals(u_p="controller.y", d_hat=None))


def dob() -> Topology:
    blocks, conns = _feedback()
    f, fb = designs.dob_estimator()
    blocks |= {"controller": Block("HinfController"), "dob": Block("LinearFilter", tf_parameters(f, fb))}
    extra_blocks, extra = _dob("dob", "dob.y")
    return Topology("dob", "Linear DOB, d_hat = Q (P_nd^-1 y - u_p) (Fig. fig:DOB+cont)",
                    blocks | extra_blocks, conns + extra, _signals())


def rdob1() -> Topology:
    blocks, conns = _feedback()
    f, fb = designs.rdob1_front()
    blocks |= {"controller": Block("HinfController"),
               "q1": Block("LinearFilter", tf_parameters(f, fb)),      # Q1 z^-1 (P_nd^-1 y - u_p)
               "cglp": _cglp(paper.CGLP_CONFIG1),
               "q2": Block("LinearFilter", tf_parameters(designs.q2_advanced()))}  # z Q2
    extra_blocks, extra = _dob("q1", "q2.y")
    return Topology("rdob1", "RDOB-1: Q = Q1 CgLp Q2 inside the DOB (Fig. fig:DOB+reset)",
                    blocks | extra_blocks, conns + extra + (("q1.y", "cglp.u"), ("cglp.y", "q2.u")),
                    _signals(reset_count="cglp.reset_count"))


def rdob2() -> Topology:
    blocks, conns = _feedback(controller_in="qco.u")
    q_co, c_rest = designs.controller_split()
    f, fb = designs.dob_estimator()
    blocks |= {"qco": Block("LinearFilter", tf_parameters(q_co)),
               "cglp": _cglp(paper.CGLP_CONFIG2),
               "controller": Block("HinfController", tf_parameters(c_rest)),   # C_rest
               "dob": Block("LinearFilter", tf_parameters(f, fb))}
    extra_blocks, extra = _dob("dob", "dob.y")
    return Topology("rdob2", "RDOB-2: Q_co CgLp C_rest in the loop, linear DOB inside "
                    "(Fig. fig:DOB+reset+controller)", blocks | extra_blocks,
                    conns + extra + (("qco.y", "cglp.u"), ("cglp.y", "controller.u")),
                    _signals(reset_count="cglp.reset_count"))


def openloop() -> Topology:
    """The free actuator: a 100 V sine into the plant (paper Figs. fig:hyst1, fig:CPSD1)."""
    blocks = {"reference": Block("Reference", {"amplitude": 100.0, "frequency": 10.0}),
              "plant": Block("PiezoPlant")}
    return Topology("openloop", "Plant alone, driven by the reference in volts (Fig. fig:hyst1)", blocks,
                    (("reference.y", "plant.u"),),
                    {"r": "reference.y", "y": "plant.y", "e": None, "u": "reference.y", "u_p": "reference.y",
                     "d_hat": None, "displacement": "plant.displacement"})


TOPOLOGIES = {t.__name__: t for t in (hinf, dob, rdob1, rdob2, openloop)}

DOB_INPUTS = ("commanded", "clipped")
"""What the DOB's estimator takes on u_b: the commanded u_p (the paper's, up.y) or the
amplifier output the plant reports (plant.u_amp: clipped, slew-limited, band-limited)."""


def with_dob_input(topology: Topology, dob_input: str = "commanded") -> Topology:
    """``topology`` with its DOB estimator's u_b fed by ``dob_input`` (DOB_INPUTS).

    'clipped' rewires every connection up.y -> <estimator>.u_b to plant.u_amp ->
    <estimator>.u_b and records u_amp; a topology without a DOB (hinf, openloop) is
    returned as it is. The estimator's u_b path is strictly proper (F_b(0) = 0,
    components.model.cores.make_filters), so plant.u_amp, which depends on plant.u
    directly, closes no algebraic loop: the master orders plant after up and
    the estimator reads u_b after the step's direct links.
    """
    if dob_input not in DOB_INPUTS:
        raise ValueError(f"dob input '{dob_input}' is not one of {', '.join(DOB_INPUTS)}")
    rewired = tuple(("plant.u_amp", dst) if src == "up.y" and dst.endswith(".u_b") else (src, dst)
                    for src, dst in topology.connections)
    if dob_input == "commanded" or rewired == topology.connections:
        return topology
    return Topology(topology.name, f"{topology.description}; the DOB takes the amplifier output plant.u_amp",
                    topology.blocks, rewired, {**topology.signals, "u_amp": "plant.u_amp"})


# Partial-reset settings documented beside the published designs (README,
# "RDOB-1 and RDOB-2 as published"; benchmarks/rdob_settings_sweep.toml, run with rdob sweep).
# As published RDOB-1 is bounded but rings with its reset harmonics and
# RDOB-2 holds the amplifier in saturation; these settings are the ones
# the README compares. A variant's name says what it changes.
PARTIAL_RESET_SETTINGS = {
    "rdob1": {"cglp": {"gamma": 0.9}},
    "rdob2": {"cglp": {"gamma": 0.9, "omega_f": 2 * math.pi * 1250.0}},
}

_SHORT = {"gamma": ("gamma", 1.0), "omega_f": ("wf", 1 / (2 * math.pi)), "omega_r": ("wr", 1 / (2 * math.pi))}
"""CgLp parameter -> (name in a variant label, factor): omega in the label is in Hz."""


def variant_name(topology: str, settings: Overrides) -> str:
    """'rdob2-gamma0.9-wf1250' for rdob2 with cglp gamma 0.9 and omega_f = 2 pi 1250 rad/s."""
    parts = []
    for instance, params in settings.items():
        for key, value in params.items():
            label, factor = _SHORT.get(key, (f"{instance}.{key}", 1.0))
            parts.append(f"{label}{value * factor:.6g}")
    return "-".join([topology] + parts)


VARIANTS = {variant_name(name, settings): (name, settings) for name, settings in PARTIAL_RESET_SETTINGS.items()}
"""Variant name -> (topology, {instance: {parameter: value}})."""

MAIN_JOB = ("hinf", "dob", "rdob1", "rdob2") + tuple(VARIANTS)
"""What ``rdob run`` runs by default: the paper's four set-ups as published, then the variants."""


def choices() -> tuple[str, ...]:
    """Every name ``rdob run`` and ``rdob export-ssp`` accept: the topologies, then the variants."""
    return tuple(TOPOLOGIES) + tuple(VARIANTS)
