"""A discrete reset element (paper eq. GReset) with pluggable triggers.

The element is its matrices (A, B, C, D, A_rho), as in the TU Delft
reset-control toolbox; which instants reset is the ``Trigger``, a parameter.
CgLp (components/model/cglp.py) is the instance R = SORE, A_rho = gamma*I, followed
by a linear lead; ``fore`` and ``clegg`` are two more.

Time is counted in samples from the first one (sample 0; the interval before
it runs from a virtual sample -1 with zero input). Sample k closes the
interval (k-1, k]; a reset at position k-1 + theta, 0 <= theta <= 1, counts
in reset_count from sample k on (theta = 0, a zero crossing whose previous
sample is the zero, is only known at sample k): a crossing or a band entry is
located from the sample that closes its interval. A fixed instant is known in
advance: an output read between samples, frac samples after sample k (a
communication step that is not a multiple of Ts, an FMI 3.0 early return),
counts the fixed instants in (k, k + frac] too (``Trigger.fixed_within``).

method 0 (exact): x is propagated exactly for the linearly interpolated input
(``ramp_propagator``; ``sore_ramp_propagator``, the 2x2 closed form, for
SORE) up to each reset instant inside the interval, jumps x -> A_rho x there,
and goes on. method 1 (sampled, what a real-time target runs): trapezoidal
rule over the whole sample, then every reset whose instant fell in the
interval is applied at sample k, before its output; the dwell rule then
compares sample positions.

Triggers (one of the first three; dwell combines with each):
* zero crossing (default): the trigger input's sign differs from the sign of
  the last non-zero sample (a zero is no sign); instant: the interpolated
  zero crossing (theta = 0 when the previous sample is the zero).
* reset band delta > 0 (Banos et al.): the interpolated input enters
  [-delta, delta] from outside (|e| > delta); leaving does not reset.
* fixed instants, period > 0: t = phase + j*period, j = 0, 1, ...,
  whatever the input. An instant within 1e-9 samples of a sample *is* at
  that sample (it closes the interval it ends), so phase = 0, period = 10 Ts
  resets at samples 0, 10, 20, ... A period below Ts is refused.
* dwell_time: an instant less than dwell_time (minus 1e-9 samples) after the
  last reset instant does not reset; the sign reached still becomes the last
  sign.
components/native/models/cglp.c repeats all of it, operation for operation.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from . import describing, detmath
from .validation import non_negative, positive

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

Matrix = Sequence[Sequence[float]]
Propagator = tuple[tuple[tuple[float, ...], ...], tuple[float, ...], tuple[float, ...]]
"""(Phi, G0, G1) in plain floats: x(h) = Phi x(0) + G0 e(0) + G1 e(h)."""
TriggerState = tuple[float, float, int]
"""(last non-zero sign, last reset position [samples], next fixed instant j)."""

TOL = 1e-9                 # [samples] coincidence of an instant with a sample, and the dwell margin
MAX_INSTANTS = 4           # per interval; period >= Ts gives at most one, the cap only bounds the loop


def ramp_propagator(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, G0, G1): x(h) = Phi x(0) + G0 e(0) + G1 e(h) for e linear on [0, h]."""
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A * h
    M[:n, n] = B * h
    M[n, n + 1] = 1.0
    E = describing.expm(M)
    return E[:n, :n], E[:n, n] - E[:n, n + 1], E[:n, n + 1]


