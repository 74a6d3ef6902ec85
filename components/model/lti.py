"""Discrete transfer functions: coefficient handling and a direct-form core.

Coefficients follow ``scipy.signal.lfilter``: ``b`` and ``a`` in ascending
powers of z^-1, so H(z) = (b0 + b1 z^-1 + ...) / (a0 + a1 z^-1 + ...).
"""
from __future__ import annotations

import functools
import math
from collections import namedtuple
from typing import TYPE_CHECKING

import numpy as np

from .paper import TS
from .validation import finite

if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping, Sequence

    from numpy.typing import ArrayLike

    Matrix = list[list[float]]
    StateSpace = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


MAX_ORDER = 8
"""Highest filter order an FMU parameter set can hold (MAX_ORDER + 1 coefficients)."""


def padded(coefficients: Iterable[float]) -> list[float]:
    """Coefficients zero-padded to MAX_ORDER + 1 entries, as Python floats."""
    c = [float(v) for v in coefficients]
    if len(c) > MAX_ORDER + 1:
        raise ValueError(f"order {len(c) - 1} exceeds the FMU's maximum order {MAX_ORDER}")
    return c + [0.0] * (MAX_ORDER + 1 - len(c))


def z_inverse(num: ArrayLike, den: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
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


@functools.lru_cache(maxsize=256)     # a sweep builds the same filters at every point
def _pole_radius(a: tuple[float, ...]) -> float:
    """The largest pole modulus of the denominator ``a`` (a0 = 1)."""
    return float(np.max(np.abs(np.roots(a))))


def check_coefficients(b: ArrayLike, a: ArrayLike, name: str = "filter") -> tuple[np.ndarray, np.ndarray]:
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
        radius = _pole_radius(tuple(a.tolist()))
        if radius >= 1.0:
            raise ValueError(f"{name}: pole radius {radius:.6g} is on or outside the unit circle "
                             f"(unstable filter)")
    if b.size == 0:
        b = np.zeros(1)
    return b, a


@functools.lru_cache(maxsize=256)     # a sweep builds the same filters at every point: checked once
def _padded(b, a, name, types):
    """check_coefficients' (b, a), as tuples of floats of one length (DiscreteTF's); ``types``, of their
    values, only tells apart the keys of values that compare equal."""
    b, a = check_coefficients(b, a, name)
    n = max(len(a), len(b))
    return (tuple(b.tolist()) + (0.0,) * (n - len(b)), tuple(a.tolist()) + (0.0,) * (n - len(a)))


class DiscreteTF:
    """One SISO transfer function in transposed direct form II.

    Discrete-time semantics of the project: ``output(u)`` gives
    y(k) = b0 u(k) + s0(k) without touching the state; ``update(u)``
    advances the state to k+1. This is the recursion ``lfilter`` runs.
    Plain floats: at order <= 8 they beat numpy's per-call overhead.
    """

    def __init__(self, b, a, name="filter"):
        try:
            b_list, a_list = np.atleast_1d(b).tolist(), np.atleast_1d(a).tolist()
            key = (tuple(b_list), tuple(a_list), name, tuple(map(type, b_list + a_list)))   # True is not 1.0
            hash(key)
        except TypeError:           # a value that is not a number: check_coefficients names it
            key = None
        b, a = _padded(*key) if key is not None else _padded.__wrapped__(b, a, name, None)
        self.b, self.a = list(b), list(a)
        self.order = len(a) - 1
        self.state = [0.0] * self.order

    @property
    def feedthrough(self) -> bool:
        """True when y(k) depends on u(k) (b0 != 0)."""
        return self.b[0] != 0.0

    def output(self, u: float) -> float:
        return self.b[0] * u + (self.state[0] if self.order else 0.0)

    def update(self, u: float) -> float:
        y = self.output(u)
        s, b, a = self.state, self.b, self.a
        for i in range(self.order - 1):
            s[i] = s[i + 1] + b[i + 1] * u - a[i + 1] * y
        if self.order:
            s[-1] = b[-1] * u - a[-1] * y
        return y

    def to_rest(self) -> None:
        self.state = [0.0] * self.order


def companion_ss(num: Sequence[float], den: Sequence[float]) -> tuple[Matrix, list[float], list[float], float]:
    """(A, B, C, D) of num(s)/den(s) in controllable canonical form, as lists.

    The realisation scipy.signal.tf2ss returns (first row -den[1:]/den[0],
    ones on the subdiagonal, B = e1), written out in plain floats so that
    the native plant (components/native/models/piezo_plant.c) builds it with the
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


def balance(M: Matrix) -> tuple[Matrix, list[float]]:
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


def expm(M: Matrix) -> Matrix:
    """Matrix exponential of a square list-of-lists M, in plain floats.

    expm(M) = D expm(B) D^-1 with (B, d) = balance(M); expm(B) by scaling
    and squaring: B / 2^s with 1-norm <= 1/2 (s from frexp, so the scaling
    is exact), EXPM_TERMS Taylor terms T_k = T_(k-1) X / k summed in order,
    then s squarings. Every sum runs left to right, so
    components/native/numerics/expm.c reproduces it bit for bit; tests compare it with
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


def characteristic_adjugate(A: Matrix) -> tuple[list[float], list[Matrix]]:
    """(c, M) of Faddeev-LeVerrier in plain floats: det(zI - A) = sum_k c[k] z^(n-k) with
    c[0] = 1, and adj(zI - A) = sum_k M[k] z^(n-1-k), k = 0..n-1.

    M_0 = I, c_k = -tr(A M_(k-1)) / k, M_k = A M_(k-1) + c_k I: sums left to
    right (``_matmul``), so the result has the same bits on every machine.
    """
    n = len(A)
    eye = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    c, M = [1.0], [eye]
    for k in range(1, n + 1):
        AM = _matmul(A, M[-1])
        trace = 0.0
        for i in range(n):
            trace += AM[i][i]
        c.append(-trace / k)
        if k < n:
            M.append([[AM[i][j] + (c[-1] if i == j else 0.0) for j in range(n)] for i in range(n)])
    return c, M


def zoh(num: Sequence[float], den: Sequence[float], Ts: float = TS) -> tuple[list[float], list[float]]:
    """(num, den) in descending powers of z of the zero-order-hold discretisation
    of num(s)/den(s) (what scipy.signal.cont2discrete(..., method="zoh") returns,
    to ~1e-15), in plain floats with a fixed order of operations.

    The companion realisation (``companion_ss``) is propagated exactly over Ts,
    [Ad Bd; 0 1] = expm([A B; 0 0] Ts) (``expm``, which the native plant repeats),
    and G(z) = C adj(zI - Ad) Bd / det(zI - Ad) + D by ``characteristic_adjugate``.
    """
    A, B, C, D = companion_ss(num, den)
    n = len(A)
    E = expm([[v * Ts for v in row] + [B[i] * Ts] for i, row in enumerate(A)] + [[0.0] * (n + 1)])
    Ad = [row[:n] for row in E[:n]]
    Bd = [E[i][n] for i in range(n)]
    c, M = characteristic_adjugate(Ad)
    out = [D]
    for k in range(n):
        acc = 0.0
        for i in range(n):
            row = 0.0
            for j in range(n):
                row += M[k][i][j] * Bd[j]
            acc += C[i] * row
        out.append(acc + D * c[k + 1])
    return out, c


# ------------------------------------------------ interconnection and Tustin inverse
Loop = namedtuple("Loop", "A B slices")
"""A closed loop: state matrix, input matrix and {block: its state slice}."""


def _ss(A, B, C, D):
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0] if A.size else 0
    return (A.reshape(n, n), np.asarray(B, float).reshape(n), np.asarray(C, float).reshape(n),
            float(np.squeeze(D)))


