"""Discrete transfer functions: coefficient handling and a direct-form core.

Coefficients follow ``scipy.signal.lfilter``: ``b`` and ``a`` in ascending
powers of z^-1, so H(z) = (b0 + b1 z^-1 + ...) / (a0 + a1 z^-1 + ...).
"""
import numpy as np

from .validation import finite


def z_inverse(num, den):
    """Convert num(z)/den(z) (descending powers of z) to lfilter's (b, a).

    Both come back with the same length; a proper transfer function needs
    ``len(num) <= len(den)``.
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, float)), "f")
    if len(num) > len(den):
        raise ValueError(f"transfer function is improper: numerator degree {len(num) - 1} "
                         f"> denominator degree {len(den) - 1}")
    b = np.concatenate([np.zeros(len(den) - len(num)), num])
    return b, den


def check_coefficients(b, a, name="filter"):
    """Validate (b, a) and return them normalised to a0 = 1 and trimmed.

    Refuses a leading denominator coefficient of 0 and any pole on or
    outside the unit circle: a DOB filter must be stable on its own.
    """
    b = np.array([finite(f"{name} b[{i}]", v) for i, v in enumerate(np.atleast_1d(b))])
    a = np.array([finite(f"{name} a[{i}]", v) for i, v in enumerate(np.atleast_1d(a))])
    if a.size == 0 or a[0] == 0.0:
        raise ValueError(f"{name}: leading denominator coefficient a[0] must be non-zero")
    b, a = b / a[0], a / a[0]
    a = np.trim_zeros(a, "b")
    b = np.trim_zeros(b, "b")
    if len(a) > 1:
        radius = float(np.max(np.abs(np.roots(a))))
        if radius >= 1.0:
            raise ValueError(f"{name}: pole radius {radius:.6g} is on or outside the unit circle "
                             f"(unstable filter)")
    if b.size == 0:
        b = np.zeros(1)
    return b, a


class DiscreteTF:
    """One SISO transfer function in transposed direct form II.

    Discrete-time semantics of the project: ``output(u)`` gives
    y(k) = b0 u(k) + s0(k) without touching the state; ``update(u)``
    advances the state to k+1. This is the recursion ``lfilter`` runs.
    Plain floats: at order <= 8 they beat numpy's per-call overhead.
    """

    def __init__(self, b, a, name="filter"):
        b, a = check_coefficients(b, a, name)
        n = max(len(a), len(b))
        self.b = [float(v) for v in np.pad(b, (0, n - len(b)))]
        self.a = [float(v) for v in np.pad(a, (0, n - len(a)))]
        self.order = n - 1
        self.state = [0.0] * self.order

    @property
    def feedthrough(self):
        """True when y(k) depends on u(k) (b0 != 0)."""
        return self.b[0] != 0.0

    def output(self, u):
        return self.b[0] * u + (self.state[0] if self.order else 0.0)

    def update(self, u):
        y = self.output(u)
        s, b, a = self.state, self.b, self.a
        for i in range(self.order - 1):
            s[i] = s[i + 1] + b[i + 1] * u - a[i + 1] * y
        if self.order:
            s[-1] = b[-1] * u - a[-1] * y
        return y

    def reset(self):
        self.state = [0.0] * self.order
