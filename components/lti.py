"""Discrete transfer functions: coefficient handling and a direct-form core.

Coefficients follow ``scipy.signal.lfilter``: ``b`` and ``a`` in ascending
powers of z^-1, so H(z) = (b0 + b1 z^-1 + ...) / (a0 + a1 z^-1 + ...).
"""
import math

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


def companion_ss(num, den):
    """(A, B, C, D) of num(s)/den(s) in controllable canonical form, as lists.

    The realisation scipy.signal.tf2ss returns (first row -den[1:]/den[0],
    ones on the subdiagonal, B = e1), written out in plain floats so that
    the native plant (components/native/piezo_plant.c) builds it with the
    same operations. Needs len(num) <= len(den); leading zeros are dropped.
    """
    num = [float(v) for v in num]
    den = [float(v) for v in den]
    while num and num[0] == 0.0:
        num.pop(0)
    while den and den[0] == 0.0:
        den.pop(0)
    if not den or len(num) > len(den):
        raise ValueError("transfer function is improper or has no denominator")
    d0 = den[0]
    num = [0.0] * (len(den) - len(num)) + [v / d0 for v in num]
    den = [v / d0 for v in den]
    n = len(den) - 1
    A = [[-v for v in den[1:]]] + [[1.0 if j == i else 0.0 for j in range(n)] for i in range(n - 1)]
    B = [1.0] + [0.0] * (n - 1)
    C = [num[i + 1] - num[0] * den[i + 1] for i in range(n)]
    return A, B, C, num[0]


EXPM_TERMS = 18
"""Taylor terms of expm after scaling to 1-norm <= 1/2 (the remainder is < 1e-20)."""


def _matmul(X, Y):
    n = len(X)
    out = []
    for i in range(n):
        row = []
        for j in range(n):
            acc = 0.0
            for m in range(n):
                acc += X[i][m] * Y[m][j]
            row.append(acc)
        out.append(row)
    return out


def balance(M):
    """(D^-1 M D, d): diagonal similarity by powers of two, D = diag(d).

    Parlett-Reinsch (radix 2, as LAPACK dgebal without permutations): each
    pass scales row i down and column i up by f until their off-diagonal
    1-norms are within a factor 2. Powers of two make the scaling exact.
    P_n's companion matrix spans 14 decades (1 to a0*b0 ~ 5.6e14); balanced
    its entries are within a few decades, and expm gets 1e-16 instead of 1e-6.
    """
    n = len(M)
    B = [list(row) for row in M]
    d = [1.0] * n
    done = False
    while not done:
        done = True
        for i in range(n):
            c = 0.0
            r = 0.0
            for j in range(n):
                if j != i:
                    c += abs(B[j][i])
                    r += abs(B[i][j])
            if c == 0.0 or r == 0.0:
                continue
            g = r / 2.0
            f = 1.0
            s = c + r
            while c < g:
                f *= 2.0
                c *= 4.0
            g = r * 2.0
            while c > g:
                f /= 2.0
                c /= 4.0
            if (c + r) / f < 0.95 * s:
                done = False
                d[i] *= f
                for j in range(n):
                    B[i][j] /= f
                for j in range(n):
                    B[j][i] *= f
    return B, d


def expm(M):
    """Matrix exponential of a square list-of-lists M, in plain floats.

    expm(M) = D expm(B) D^-1 with (B, d) = balance(M); expm(B) by scaling
    and squaring: B / 2^s with 1-norm <= 1/2 (s from frexp, so the scaling
    is exact), EXPM_TERMS Taylor terms T_k = T_(k-1) X / k summed in order,
    then s squarings. Every sum runs left to right, so
    components/native/expm.c reproduces it bit for bit; tests compare it with
    scipy.linalg.expm.
    """
    n = len(M)
    B, d = balance(M)
    norm = 0.0
    for j in range(n):
        col = 0.0
        for i in range(n):
            col += abs(B[i][j])
        norm = max(norm, col)
    s = math.frexp(norm)[1] + 1 if norm > 0.5 else 0   # norm < 2^e: norm / 2^(e+1) < 1/2
    scale = math.ldexp(1.0, -s)
    X = [[v * scale for v in row] for row in B]
    E = [[(1.0 if i == j else 0.0) + X[i][j] for j in range(n)] for i in range(n)]
    T = X
    for k in range(2, EXPM_TERMS + 1):
        T = [[v / k for v in row] for row in _matmul(T, X)]
        E = [[E[i][j] + T[i][j] for j in range(n)] for i in range(n)]
    for _ in range(s):
        E = _matmul(E, E)
    return [[E[i][j] * d[i] / d[j] for j in range(n)] for i in range(n)]
