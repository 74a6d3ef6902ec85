"""Piezo-actuator plant: amplifier, Bouc-Wen hysteresis, P_n(s), sensor noise.

Signal path (paper Fig. fig:DOB, section 5.1):

    u --> clip to +-u_max (TREK PZD350, section 5.1)
      --> slew limit: |u_c(k) - u_c(k-1)| <= slew_rate (t_k - t_(k-1))   (0: off)
      --> amplifier pole w_a / (s + w_a), w_a = 2 pi amp_bandwidth       (0: off)
          = v(t), the voltage the piezo sees; u_amp = v(t_k)
      --> u_eff = v - h, h the Bouc-Wen disturbance of v(t_k) (components.model.hysteresis)
      --> P(s) = (1 + gain_error) P_n(s) M(s), P_n eq. plantnominal, amplifier [V] -> sensor [V]
      --> y = P u_eff + white sensor noise (0.2 V/um sensor, 0.5 nm resolution)

The amplifier (all off by default, which is the paper's ideal amplifier):
the command is clipped first and the slew limit then acts on the clipped
value against the amplifier's previous output u_c(k-1), so the limiter's
state is a voltage the amplifier really had: it never leaves +-u_max and
does not wind up while clipped. The limit is a discrete rate limiter (as
Simulink's Rate Limiter): the step taken at t_k is at most slew_rate times
the time since the previous sample (the last step's length; Ts = 1e-4 s
before the first step, from 0 V at rest). The small-signal bandwidth is
a first-order pole driven by u_c(k) held over the step and propagated
exactly with P, so P w_a/(s + w_a) is ZOH-exact.

The hysteresis sits after the amplifier pole, at the piezo: it is the
actuator's, so it is driven by the voltage the stack sees, v(t_k) = u_amp
(sampled at t_k and held over the step, as it is without the pole), not by
the command. Then u_eff = v(t) - h(k) enters M and P_n: the pole's state
and the held -h are the two inputs of one exact ZOH. Without the pole
v = u_c and the single input u_eff = u_c - h is today's.

Plant mismatch (off by default): P = (1 + gain_error) P_n M(s) with the
extra lightly damped mode as a multiplicative peak

    M(s) = (s^2 + 2 zeta_m (1 + g_m) w_m s + w_m^2) / (s^2 + 2 zeta_m w_m s + w_m^2),

w_m = 2 pi mode_frequency, zeta_m = mode_damping, g_m = mode_gain >= 0.
M has unit gain at DC and at high frequency and |M(j w_m)| = 1 + g_m
(phase 0 there): a resonance peak of relative height g_m at w_m that P_n
does not contain, its poles at w_m with damping zeta_m, leaving the static
gain to gain_error alone and the relative degree 2 of P_n. M sits at the
input of P_n (M P_n = P_n M). The loops' filters (DOB, Q) stay designed on
P_n: that is the model error the DOB has to reject.

The state is x = [x_P (4, P_n's companion form), x_M (2, if g_m > 0),
x_a (1, if amp_bandwidth > 0)], propagated exactly over each step with
the inputs held (zero-order hold): x(k+1) = Ad x(k) + Bd w(k),
[Ad Bd] the first n rows of expm([[A, B], [0, 0]] dt), cached per step
length (rounded to 12 significant digits, components.model.validation.snapped_step),
w = u_eff (no pole) or (u_c, -h) (pole). y = (1 + gain_error) C_P x_P.
With the hysteresis off and no noise the output is the ZOH discretisation
of P (times the pole) to rounding.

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
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from . import detmath, paper, polynomial
from .hysteresis import BoucWen
from .lti import companion_ss, expm
from .validation import finite, non_negative, positive, snapped_step

NOISE_BLOCK = 4096
"""Noise samples computed together (a cache only: sample k depends on (seed, k) alone)."""

_GOLDEN = 0x9E3779B97F4A7C15
_MASK = (1 << 64) - 1
_TWO_M53 = math.ldexp(1.0, -53)         # exactly, not through libm's pow


def splitmix64(x: int) -> int:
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


def gaussian(w1: int, w2: int) -> float:
    """Standard normal sample from two 64-bit words (Box-Muller, cosine branch)."""
    u1 = ((w1 >> 11) + 1) * _TWO_M53            # (0, 1]: log(u1) is finite
    u2 = (w2 >> 11) * _TWO_M53                   # [0, 1)
    return math.sqrt(-2.0 * detmath.log(u1)) * detmath.cos(2.0 * math.pi * u2)


def standard_normal(seed: int, k: int) -> float:
    """Sample k >= 0 of the unit sensor-noise stream of ``seed`` >= 0.

    Counter-based, so a pure function of (seed, k), computed alike in
    components/native/numerics/noise.c. With G = 0x9E3779B97F4A7C15 and all sums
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


