"""The paper's four set-ups as data: FMU instances, parameters, connections.

A connection is ("instance.output", "instance.input"). Sums are ordinary
``Sum`` blocks, so every topology can be exported as pure FMU connections;
the master may compute them itself as junctions. ``signals`` names the
recorded columns (time is added by the master).
"""
import math
from dataclasses import dataclass, field

from components import designs, paper
from components.fmi.blocks import padded

COLUMNS = ("r", "y", "e", "u", "u_p", "d_hat", "displacement")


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


def tf_parameters(f, fb=None):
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


def hinf():
    blocks, conns = _feedback()
    blocks["controller"] = Block("HinfController")
    return Topology("hinf", "H-infinity controller C alone (paper Fig. fig:CPSD2 baseline)", blocks,
                    conns + (("controller.y", "plant.u"),),
                    _signals(u_p="controller.y", d_hat=None))


def dob():
    blocks, conns = _feedback()
    f, fb = designs.dob_estimator()
    blocks |= {"controller": Block("HinfController"), "dob": Block("LinearFilter", tf_parameters(f, fb))}
    extra_blocks, extra = _dob("dob", "dob.y")
    return Topology("dob", "Linear DOB, d_hat = Q (P_nd^-1 y - u_p) (Fig. fig:DOB+cont)",
                    blocks | extra_blocks, conns + extra, _signals())


def rdob1():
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


def rdob2():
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


def openloop():
    """The free actuator: a 100 V sine into the plant (paper Figs. fig:hyst1, fig:CPSD1)."""
    blocks = {"reference": Block("Reference", {"amplitude": 100.0, "frequency": 10.0}),
              "plant": Block("PiezoPlant")}
    return Topology("openloop", "Plant alone, driven by the reference in volts (Fig. fig:hyst1)", blocks,
                    (("reference.y", "plant.u"),),
                    {"r": "reference.y", "y": "plant.y", "e": None, "u": "reference.y", "u_p": "reference.y",
                     "d_hat": None, "displacement": "plant.displacement"})


TOPOLOGIES = {t.__name__: t for t in (hinf, dob, rdob1, rdob2, openloop)}

# As published, both RDOBs leave the +-3500 V bound on this plant within
# 15 ms (README: "RDOB as published"). These are the documented settings
# under which they run, found with benchmarks/rdob_settings_sweep.py; the
# '-stable' variants run them beside the published ones.
STABLE_SETTINGS = {
    "rdob1": {"cglp": {"gamma": 0.9}},
    "rdob2": {"cglp": {"gamma": 0.9, "omega_f": 2 * math.pi * 1250.0}},
}
VARIANTS = {f"{name}-stable": (name, settings) for name, settings in STABLE_SETTINGS.items()}
