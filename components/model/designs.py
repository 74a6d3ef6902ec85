"""The derived blocks of the paper's loops, from its printed coefficients.

Every function returns (b, a) in lfilter's z^-1 convention, ready for the
LinearFilter FMU. Names follow the paper: P_nd is the ZOH discretisation of
P_n at Ts; Q, Q1 (eqs. Q-filter, Qfilter), Q2 = Q/Q1 (eq. div); Q_co and
C_rest factor the H-infinity controller C = C_rest * Q_co (RDOB-2).

Every coefficient is computed in plain floats with a fixed order of
operations (components.model.polynomial, components.model.lti.zoh), so it has the same
bits on every machine whatever its BLAS; tests/test_designs.py checks each
against scipy's design and fixes its bits.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import paper
from .lti import z_inverse, zoh
from .polynomial import mul as polymul

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


def p_nd(Ts: float = paper.TS, nominal: tuple[ArrayLike, ArrayLike] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) in powers of z of P_nd = ZOH{P_n} (eq. plantnominal, or ``nominal`` = (num, den) in s)."""
    b, a = zoh(*(paper.plant_nominal() if nominal is None else nominal), Ts)
    return np.trim_zeros(np.array(b), "f"), np.array(a)


def dob_estimator() -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """d_hat = F y + F_b u_p with F = Q P_nd^-1, F_b = -Q (linear DOB, Fig. fig:DOB+cont).

    P_n^-1 is improper, but Q has relative degree 1 and P_nd relative degree
    1 too, so Q P_nd^-1 is biproper.
    """
    (nq, dq), (npd, dpd) = paper.q_filter(), p_nd()
    f = z_inverse(polymul(nq, dpd), polymul(dq, npd))
    fb = z_inverse(-nq, dq)
    return f, fb


def rdob1_front() -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Inputs side of RDOB-1: F = Q1 z^-1 P_nd^-1 on y, F_b = -Q1 z^-1 on u_p.

    RDOB-1 (Fig. fig:DOB+reset) filters Q1 -> CgLp -> Q2. Q1 is biproper, so
    Q1 P_nd^-1 would be improper; Q's one-sample delay is moved from Q2 to the
    front (Q2 = z^-1 Q2', Q2' = z Q/Q1 biproper). A pure delay commutes with
    the time-invariant reset element (its resets follow the delayed input
    and it starts at rest), so Q1 z^-1 . CgLp . Q2' equals Q1 . CgLp . Q2.
    """
    (n1, d1), (npd, dpd) = paper.q1_filter(), p_nd()
    z_d1 = polymul(d1, [1.0, 0.0])
    f = z_inverse(polymul(n1, dpd), polymul(z_d1, npd))
    fb = z_inverse(-n1, z_d1)
    return f, fb


def q2_advanced() -> tuple[np.ndarray, np.ndarray]:
    """Q2' = z Q2 = z Q / Q1 (biproper), the back end of RDOB-1."""
    (nq, dq), (n1, d1) = paper.q_filter(), paper.q1_filter()
    return z_inverse(polymul(polymul(nq, d1), [1.0, 0.0]), polymul(dq, n1))


def controller_split() -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """(Q_co, C_rest) with C_rest * Q_co = C exactly (RDOB-2, Fig. fig:DOB+reset+controller).

    Q_co is C's own second-order low-pass: its complex pole pair
    z^2 - 1.555 z + 0.789 (about 800 Hz, |p| = 0.89), with unit DC gain and
    both zeros at z = 0 so that Q_co and C_rest are biproper. C_rest keeps
    C's gain, all six zeros and the other four poles.
    """
    pair = np.array(paper.C_POLES[-1], float)
    dc = np.polyval(pair, 1.0)
    q_co = z_inverse([dc, 0.0, 0.0], pair)
    num, _ = paper.hinf_controller()
    rest = np.array([1.0])
    for factor in paper.C_POLES[:-1]:
        rest = polymul(rest, factor)
    c_rest = z_inverse(num / dc, polymul(rest, [1.0, 0.0, 0.0]))
    return q_co, c_rest