def interconnect(blocks: Mapping[str, tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike]],
                connections: Iterable[tuple[str, str, float]],
                inputs: Iterable[tuple[str, str, float]] = ()) -> Loop:
    """Close a loop of SISO blocks (continuous or discrete: same algebra).

    blocks: {name: (A, B, C, D)}; connections: (source, destination, sign),
    a block's input being the signed sum of its sources; inputs: external
    (input name, destination, sign). With y = C x + D u, u = M y + E w, the
    feedthrough is solved as y = (I - D M)^-1 (C x + D E w). Returns
    Loop(A, B, slices): closed-loop state matrix, input matrix (columns in
    first-appearance order of the input names) and {block: state slice}.
    Raises ValueError for an unknown name or an ill-posed loop.
    """
    names = list(blocks)
    idx = {name: i for i, name in enumerate(names)}
    mats = [_ss(*blocks[name]) for name in names]
    offs = np.concatenate([[0], np.cumsum([m[0].shape[0] for m in mats])]).astype(int)
    n, m = offs[-1], len(names)
    A, B, C, D = np.zeros((n, n)), np.zeros((n, m)), np.zeros((m, n)), np.zeros((m, m))
    slices = {}
    for i, (a, b, c, d) in enumerate(mats):
        s = slices[names[i]] = slice(offs[i], offs[i + 1])
        A[s, s], B[s, i], C[i, s], D[i, i] = a, b, c, d
    ext = list(dict.fromkeys(w for w, _, _ in inputs))
    M, E = np.zeros((m, m)), np.zeros((m, len(ext)))
    for src, dst, sign in connections:
        if src not in idx or dst not in idx:
            raise ValueError(f"connection {src} -> {dst}: unknown block")
        M[idx[dst], idx[src]] += sign
    for w, dst, sign in inputs:
        if dst not in idx:
            raise ValueError(f"input {w} -> {dst}: unknown block")
        E[idx[dst], ext.index(w)] += sign
    L = np.eye(m) - D @ M
    if np.linalg.cond(L) > 1e12:
        raise ValueError("ill-posed interconnection: I - D M is singular (algebraic loop of gain 1)")
    Y = np.linalg.solve(L, np.hstack([C, D @ E]))        # y = Y [x; w]
    BM = B @ M
    return Loop(A + BM @ Y[:, :n], BM @ Y[:, n:] + B @ E, slices)