def standard_normal_block(seed: int, start: int, count: int) -> list[float]:
    """[standard_normal(seed, k) for k in range(start, start + count)], faster:
    the integer part vectorised, the transform with math.* (glibc's libm,
    as in C; numpy's own log/cos may round differently)."""
    k = np.arange(start, start + count, dtype=np.uint64)
    base = np.uint64(seed) + np.uint64(2) * k * np.uint64(_GOLDEN)
    w1 = _splitmix64_array(base).tolist()
    w2 = _splitmix64_array(base + np.uint64(_GOLDEN)).tolist()
    return [gaussian(a, b) for a, b in zip(w1, w2)]


def nominal_tf(K: float, z1: float, z0: float, a1: float, a0: float, b1: float,
               b0: float) -> tuple[list[float], list[float]]:
    """(num, den) of K (s^2 + z1 s + z0) / ((s^2 + a1 s + a0)(s^2 + b1 s + b0)),
    eq. plantnominal, multiplied out by components.model.polynomial (the sums
    components/native/models/piezo_plant.c writes out)."""
    return [K * v for v in (1.0, z1, z0)], polynomial.mul([1.0, a1, a0], [1.0, b1, b0])


def augmented(A: Sequence[Sequence[float]], B: Sequence[float], C: Sequence[float], gain_error: float = 0.0,
              mode: tuple[float, float, float] | None = None,
              w_a: float = 0.0) -> tuple[list[list[float]], list[list[float]], list[float]]:
    """(A, Bs, C) of the plant's state space as plain-float lists: P_n's companion
    form (A, B, C) with the gain error on C, the mode M (``mode`` = (w_m, zeta_m,
    g_m), or None) at its input and the amplifier pole w_a [rad/s] (0: none) in
    front; Bs is the list of input columns ([u_eff], or [u_c, -h] with the pole).
    Every entry is one product of the parameters (components/native/models/piezo_plant.c
    builds the same)."""
    n_p = len(A)
    n = n_p + (2 if mode else 0) + (1 if w_a else 0)
    F = [[0.0] * n for _ in range(n)]
    for i in range(n_p):
        F[i][:n_p] = A[i]
    into = [B[i] if i < n_p else 0.0 for i in range(n)]      # where u_eff enters
    if mode:
        w, zeta, g = mode
        F[n_p][n_p], F[n_p][n_p + 1], F[n_p + 1][n_p] = -2.0 * zeta * w, -w * w, 1.0
        for i in range(n_p):                                  # P_n's input is C_M x_M + u_eff
            F[i][n_p] = B[i] * (2.0 * zeta * w * g)
        into[n_p] = 1.0
    Cs = [c * (1.0 + gain_error) for c in C] + [0.0] * (n - n_p)
    if not w_a:
        return F, [into], Cs
    for i in range(n - 1):                                    # v = x_a drives u_eff = v - h
        F[i][n - 1] = into[i]
    F[n - 1][n - 1] = -w_a
    return F, [[0.0] * (n - 1) + [w_a], into], Cs