def sore_ramp_propagator(A: Matrix, B: Sequence[float], h: float) -> Propagator:
    """``ramp_propagator`` for a 2x2 A in plain floats (no expm).

    A reset inside a sample needs the propagator over a fraction of Ts; a
    scipy expm costs tens of microseconds, this a few. With
    M_j = int_0^h e^{As} s^j ds B: G0 = M1/h, G1 = M0 - M1/h. For
    h*|A| < 1 (short fractions of a sample) the Taylor series of Phi, M0, M1
    is summed to rounding; beyond (the full 10 kHz sample of config-1 has
    h*|A| ~ 40), Cayley-Hamilton's closed form
    e^{Ah} = e^{sh} (ch I + sh (A - sI)), s = tr(A)/2, q^2 = s^2 - det(A),
    with ch = cosh(qh), sh = sinh(qh)/q for q^2 > 0, ch = cos(wh),
    sh = sin(wh)/w with w^2 = -q^2 for q^2 < 0 (SORE's underdamped poles) and
    ch = 1, sh = h at q = 0; M0 = A^-1 (Phi - I) B and M1 = A^-1 (h Phi B - M0),
    whose cancellation is harmless there. Real arithmetic only, in an order
    components/native/numerics/sore.c repeats bit for bit.
    """
    (a, b), (c, d) = A
    b0, b1 = B
    if h * (abs(a) + abs(b) + abs(c) + abs(d)) < 1.0:
        # term_k = (A h)^k / k!: Phi = sum term_k, M0 = h sum term_k B/(k+1),
        # M1 = h^2 sum term_k B/(k+2)
        t00, t01, t10, t11 = 1.0, 0.0, 0.0, 1.0
        p00, p01, p10, p11 = 1.0, 0.0, 0.0, 1.0
        m0 = [b0, b1]
        m1 = [0.5 * b0, 0.5 * b1]
        for k in range(1, 40):
            t00, t01, t10, t11 = ((a * t00 + b * t10) * h / k, (a * t01 + b * t11) * h / k,
                                  (c * t00 + d * t10) * h / k, (c * t01 + d * t11) * h / k)
            tb0, tb1 = t00 * b0 + t01 * b1, t10 * b0 + t11 * b1
            p00, p01, p10, p11 = p00 + t00, p01 + t01, p10 + t10, p11 + t11
            m0[0] += tb0 / (k + 1)
            m0[1] += tb1 / (k + 1)
            m1[0] += tb0 / (k + 2)
            m1[1] += tb1 / (k + 2)
            if abs(t00) + abs(t01) + abs(t10) + abs(t11) < 1e-18:
                break
        m0 = (h * m0[0], h * m0[1])
        m1 = (h * h * m1[0], h * h * m1[1])
    else:
        s = 0.5 * (a + d)
        det = a * d - b * c
        q2 = s * s - det
        if q2 > 0.0:
            q = math.sqrt(q2)
            ch, sh = detmath.cosh(q * h), detmath.sinh(q * h) / q
        elif q2 < 0.0:
            w = math.sqrt(-q2)
            ch, sh = detmath.cos(w * h), detmath.sin(w * h) / w
        else:
            ch, sh = 1.0, h
        es = detmath.exp(s * h)
        p00, p01 = es * (ch + sh * (a - s)), es * sh * b
        p10, p11 = es * sh * c, es * (ch + sh * (d - s))

        def solve(r0, r1):          # A^-1 r
            return (d * r0 - b * r1) / det, (a * r1 - c * r0) / det
        m0 = solve(p00 * b0 + p01 * b1 - b0, p10 * b0 + p11 * b1 - b1)
        m1 = solve(h * (p00 * b0 + p01 * b1) - m0[0], h * (p10 * b0 + p11 * b1) - m0[1])
    g0 = (m1[0] / h, m1[1] / h)
    return ((p00, p01), (p10, p11)), g0, (m0[0] - g0[0], m0[1] - g0[1])


