"""Monolithic discrete-time loops of the four set-ups, written out by hand
from the numeric cores (no FMI, no master): the reference the co-simulation
must reproduce. Equations at sample k, in the order causality requires."""
import numpy as np

from components.model import designs, paper
from components.model.cglp import CgLp
from components.model.lti import DiscreteTF, z_inverse
from components.model.plant import PiezoPlant
from components.model.sources import Reference

TS = paper.TS


def simulate(topology, n, ref=None, plant=None, cglp=None):
    """y(k), u_p(k) for n samples; ref/plant/cglp: keyword overrides of the cores."""
    r_src = Reference(**(ref or {}))
    p = PiezoPlant(**(plant or {}))
    C = DiscreteTF(*z_inverse(*paper.hinf_controller()))
    if topology in ("dob", "rdob2"):
        (f, fb) = designs.dob_estimator()
        F, Fb = DiscreteTF(*f), DiscreteTF(*fb)
    if topology == "rdob1":
        f, fb = designs.rdob1_front()
        F, Fb = DiscreteTF(*f), DiscreteTF(*fb)
        R = CgLp(**{**paper.CGLP_CONFIG1, **(cglp or {})})
        Q2 = DiscreteTF(*designs.q2_advanced())
    if topology == "rdob2":
        q_co, c_rest = designs.controller_split()
        Qco, C = DiscreteTF(*q_co), DiscreteTF(*c_rest)
        R = CgLp(**{**paper.CGLP_CONFIG2, **(cglp or {})})
    ys, ups = np.empty(n), np.empty(n)
    for k in range(n):
        y = p.outputs(0.0)[0]                  # y(k) has no feedthrough from u(k)
        e = r_src.output(k * TS) - y
        if topology == "rdob2":
            u = C.update(R.update(Qco.update(e)))
        else:
            u = C.update(e)
        if topology == "hinf":
            u_p = u
        elif topology in ("dob", "rdob2"):
            d_hat = F.output(y) + Fb.output(0.0)    # Fb strictly proper: u_p(k) not needed
            u_p = u - d_hat
            F.update(y), Fb.update(u_p)
        else:                                        # rdob1: Q1 z^-1 (P^-1 y - u_p) -> CgLp -> z Q2
            a = F.output(y) + Fb.output(0.0)
            c = R.update(a)
            u_p = u - Q2.update(c)
            F.update(y), Fb.update(u_p)
        p.step(u_p, TS)
        ys[k], ups[k] = y, u_p
    return ys, ups
