"""FMUs of the discrete blocks: transfer functions (Q, Q1, Q2, Q*P_n^-1, C),
the CgLp reset element, the signed sum and the reference source. Their variables
are the tables of components.model.cores; the cores do the stepping."""
from __future__ import annotations

from .base import RdobSlave


class LinearFilterSlave(RdobSlave):
    """y = F(z) u + F_b(z) u_b, F = b(z^-1)/a(z^-1).

    The u_b path must be strictly proper (b_b[0] = 0): it exists to close the
    DOB loop d_hat = Q P_n^-1 y - Q u_p, where a direct feedthrough from
    u_p would be an algebraic loop.
    """
    model_name = "LinearFilter"
    model_description = ("Discrete transfer function y = F(z) u + F_b(z) u_b; default F = Q of "
                         "eq. Q-filter, F_b = 0. Serves Q, Q1 (eq. Qfilter), Q2 = Q/Q1 and the "
                         "DOB estimate d_hat = Q P_nd^-1 y - Q u_p.")
    any_step = True


class HinfControllerSlave(RdobSlave):
    model_name = "HinfController"
    model_description = ("The paper's discrete H-infinity controller C(z), eq. eq_controller1 "
                         "(gain 777.9, six zeros, six poles, 10 kHz); biproper.")
    any_step = True


class CgLpSlave(RdobSlave):
    model_name = "CgLp"
    model_description = ("Constant-gain Lead-phase reset element (section 3.4): SORE R "
                         "(eq. Reset-lag) in series with the lead L (eq. Linear-lead); defaults "
                         "are the paper's config-1 design with zero-crossing resets. Other "
                         "triggers: reset band, dwell time, fixed instants, external signal "
                         "u_reset; method 1 is the sampled (trapezoid) implementation.")
    any_step = True


class SumSlave(RdobSlave):
    model_name = "Sum"
    model_description = "Signed summing junction y = sum_i sign_i * u_i, up to 4 inputs."
    any_step = True


class ReferenceSlave(RdobSlave):
    model_name = "Reference"
    model_description = ("Reference source r(k) = offset + amplitude*sin(2 pi f k Ts + phase) "
                         "+ step_height*[k Ts >= step_time]; default the paper's 30 Hz sine.")
    any_step = True
