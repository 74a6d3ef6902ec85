"""The paper's published numbers, in one place, by equation label.

Saikumar, Sinha, HosseinNia, "Resetting Disturbance Observers with
application in Compensation of bounded nonlinearities like Hysteresis in
Piezo-Actuators" (TU Delft). Each constant names the equation it copies;
polynomials are coefficient lists in descending powers (of s or z), kept
as the printed factors so a reader can check them against the paper.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .polynomial import product

if TYPE_CHECKING:
    from collections.abc import Iterable

TS = 1e-4
"""Sampling period [s]: the paper's 10 kHz identification and control rate."""

SENSOR_GAIN = 0.2
"""Capacitive sensor sensitivity [V/um] (section 5.1)."""

# eq. plantnominal: P_n(s), amplifier voltage [V] -> sensor voltage [V].
P_N_GAIN = 5.8e4
P_N_ZEROS = ([1.0, 439.8, 1.934e7],)
P_N_POLES = ([1.0, 754.0, 1.421e7], [1.0, 638.3, 3.948e7])

# eq. eq_controller1: discrete H-infinity controller C(z) at TS.
C_GAIN = 777.9
C_ZEROS = ([1.0, -0.9725], [1.0, 0.06267], [1.0, -1.844, 0.9391], [1.0, -1.523, 0.8819])
C_POLES = ([1.0, 0.904], [1.0, -0.9979], [1.0, -0.9982], [1.0, 0.02331], [1.0, -1.555, 0.789])

# eq. Q-filter: disturbance-estimating filter Q(z) at TS.
Q_GAIN = 2.31e-3
Q_ZEROS = ([1.0, 3.104], [1.0, 0.221])
Q_POLES = ([1.0, -0.5762], [1.0, -1.789, 0.8165])

# eq. Qfilter: Q1(z), the noise pre-filter of RDOB-1 (corner about 250 Hz).
Q1_NUM = [0.5302, -0.9712, 0.4531]
Q1_DEN = [1.0, -1.881, 0.8931]

# Section 3.4 / eq. Linear-lead: CgLp frequency offset of the lead zeros.
CGLP_ALPHA = 1.25

# Section 5.4: CgLp designs [rad/s]. Config-1 sits in the DOB (RDOB-1),
# config-2 in series with the controller (RDOB-2).
CGLP_CONFIG1 = {"omega_r": 2 * math.pi * 100.0, "omega_f": 2 * math.pi * 5000.0, "zeta_r": 0.7}
CGLP_CONFIG2 = {"omega_r": 2 * math.pi * 700.0, "omega_f": 2 * math.pi * 5000.0, "zeta_r": 0.7}

# Section 5.1: amplifier range (TREK PZD350) [V].
AMPLIFIER_LIMIT = 350.0

# Section 5.7 (Results): the tracking experiment. A 30 Hz reference of 1 um, i.e.
# 0.2 V of sensor output at SENSOR_GAIN; the sensor's 0.5 nm resolution as
# white noise of 1e-4 V standard deviation.
REFERENCE_FREQUENCY = 30.0
REFERENCE_AMPLITUDE = 0.2
SENSOR_NOISE_STD = 1e-4


def _product(gain: float, factors: Iterable[Iterable[float]]) -> np.ndarray:
    """gain * the product of the printed factors (components.model.polynomial: the same bits on any machine)."""
    return np.array(product(factors, gain))


def plant_nominal(gain: float = P_N_GAIN, zeros: Iterable[Iterable[float]] = P_N_ZEROS,
                  poles: Iterable[Iterable[float]] = P_N_POLES) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of P_n(s), eq. plantnominal, descending powers of s."""
    return _product(gain, zeros), _product(1.0, poles)


def hinf_controller() -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of C(z), eq. eq_controller1, descending powers of z."""
    return _product(C_GAIN, C_ZEROS), _product(1.0, C_POLES)


def q_filter() -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of Q(z), eq. Q-filter, descending powers of z."""
    return _product(Q_GAIN, Q_ZEROS), _product(1.0, Q_POLES)


def q1_filter() -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of Q1(z), eq. Qfilter, descending powers of z."""
    return np.array(Q1_NUM), np.array(Q1_DEN)
