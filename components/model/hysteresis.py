"""Rate-independent Bouc-Wen hysteresis, integrated exactly over input jumps.

The paper (Fig. fig:DOB, section 2) models the piezo nonlinearity as a
bounded input disturbance: the plant sees u_eff = u - h. It gives no
hysteresis model, only that Duhem-type models are bounded; Bouc-Wen is one.
Here h [V] is a Bouc-Wen state with n = 1, driven by the input voltage u:

    dh/dt = a_dir du/dt - beta |du/dt| h - gamma (du/dt) |h|

with a_dir = alpha (1 + asymmetry) while u rises and alpha (1 - asymmetry)
while it falls (asymmetry = 0: the symmetric loop). The law is
rate-independent, so h depends only on the path of u. Under a sample and
hold u is piecewise constant and h changes only at the jumps; a jump is
integrated in the travelled input v = s (u - u0) >= 0, s = sign(u1 - u0):

    dh/dv = s a_dir - k h,    k = beta + gamma sign(s h)

(at h = 0 the same-sign regime, k = beta + gamma). With k constant this is
linear, h(v) = h_inf + (h0 - h_inf) exp(-k v), h_inf = s a_dir / k. A jump
that starts against the motion (s h0 < 0) runs with k = beta - gamma until
h reaches 0 at the travel v* (closed form, a logarithm) and then with
k = beta + gamma for the rest. The result is exact to rounding: there is
no step size and no integration error, whatever the jump length.

The asymmetry distorts the loop only through gamma: with gamma = 0 it
merely shifts h by alpha asymmetry / beta and the loop stays point
symmetric.

Bounded loop: beta > 0 and -beta < gamma <= beta. beta + gamma > 0 makes
the same-sign regime settle at |h_inf| <= alpha (1 + |asymmetry|) /
(beta + gamma); beta - gamma >= 0 only drives h towards 0 against the
motion. (gamma = -beta is refused: h would grow without bound.)
"""
from __future__ import annotations

from . import detmath
from .validation import finite, greater, in_range, positive


def check_parameters(alpha: float, beta: float, gamma: float,
                     asymmetry: float) -> tuple[float, float, float, float]:
    """Validate (alpha [-], beta [1/V], gamma [1/V], asymmetry [-]); return floats."""
    alpha = positive("alpha", alpha)
    beta = positive("beta", beta)
    gamma = in_range("gamma", gamma, -beta, beta)
    greater("gamma", gamma, "-beta", -beta)
    asymmetry = finite("asymmetry", asymmetry)
    if abs(asymmetry) >= 1.0:
        raise ValueError(f"asymmetry = {asymmetry:g} must be in (-1, 1)")
    return alpha, beta, gamma, asymmetry


def _regime(h0, rate, k, v):
    """h after travel v of dh/dv = rate - k h (k >= 0 constant)."""
    if k == 0.0:
        return h0 + rate * v
    h_inf = rate / k
    return h_inf + (h0 - h_inf) * detmath.exp(-k * v)


def _jump(h0, du, a_up, a_down, beta, gamma):
    """h after the input moves by du, parameters already validated."""
    if du > 0.0:
        s, v, rate = 1.0, du, a_up
    elif du < 0.0:
        s, v, rate = -1.0, -du, -a_down
    else:
        return h0
    if s * h0 < 0.0:                     # against the motion: k = beta - gamma
        k = beta - gamma
        # travel to h = 0: exp(-k v*) = h_inf / (h_inf - h0)
        v_zero = detmath.log1p(-h0 * k / rate) / k if k else -h0 / rate
        if v_zero >= v:
            return _regime(h0, rate, k, v)
        h0, v = 0.0, v - v_zero
    return _regime(h0, rate, beta + gamma, v)


def bouc_wen_jump(h0: float, u0: float, u1: float, alpha: float, beta: float, gamma: float,
                  asymmetry: float = 0.0) -> float:
    """Exact Bouc-Wen state h1 [V] after the input jumps from u0 to u1 [V]."""
    alpha, beta, gamma, asymmetry = check_parameters(alpha, beta, gamma, asymmetry)
    return _jump(float(h0), float(u1) - float(u0), alpha * (1.0 + asymmetry),
                 alpha * (1.0 - asymmetry), beta, gamma)


class BoucWen:
    """Bouc-Wen state (h, u_last) for a sampled-and-held input.

    ``peek(u)`` is h after a jump to u without committing it (an output
    that depends on the current input); ``commit(u)`` makes the jump.
    Both are exact (see the module docstring); the last peek is cached,
    so peek then commit of the same u costs one jump.
    """

    def __init__(self, alpha: float, beta: float, gamma: float, asymmetry: float = 0.0) -> None:
        alpha, beta, gamma, self.asymmetry = check_parameters(alpha, beta, gamma, asymmetry)
        self._params = (alpha * (1.0 + self.asymmetry), alpha * (1.0 - self.asymmetry),
                        beta, gamma)
        self.to_rest()

    def to_rest(self, h: float = 0.0, u: float = 0.0) -> None:
        self.h, self.u_last = float(h), float(u)
        self._peeked = (self.u_last, self.h)

    def peek(self, u: float) -> float:
        if u != self._peeked[0]:
            self._peeked = (u, _jump(self.h, u - self.u_last, *self._params))
        return self._peeked[1]

    def commit(self, u: float) -> float:
        self.h, self.u_last = self.peek(u), u
        return self.h
