"""Piezo-actuator plant: amplifier limit, Bouc-Wen hysteresis, P_n(s), sensor noise.

Signal path (paper Fig. fig:DOB, section 5.1):

    u --> clip to +-u_max (TREK PZD350, section 5.1)
      --> u_eff = u_sat - h, h the Bouc-Wen disturbance (components.hysteresis)
      --> P_n(s), eq. plantnominal, amplifier [V] -> sensor [V]
      --> y = P_n u_eff + white sensor noise (0.2 V/um sensor, 0.5 nm resolution)

P_n is propagated exactly over each step with the input held (zero-order
hold): x(k+1) = Ad x(k) + Bd u_eff(k), Ad = expm(A dt) and Bd from
expm([[A, B], [0, 0]] dt), cached per step length (rounded to 12
significant digits, components.validation.snapped_step). With the hysteresis off
and no noise the output is the ZOH discretisation of P_n to rounding.

Default hysteresis (alpha = 0.315, beta = 0.006 1/V, gamma = 0.004 1/V,
asymmetry = 0): for a 100 V sine the widest vertical opening of the loop
displacement(k) against u(k), over the third period, is 11.7 % of the
peak-to-peak displacement at 10 Hz and 14.3 % at 50 Hz (the extra 2.5 %
is the phase lag of P_n and of the hold, which alone opens the loop by
0.6 % at 10 Hz and 3.0 % at 50 Hz). With asymmetry = 0.3 the ascending
branch misses the point reflection of the descending branch about the
loop centre by 4.3 % of the peak-to-peak displacement (0.01 % at
asymmetry = 0, the transient left in the third period).
tests/test_plant_core.py measures both.

Discrete-time interface (the project's convention): at communication point
k the importer sets u(k), reads ``outputs(u)`` and then calls
``step(u, dt)``. ``k`` counts the steps; ``time`` [s] is kept as
t_c + (k - k_c) dt, with (t_c, k_c) the time and count when this dt began
(start_time and 0 at reset), so a constant step gives start_time + k dt
with no accumulated rounding, and a varying step is summed.
"""
import math

import numpy as np

from . import paper
from .hysteresis import BoucWen
from .lti import companion_ss, expm
from .validation import finite, non_negative, positive, snapped_step

NOISE_BLOCK = 4096
"""Noise samples computed together (a cache only: sample k depends on (seed, k) alone)."""

_GOLDEN = 0x9E3779B97F4A7C15
_MASK = (1 << 64) - 1


def splitmix64(x):
    """Vigna's SplitMix64 output function of a 64-bit word x (mod 2^64)."""
    z = (x + _GOLDEN) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def _splitmix64_array(x):
    """splitmix64 over a numpy uint64 array (wrapping arithmetic)."""
    z = x + np.uint64(_GOLDEN)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def gaussian(w1, w2):
    """Standard normal sample from two 64-bit words (Box-Muller, cosine branch)."""
    u1 = ((w1 >> 11) + 1) * 2.0 ** -53          # (0, 1]: log(u1) is finite
    u2 = (w2 >> 11) * 2.0 ** -53                 # [0, 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def standard_normal(seed, k):
    """Sample k >= 0 of the unit sensor-noise stream of ``seed`` >= 0.

    Counter-based, so a pure function of (seed, k), computed alike in
    components/native/noise.c. With G = 0x9E3779B97F4A7C15 and all sums
    and products mod 2^64, mix(z) = SplitMix64's output function
    (z ^= z >> 30; z *= 0xBF58476D1CE4E5B9; z ^= z >> 27;
    z *= 0x94D049BB133111EB; z ^= z >> 31):
    w1 = mix(seed + (2k+1) G) and w2 = mix(seed + (2k+2) G), i.e. outputs
    2k+1 and 2k+2 of Vigna's SplitMix64 generator seeded with ``seed``;
    u1 = ((w1 >> 11) + 1) 2^-53 in (0, 1], u2 = (w2 >> 11) 2^-53 in [0, 1);
    the sample is sqrt(-2 ln u1) cos(2 pi u2) (Box-Muller, cosine branch),
    with the C library's sqrt, log and cos (glibc's from Python and C alike).
    """
    base = (seed + 2 * k * _GOLDEN) & _MASK
    return gaussian(splitmix64(base), splitmix64((base + _GOLDEN) & _MASK))


def standard_normal_block(seed, start, count):
    """[standard_normal(seed, k) for k in range(start, start + count)], faster:
    the integer part vectorised, the transform with math.* (glibc's libm,
    as in C; numpy's own log/cos may round differently)."""
    k = np.arange(start, start + count, dtype=np.uint64)
    base = np.uint64(seed) + np.uint64(2) * k * np.uint64(_GOLDEN)
    w1 = _splitmix64_array(base).tolist()
    w2 = _splitmix64_array(base + np.uint64(_GOLDEN)).tolist()
    return [gaussian(a, b) for a, b in zip(w1, w2)]


def nominal_tf(K, z1, z0, a1, a0, b1, b0):
    """(num, den) of K (s^2 + z1 s + z0) / ((s^2 + a1 s + a0)(s^2 + b1 s + b0)),
    eq. plantnominal, multiplied out in a fixed order (paper.plant_nominal's
    numpy.polymul may sum differently; the native plant uses this order)."""
    return ([K, K * z1, K * z0],
            [1.0, a1 + b1, (b0 + a1 * b1) + a0, a1 * b0 + a0 * b1, a0 * b0])