def ztf_ss(b: ArrayLike, a: ArrayLike) -> StateSpace:
    """State space (A, B, C, D) of an lfilter-convention (b, a) in z^-1."""
    n = max(len(b), len(a))
    b, a = np.pad(np.asarray(b, float), (0, n - len(b))), np.pad(np.asarray(a, float), (0, n - len(a)))
    num = np.trim_zeros(b, "f")           # descending powers of z; b0 = 0: strictly proper
    import scipy.signal as sg             # here: the FMUs and `rdob run` need no scipy.signal (1 s to import)
    return sg.tf2ss(num if num.size else [0.0], a)


def d2c_tustin_ss(Ad: ArrayLike, Bd: ArrayLike, Cd: ArrayLike, Dd: ArrayLike, Ts: float = TS) -> StateSpace:
    """Inverse of scipy's bilinear discretisation: Ac = (2/T)(Ad + I)^-1 (Ad - I),
    Bc = (2/T)(Ad + I)^-1 Bd, Cc = 2 Cd (Ad + I)^-1, Dc = Dd - Cd (Ad + I)^-1 Bd."""
    Ad, Bd, Cd = np.atleast_2d(Ad), np.atleast_2d(Bd).reshape(len(Ad), -1), np.atleast_2d(Cd)
    P = np.linalg.inv(Ad + np.eye(len(Ad)))
    return (2.0 / Ts) * P @ (Ad - np.eye(len(Ad))), (2.0 / Ts) * P @ Bd, 2.0 * Cd @ P, \
        np.atleast_2d(Dd) - Cd @ P @ Bd


def d2c_tustin(b: Sequence[float], a: Sequence[float], Ts: float = TS) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) in descending powers of s of the lfilter (b, a): substitute
    z^-1 = (c - s)/(c + s), c = 2/Ts, and clear the (c + s)^n denominators."""
    n = max(len(b), len(a)) - 1
    c = 2.0 / Ts

    def poly(coef):
        out = np.zeros(n + 1)
        for i, v in enumerate(coef):
            out = np.polyadd(out, v * np.polymul(_power([-1.0, c], i), _power([1.0, c], n - i)))
        return out
    num, den = poly(b), poly(a)
    return num / den[0], den / den[0]


def _power(p, k):
    out = np.array([1.0])
    for _ in range(k):
        out = np.polymul(out, p)
    return out