def trapezoid_propagator(A: Matrix, B: Sequence[float], h: float) -> Propagator | tuple[np.ndarray, ...]:
    """(Phi, G, G) of the trapezoidal rule (method 1):
    x_k = (I - hA/2)^-1 [(I + hA/2) x_{k-1} + (h/2) B (u_{k-1} + u_k)].

    A 2x2 A in plain floats by the explicit inverse (components/native/numerics/sore.c
    repeats it bit for bit), larger ones by numpy.
    """
    if len(A) == 2:
        (a, b), (c, d) = A
        b0, b1 = B
        q = 0.5 * h
        m00, m01, m10, m11 = 1.0 - q * a, -q * b, -q * c, 1.0 - q * d
        det = m00 * m11 - m01 * m10
        i00, i01, i10, i11 = m11 / det, -m01 / det, -m10 / det, m00 / det
        n00, n01, n10, n11 = 1.0 + q * a, q * b, q * c, 1.0 + q * d
        phi = ((i00 * n00 + i01 * n10, i00 * n01 + i01 * n11),
               (i10 * n00 + i11 * n10, i10 * n01 + i11 * n11))
        g = (q * (i00 * b0 + i01 * b1), q * (i10 * b0 + i11 * b1))
        return phi, g, g
    A, B = np.asarray(A, float), np.asarray(B, float)
    left = np.eye(len(A)) - 0.5 * h * A
    g = np.linalg.solve(left, 0.5 * h * B)
    return np.linalg.solve(left, np.eye(len(A)) + 0.5 * h * A), g, g


def _tuples(P):
    phi, g0, g1 = P
    return tuple(map(tuple, np.asarray(phi).tolist())), tuple(np.asarray(g0).tolist()), tuple(np.asarray(g1).tolist())


def _apply(P, x, e0, e1):
    """Phi x + G0 e0 + G1 e1, summed left to right as sore.c's apply."""
    phi, g0, g1 = P
    if len(x) == 2:           # SORE, the 10 kHz path: the same sums, unrolled
        (p00, p01), (p10, p11) = phi
        return [p00 * x[0] + p01 * x[1] + g0[0] * e0 + g1[0] * e1,
                p10 * x[0] + p11 * x[1] + g0[1] * e0 + g1[1] * e1]
    out = []
    for row, a, b in zip(phi, g0, g1):
        s = row[0] * x[0]
        for j in range(1, len(x)):
            s += row[j] * x[j]
        out.append(s + a * e0 + b * e1)
    return out


def _snap(s):
    r = float(math.floor(s + 0.5))
    return r if abs(s - r) <= TOL else s


class Trigger:
    """Which instants of a sample interval reset; the rules in the module docstring.

    ``instants(k, e0, e1)`` gives ([(theta, level)], state after) for the
    interval (k-1, k] with trigger input e0 at k-1 and e1 at k, committing
    nothing; level is the trigger input's exact value at the instant (0 or
    +-delta), None for a fixed instant. ``state`` = (last non-zero sign, last
    reset position [samples], next fixed instant j).
    """

    def __init__(self, Ts: float, reset_band: float = 0.0, dwell_time: float = 0.0, reset_period: float = 0.0,
                 reset_phase: float = 0.0, sampled: bool = False) -> None:
        self.Ts = positive("Ts", Ts)
        self.band = non_negative("reset_band", reset_band)
        self.dwell = non_negative("dwell_time", dwell_time) / self.Ts
        self.period = non_negative("reset_period", reset_period)
        if 0.0 < self.period < self.Ts:
            raise ValueError(f"reset_period = {self.period:g} must be 0 (off) or >= Ts = {self.Ts:g}")
        self.phase = non_negative("reset_phase", reset_phase)
        self.sampled = bool(sampled)
        self.to_rest()

    def to_rest(self) -> None:
        """Back to rest: no sign seen, no reset yet, the first fixed instant next."""
        self.state = (0.0, -math.inf, 0)

    def _candidates(self, k, e0, e1, last_sign, j):
        found = []
        if self.period > 0.0:
            while len(found) < MAX_INSTANTS:
                pos = _snap((self.phase + j * self.period) / self.Ts)
                if pos > k:
                    break
                found.append((pos - (k - 1), None))
                j += 1
        elif self.band > 0.0:
            d = self.band
            if abs(e0) > d and (abs(e1) <= d or (e0 > 0.0) != (e1 > 0.0)):
                level = d if e0 > 0.0 else -d
                found.append(((e0 - level) / (e0 - e1), level))
        else:
            sign = (e1 > 0.0) - (e1 < 0.0)
            if sign != 0 and last_sign != 0.0 and sign != last_sign:
                found.append((e0 / (e0 - e1) if e0 != 0.0 else 0.0, 0.0))
        return found, j

    def fixed_within(self, k: int, frac: float, state: TriggerState) -> int:
        """The fixed instants that reset in (k, k + frac] samples (0 <= frac < 1, within TOL) from the
        trigger state after sample k: those reset_count counts at k + frac, before the sample that closes
        their interval. 0 for the other triggers (located from that sample) and for the sampled method
        (its resets are at the sample)."""
        if self.period <= 0.0 or self.sampled or frac <= 0.0:
            return 0
        _, last, j = state
        n = 0
        while True:
            pos = _snap((self.phase + j * self.period) / self.Ts)
            if pos - k > frac + TOL:
                return n
            if pos - last >= self.dwell - TOL:      # time regularisation, as in instants
                n += 1
                last = pos
            j += 1

    def instants(self, k: int, e0: float, e1: float) -> tuple[Sequence[tuple[float, float | None]], TriggerState]:
        last_sign, last, j = self.state
        found, j = self._candidates(k, e0, e1, last_sign, j)
        if e1 != 0.0:
            sign_after = math.copysign(1.0, e1)
        else:
            sign_after = last_sign
        if not found:
            return (), (sign_after, last, j)
        accepted = []
        for theta, level in found:
            if self.sampled:
                theta = 1.0
            pos = (k - 1) + theta
            if pos - last < self.dwell - TOL:        # time regularisation
                continue
            accepted.append((theta, level))
            last = pos
        return accepted, (sign_after, last, j)