class PiezoPlant:
    """Piezo plant of section 5 with hysteresis as an input disturbance.

    Parameters (keyword, validated here):
        u_max [V]       amplifier limit, > 0 (paper.AMPLIFIER_LIMIT).
        hysteresis      bool, False sets h = 0.
        alpha [-], beta [1/V], gamma [1/V], asymmetry [-]
                        Bouc-Wen parameters, see components.hysteresis.
        noise_std [V]   sensor noise standard deviation, >= 0.
        seed (int)      >= 0; noise sample k is noise_std * standard_normal(seed, k),
                        a function of (seed, k) only (counter-based SplitMix64 and
                        Box-Muller, see ``standard_normal``).
        nominal         (num, den) of P_n(s); default eq. plantnominal.
        sensor_gain     [V/um] sensor sensitivity, > 0 (paper 0.2).
    """

    def __init__(self, *, u_max=paper.AMPLIFIER_LIMIT, hysteresis=True, alpha=0.315,
                 beta=0.006, gamma=0.004, asymmetry=0.0, noise_std=paper.SENSOR_NOISE_STD, seed=0,
                 nominal=None, sensor_gain=paper.SENSOR_GAIN):
        self.u_max = positive("u_max", u_max)
        if hysteresis not in (True, False):
            raise ValueError(f"hysteresis = {hysteresis!r} must be a boolean")
        self.hysteresis = bool(hysteresis)
        self.bouc_wen = BoucWen(alpha, beta, gamma, asymmetry)
        self.noise_std = non_negative("noise_std", noise_std)
        if finite("seed", seed) != int(seed) or int(seed) < 0:
            raise ValueError(f"seed = {seed!r} must be an integer >= 0")
        self.seed = int(seed)

        num, den = paper.plant_nominal() if nominal is None else nominal
        if len(den) != 5 or len(np.trim_zeros(np.asarray(num, float), "f")) > 4:
            raise ValueError("P_n must have 4 poles and at most 3 zeros (eq. plantnominal)")
        if np.max(np.roots(den).real) >= 0.0:
            raise ValueError(f"P_n poles {np.roots(den)} are not all in the left half-plane")
        self.sensor_gain = positive("sensor_gain", sensor_gain)
        # scipy.signal.tf2ss's realisation, in closed form (components.lti)
        A, B, C, _ = companion_ss(num, den)
        self._A, self._B = A, B
        self._C = tuple(C)
        self._propagators = {}
        self._block = (-1, None)
        self.reset()

    def reset(self, start_time=0.0):
        """Back to rest: x = 0, h = 0, k = 0, time = start_time [s]."""
        self.x = (0.0, 0.0, 0.0, 0.0)
        self.bouc_wen.reset()
        self.k = 0
        self.time = self._t_base = finite("start_time", start_time)
        self._k_base, self._dt = 0, None

    def propagator(self, dt):
        """[Ad | Bd] row by row, flat (20 floats), for a held input over dt [s].

        Cached per dt, so a constant step costs no matrix exponential.
        """
        ad_bd = self._propagators.get(dt)
        if ad_bd is None:
            if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
                raise ValueError(f"step size dt = {dt!r} must be a finite number > 0")
            # expm([[A, B], [0, 0]] dt) by components.lti.expm, which the native
            # plant repeats bit for bit (scipy.linalg.expm agrees to ~1e-15)
            M = [[v * dt for v in row] + [b * dt] for row, b in zip(self._A, self._B)]
            ad_bd = tuple(v for row in expm(M + [[0.0] * 5])[:4] for v in row)
            self._propagators[dt] = ad_bd
        return ad_bd

    def noise(self, k):
        """Sensor noise [V] at communication point k (pure in seed and k)."""
        if self.noise_std == 0.0:
            return 0.0
        b, i = divmod(k, NOISE_BLOCK)
        if self._block[0] != b:
            self._block = (b, standard_normal_block(self.seed, b * NOISE_BLOCK, NOISE_BLOCK))
        return self.noise_std * self._block[1][i]

    def _input(self, u):
        """u [V] saturated at +-u_max; NaN/Inf refused."""
        if type(u) is not float or not math.isfinite(u):
            u = finite(f"input u at t = {self.time:g} s", u)
        return min(max(u, -self.u_max), self.u_max)

    def _h(self, u_sat):
        return self.bouc_wen.peek(u_sat) if self.hysteresis else 0.0

    def outputs(self, u):
        """(y [V], displacement [um], h [V]) at t_k for the input u(k) [V].

        y = C x(k) + noise(k) and the displacement C x(k) / sensor_gain do
        not depend on u(k); h, the hysteresis over the coming step, does.
        """
        h = self._h(self._input(u))
        c, x = self._C, self.x
        s = c[0] * x[0] + c[1] * x[1] + c[2] * x[2] + c[3] * x[3]
        return s + self.noise(self.k), s / self.sensor_gain, h

    def step(self, u, dt):
        """Commit the jump to u(k) and hold u_eff = u_sat - h over dt [s]."""
        dt = snapped_step(dt)     # steps that differ in the last bits share one propagator
        a = self.propagator(dt)
        u = self._input(u)
        if self.hysteresis:
            u -= self.bouc_wen.commit(u)
        x0, x1, x2, x3 = self.x
        # unrolled 4x4: about 6x faster than a comprehension or numpy matvec
        self.x = (a[0] * x0 + a[1] * x1 + a[2] * x2 + a[3] * x3 + a[4] * u,
                  a[5] * x0 + a[6] * x1 + a[7] * x2 + a[8] * x3 + a[9] * u,
                  a[10] * x0 + a[11] * x1 + a[12] * x2 + a[13] * x3 + a[14] * u,
                  a[15] * x0 + a[16] * x1 + a[17] * x2 + a[18] * x3 + a[19] * u)
        self.k += 1
        if dt != self._dt:
            self._t_base, self._k_base, self._dt = self.time, self.k - 1, dt
        self.time = self._t_base + (self.k - self._k_base) * dt