class PiezoPlant:
    """Piezo plant of section 5 with hysteresis as an input disturbance.

    Parameters (keyword, validated here):
        u_max [V]       amplifier limit, > 0 (paper.AMPLIFIER_LIMIT).
        hysteresis      bool, False sets h = 0.
        alpha [-], beta [1/V], gamma [1/V], asymmetry [-]
                        Bouc-Wen parameters, see components.model.hysteresis.
        noise_std [V]   sensor noise standard deviation, >= 0.
        seed (int)      >= 0; noise sample k is noise_std * standard_normal(seed, k),
                        a function of (seed, k) only (counter-based SplitMix64 and
                        Box-Muller, see ``standard_normal``).
        nominal         (num, den) of P_n(s); default eq. plantnominal.
        sensor_gain     [V/um] sensor sensitivity, > 0 (paper 0.2).
        amp_bandwidth [Hz]  amplifier -3 dB bandwidth, pole w_a = 2 pi amp_bandwidth; 0: ideal.
        slew_rate [V/s]     amplifier slew-rate limit; 0: unlimited.
        gain_error [-]      P = (1 + gain_error) P_n M, > -1; 0: none.
        mode_frequency [Hz], mode_damping [-], mode_gain [-]
                        the extra mode M(s) (module docstring), frequency and damping > 0,
                        gain >= 0; mode_gain 0: no mode.
    See the module docstring for the order of the amplifier stages and why.
    """

    def __init__(self, *, u_max: float = paper.AMPLIFIER_LIMIT, hysteresis: bool = True, alpha: float = 0.315,
                 beta: float = 0.006, gamma: float = 0.004, asymmetry: float = 0.0,
                 noise_std: float = paper.SENSOR_NOISE_STD, seed: int = 0,
                 nominal: tuple[Sequence[float], Sequence[float]] | None = None,
                 sensor_gain: float = paper.SENSOR_GAIN, amp_bandwidth: float = 0.0, slew_rate: float = 0.0,
                 gain_error: float = 0.0, mode_frequency: float = 2000.0, mode_damping: float = 0.02,
                 mode_gain: float = 0.0) -> None:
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
        self.amp_bandwidth = non_negative("amp_bandwidth", amp_bandwidth)
        self.slew_rate = non_negative("slew_rate", slew_rate)
        self.gain_error = finite("gain_error", gain_error)
        if self.gain_error <= -1.0:
            raise ValueError(f"gain_error = {self.gain_error:g} must be > -1")
        self.mode = (positive("mode_frequency", mode_frequency), positive("mode_damping", mode_damping),
                     non_negative("mode_gain", mode_gain))
        # scipy.signal.tf2ss's realisation, in closed form (components.model.lti), then the
        # mismatch and the amplifier pole around it
        A, B, C, _ = companion_ss(num, den)
        w_m = 2.0 * math.pi * self.mode[0]
        mode = (w_m, self.mode[1], self.mode[2]) if self.mode[2] else None
        self._pole = 2.0 * math.pi * self.amp_bandwidth
        self._A, self._Bs, C = augmented(A, B, C, self.gain_error, mode, self._pole)
        self._C = tuple(C[:4])
        self._n = len(self._A)
        self._propagators = {}
        self._block = (-1, None)
        self.to_rest()

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(A, B, C, D) as numpy arrays of the linear plant from the command u_c to the
        noise-free y: the realisation that is simulated (hysteresis, clip, slew outside)."""
        return (np.array(self._A), np.array(self._Bs[0]), np.array(self._C + (0.0,) * (self._n - 4)), 0.0)

    def amplifier_state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(A, B, C, D) from u_c to u_amp: w_a / (s + w_a), or 1 without the pole."""
        if not self._pole:
            return np.zeros((0, 0)), np.zeros(0), np.zeros(0), 1.0
        return np.array([[-self._pole]]), np.array([self._pole]), np.array([1.0]), 0.0

    def to_rest(self, start_time: float = 0.0) -> None:
        """Back to rest: x = 0, h = 0, amplifier at 0 V, k = 0, time = start_time [s]."""
        self.x = (0.0,) * self._n
        self.bouc_wen.to_rest()
        self.k = 0
        self.time = self._t_base = finite("start_time", start_time)
        self._k_base, self._dt = 0, None
        self._u_last, self._elapsed = 0.0, paper.TS      # the slew limiter's previous sample

    def propagator(self, dt: float) -> tuple[float, ...]:
        """[Ad | Bd] row by row, flat (n (n + m) floats; 20 for P_n alone), for held
        inputs over dt [s]. Cached per dt, so a constant step costs no matrix exponential.
        """
        ad_bd = self._propagators.get(dt)
        if ad_bd is None:
            if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
                raise ValueError(f"step size dt = {dt!r} must be a finite number > 0")
            # expm([[A, B], [0, 0]] dt) by components.model.lti.expm, which the native
            # plant repeats bit for bit (scipy.linalg.expm agrees to ~1e-15)
            n, m = self._n, len(self._Bs)
            M = [[v * dt for v in row] + [b[i] * dt for b in self._Bs] for i, row in enumerate(self._A)]
            ad_bd = tuple(v for row in expm(M + [[0.0] * (n + m)] * m)[:n] for v in row)
            self._propagators[dt] = ad_bd
        return ad_bd

    def noise(self, k: int) -> float:
        """Sensor noise [V] at communication point k (pure in seed and k)."""
        if self.noise_std == 0.0:
            return 0.0
        b, i = divmod(k, NOISE_BLOCK)
        if self._block[0] != b:
            self._block = (b, standard_normal_block(self.seed, b * NOISE_BLOCK, NOISE_BLOCK))
        return self.noise_std * self._block[1][i]

    def _input(self, u):
        """u_c(k) [V]: u saturated at +-u_max, then slew-limited; NaN/Inf refused."""
        if type(u) is not float or not math.isfinite(u):
            u = finite(f"input u at t = {self.time:g} s", u)
        u = min(max(u, -self.u_max), self.u_max)
        if self.slew_rate:
            limit = self.slew_rate * self._elapsed
            if u - self._u_last > limit:
                return self._u_last + limit
            if u - self._u_last < -limit:
                return self._u_last - limit
        return u

    def _voltage(self, u_c):
        """v(t_k) [V], the amplifier's output: the pole's state, or u_c without it."""
        return self.x[-1] if self._pole else u_c

    def _h(self, v):
        return self.bouc_wen.peek(v) if self.hysteresis else 0.0

    def outputs(self, u: float) -> tuple[float, float, float]:
        """(y [V], displacement [um], h [V]) at t_k for the input u(k) [V].

        y = C x(k) + noise(k) and the displacement C x(k) / sensor_gain do
        not depend on u(k); h, the hysteresis over the coming step, does.
        """
        h = self._h(self._voltage(self._input(u)))
        c, x = self._C, self.x
        s = c[0] * x[0] + c[1] * x[1] + c[2] * x[2] + c[3] * x[3]
        return s + self.noise(self.k), s / self.sensor_gain, h

    def amplifier(self, u: float) -> float:
        """u_amp [V] at t_k for the input u(k): the voltage the piezo sees (clipped,
        slew-limited, after the pole), what a DOB measuring the amplifier would use."""
        return self._voltage(self._input(u))

    def step(self, u: float, dt: float) -> None:
        """Commit the jump to u(k) and hold u_eff = u_sat - h over dt [s]."""
        if dt != self._dt:        # steps that differ in the last bits share one propagator
            dt = snapped_step(dt)
        a = self.propagator(dt)
        u = self._input(u)
        self._u_last, self._elapsed = u, dt
        if self._pole:
            h = self.bouc_wen.commit(self.x[-1]) if self.hysteresis else 0.0
            self.x = self._propagate(a, (u, -h))
        elif self._n > 4:
            if self.hysteresis:
                u -= self.bouc_wen.commit(u)
            self.x = self._propagate(a, (u,))
        else:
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

    def _propagate(self, a, w):
        """Ad x + Bd w, each row summed left to right as the unrolled 4x4 (and C) do."""
        x, n = self.x, self._n
        width = n + len(w)
        out = []
        for i in range(n):
            row = a[i * width:(i + 1) * width]
            acc = row[0] * x[0]
            for j in range(1, n):
                acc += row[j] * x[j]
            for q, wq in enumerate(w):
                acc += row[n + q] * wq
            out.append(acc)
        return tuple(out)