class ResetElement:
    """Reset element (A, B, C, D, A_rho) at Ts; A_rho a matrix or a scalar gamma (gamma*I).

    ``method`` 0 exact, 1 sampled; trigger options as ``Trigger``. Per sample:
    ``state(e, r)``/``output(e, r)``/``pending_resets(e, r)`` for input e(k)
    (and trigger input r(k); None: the trigger watches e) without committing;
    ``update(e, r)`` commits sample k and returns y(k) = C x(k) + D e(k), ``commit`` x(k).
    """

    def __init__(self, A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike, A_rho: float | ArrayLike, Ts: float,
                 method: int = 0, **trigger: float) -> None:
        self.A = np.atleast_2d(np.asarray(A, float))
        self.B = np.asarray(B, float).reshape(-1)
        self.C = tuple(np.asarray(C, float).reshape(-1).tolist())
        self.D = float(np.squeeze(D))
        self.Ts = positive("Ts", Ts)
        self.A_rho = A_rho
        self.trigger = Trigger(self.Ts, sampled=method == 1, **trigger)
        if method not in (0, 1):
            raise ValueError(f"method = {method:g} must be 0 (exact) or 1 (sampled)")
        self.method = method
        n = len(self.B)
        # gamma, or A_rho's rows with no input columns: _apply's sums without the inputs' terms
        self._rho = float(A_rho) if np.isscalar(A_rho) else (
            tuple(map(tuple, np.asarray(A_rho, float).tolist())), (0.0,) * n, (0.0,) * n)
        self._AB = (tuple(map(tuple, self.A.tolist())), tuple(self.B.tolist()))
        self._full = (self._propagator(self.Ts) if method == 0 else
                      _tuples(trapezoid_propagator(*self._AB, self.Ts)))
        self.to_rest()

    def _propagator(self, h):
        if len(self.B) == 2:
            return sore_ramp_propagator(*self._AB, h)
        return _tuples(ramp_propagator(self.A, self.B, h))

    def to_rest(self) -> None:
        """Back to rest: zero states, no input history, no resets counted."""
        self.x = [0.0] * len(self.B)
        self.e_prev = self.r_prev = 0.0
        self.k = self.reset_count = 0
        self.trigger.to_rest()
        self._pending = None

    def _jump(self, x):
        """The reset of eq. GReset, x -> A_rho x (CgLp's SORE: x_R -> gamma x_R); the one place it is applied."""
        if type(self._rho) is float:
            return [self._rho * v for v in x]
        return _apply(self._rho, x, 0.0, 0.0)

    def _advance(self, e, r):
        if self._pending is not None and self._pending[0] == (e, r):
            return self._pending[1]
        resets, trigger_state = self.trigger.instants(self.k, self.r_prev, e if r is None else r)
        x, e0 = self.x, self.e_prev
        if not resets or self.method == 1:
            x = _apply(self._full, x, e0, e)
            for _ in resets:
                x = self._jump(x)
        else:
            start, e_start = 0.0, e0
            for theta, level in resets:
                # u at the instant: the trigger's exact level when it watches u, else interpolated
                e_at = level if level is not None and r is None else (
                    e if theta == 1.0 else e0 + theta * (e - e0))
                x = self._jump(self._propagate(x, e_start, e_at, (theta - start) * self.Ts))
                start, e_start = theta, e_at
            x = self._propagate(x, e_start, e, (1.0 - start) * self.Ts)
        self._pending = ((e, r), (x, len(resets), trigger_state))
        return self._pending[1]

    def _propagate(self, x, e0, e1, h):
        return list(x) if h <= 0.0 else _apply(self._propagator(h), x, e0, e1)

    def state(self, e: float, r: float | None = None) -> list[float]:
        return self._advance(e, r)[0]

    def pending_resets(self, e: float, r: float | None = None, frac: float = 0.0) -> int:
        """reset_count as it stands once sample e is taken, read frac samples after it."""
        _, count, state = self._advance(e, r)
        return self.reset_count + count + self.trigger.fixed_within(self.k, frac, state)

    def output(self, e: float, r: float | None = None) -> float:
        x = self._advance(e, r)[0]
        return sum(c * v for c, v in zip(self.C, x)) + self.D * e

    def commit(self, e: float, r: float | None = None) -> list[float]:
        """Take sample k; returns x(k)."""
        self.x, count, self.trigger.state = self._advance(e, r)
        self.reset_count += count
        self.e_prev, self.r_prev = e, e if r is None else r
        self.k += 1
        self._pending = None
        return self.x

    def update(self, e: float, r: float | None = None) -> float:
        y = self.output(e, r)
        self.commit(e, r)
        return y

    def snapshot(self) -> tuple:
        return list(self.x), self.e_prev, self.r_prev, self.k, self.reset_count, self.trigger.state

    def restore(self, saved: tuple) -> None:
        x, self.e_prev, self.r_prev, self.k, self.reset_count, self.trigger.state = saved
        self.x = list(x)
        self._pending = None

    def rho_matrix(self) -> np.ndarray:
        n = len(self.B)
        return float(self.A_rho) * np.eye(n) if np.isscalar(self.A_rho) else np.asarray(self.A_rho, float)

    def describing_function(self, omega: ArrayLike, amplitude: float = 1.0,
                            harmonics: Sequence[int] = (1,)) -> np.ndarray:
        """DF (eq. eq:tf) for the zero-crossing trigger, ``describing.band_describing_function``
        for a reset band; other triggers have none (measure: describing.measured_harmonics)."""
        t = self.trigger
        if t.period > 0.0 or t.dwell > 0.0:
            raise ValueError("no describing function for fixed-instant or dwell triggers; "
                             "measure it with components.model.describing.measured_harmonics")
        args = (self.A, self.B, np.array(self.C), self.D, self.rho_matrix())
        if t.band > 0.0:
            return describing.band_describing_function(omega, amplitude, t.band, *args, harmonics=harmonics)
        return describing.describing_function(omega, *args, harmonics=harmonics)


def fore(omega_r: float, Ts: float, gamma: float = 0.0, **options: float) -> ResetElement:
    """First-order reset element 1/(s/omega_r + 1): A = -omega_r, B = omega_r, C = 1, A_rho = gamma."""
    return ResetElement([[-omega_r]], [omega_r], [1.0], 0.0, gamma, Ts, **options)


def clegg(Ts: float, **options: float) -> ResetElement:
    """Clegg integrator 1/s with full reset: A = 0, B = 1, C = 1, A_rho = 0 (paper section 3)."""
    return ResetElement([[0.0]], [1.0], [1.0], 0.0, 0.0, Ts, **options)
