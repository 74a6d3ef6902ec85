"""Deterministic elementary functions on Python floats: exp, log, log1p, sin, cos, sinh, cosh.

The same algorithm as components/native/numerics/detmath.h, operation for operation: only
+, -, *, / of floats (each IEEE-rounded once, as in C without contraction) and exact
operations (integers, frexp, scaling by powers of two). So the Python cores and the C
models give the same bits, whatever CPU, libm or numpy build runs them; ``math.exp`` and
``np.exp`` do not promise that. The algorithms and their accuracy are described in the
header and in docs/reproducibility.md.
"""
from __future__ import annotations

import math

SHIFT = 6755399441055744.0            # 1.5 2^52: (x + SHIFT) - SHIFT rounds x to an integer
LN2_HI = 0.6931471806019545           # ln 2 to a multiple of 2^-32: k LN2_HI is exact, |k| < 2^24
LN2_LO = -4.2009150726810846e-11      # ln 2 - LN2_HI
INV_LN2 = 1.4426950408889634
PIO2_HI = 1.5707963267948966          # pi/2 = PIO2_HI + PIO2_LO to 107 bits
PIO2_LO = 6.123233995736766e-17
PIO4 = 0.7853981633974483
SQRT2 = 1.4142135623730951
EXP_MAX = 709.782712893384            # largest x with exp(x) finite
EXP_MIN = -745.2                      # exp(x) rounds to 0 below
TINY_EXP = 2.0 ** -54
TINY_SIN = 2.0 ** -27
TINY_SINH = 2.0 ** -28
SPLIT = 134217729.0                   # 2^27 + 1, Veltkamp's split
# 2/pi: its bits 1..1216 after the binary point (DETMATH_TWO_OVER_PI of the header)
TWO_OVER_PI_BITS = 1216
TWO_OVER_PI = int(
    "a2f9836e4e441529fc2757d1f534ddc0db6295993c439041fe5163abdebbc561b7246e3a424dd2e006492eea"
    "09d1921cfe1deb1cb129a73ee88235f52ebb4484e99c7026b45f7e413991d639835339f49c845f8bbdf9283b"
    "1ff897ffde05980fef2f118b5a0a6d1f6d367ecf27cb09b74f463f669e5fea2d7527bac7ebe5f17b3d0739f7"
    "8a5292ea6bfb5fb11f8d5d0856033046fc7b6bab", 16)
WINDOW = (1 << 192) - 1
# Taylor coefficients, correctly rounded (the tables of detmath.h)
EXP_TAYLOR = (0.5, 0.16666666666666666, 0.041666666666666664, 0.008333333333333333, 0.001388888888888889,
              0.0001984126984126984, 2.48015873015873e-05, 2.7557319223985893e-06, 2.755731922398589e-07,
              2.505210838544172e-08, 2.08767569878681e-09, 1.6059043836821613e-10,
              1.1470745597729725e-11)                                      # 1/k!, k = 2..14
ATANH_TAYLOR = (0.6666666666666666, 0.4, 0.2857142857142857, 0.2222222222222222, 0.18181818181818182,
                0.15384615384615385, 0.13333333333333333, 0.11764705882352941, 0.10526315789473684,
                0.09523809523809523, 0.08695652173913043, 0.08)             # 2/(2k+1), k = 1..12
SIN_TAYLOR = (0.008333333333333333, -0.0001984126984126984, 2.7557319223985893e-06, -2.505210838544172e-08,
              1.6059043836821613e-10, -7.647163731819816e-13, 2.8114572543455206e-15,
              -8.22063524662433e-18)                                       # (-1)^k/(2k+1)!, k = 2..9
COS_TAYLOR = (0.041666666666666664, -0.001388888888888889, 2.48015873015873e-05, -2.755731922398589e-07,
              2.08767569878681e-09, -1.1470745597729725e-11, 4.779477332387385e-14, -1.5619206968586225e-16,
              4.110317623312165e-19)                                       # (-1)^k/(2k)!, k = 2..10
SINH_TAYLOR = (0.16666666666666666, 0.008333333333333333, 0.0001984126984126984, 2.7557319223985893e-06,
               2.505210838544172e-08, 1.6059043836821613e-10, 7.647163731819816e-13, 2.8114572543455206e-15,
               8.22063524662433e-18, 1.9572941063391263e-20)                # 1/(2k+1)!, k = 1..10


def _scale(y: float, k: int) -> float:
    """y 2^k rounded once (y near 1, |k| <= 1100): the first product is exact."""
    if k > 1000:
        return y * math.ldexp(1.0, 1000) * math.ldexp(1.0, k - 1000)
    if k < -1000:
        return y * math.ldexp(1.0, -1000) * math.ldexp(1.0, k + 1000)
    return y * math.ldexp(1.0, k)


def _product_error(a: float, b: float, p: float) -> float:
    """The rounding error of a * b, exactly (Dekker's product with Veltkamp's split)."""
    ca, cb = SPLIT * a, SPLIT * b
    ah, bh = ca - (ca - a), cb - (cb - b)
    al, bl = a - ah, b - bh
    return ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _horner(c: tuple[float, ...], x: float) -> float:
    """c[0] + x (c[1] + x (c[2] + ... + x c[-1]))."""
    p = c[-1]
    for ck in c[-2::-1]:
        p = ck + x * p
    return p


def _exp_parts(x: float) -> tuple[int, float, float]:
    """(k, hi, lo) with exp(x) = 2^k (hi + lo), EXP_MIN <= x <= EXP_MAX: Cody-Waite
    reduction x = k ln2 + r, Taylor series of degree 14 on |r| <= ln2/2."""
    kd = x * INV_LN2 + SHIFT
    kd = kd - SHIFT
    rh = x - kd * LN2_HI               # exact
    rl = kd * LN2_LO
    r = rh - rl
    q = r * r * _horner(EXP_TAYLOR, r)
    s = 1.0 + rh
    t = ((1.0 - s) + rh) + (q - rl)     # 1 + rh = s + ((1 - s) + rh) exactly
    hi = s + t
    return int(kd), hi, t - (hi - s)


def exp(x: float) -> float:
    """e^x, below 1 ulp."""
    if x != x:
        return x
    if x > EXP_MAX:
        return math.inf
    if x < EXP_MIN:
        return 0.0
    if -TINY_EXP < x < TINY_EXP:
        return 1.0 + x
    k, hi, _ = _exp_parts(x)
    return _scale(hi, k)


def _log_kernel(k: int, f: float, c: float) -> float:
    """k ln2 + log(1 + f) + c for sqrt(2)/2 - 1 < f <= sqrt(2) - 1: log(1 + f) = 2 atanh(s),
    s = f / (2 + f), Taylor series in s^2 to s^25."""
    s = f / (2.0 + f)
    z = s * s
    hfsq = 0.5 * f * f
    dk = float(k)
    R = z * _horner(ATANH_TAYLOR, z)
    return dk * LN2_HI - ((hfsq - (s * (hfsq + R) + (dk * LN2_LO + c))) - f)


def _split(u: float) -> tuple[float, int]:
    """(m, k) with u = 2^k m, sqrt(2)/2 < m <= sqrt(2), for finite u > 0 (exact)."""
    m, e = math.frexp(u)                # u = m 2^e, 1/2 <= m < 1
    if m > 0.5 * SQRT2:
        return m, e
    return 2.0 * m, e - 1


def log(x: float) -> float:
    """Natural logarithm, below 1 ulp; NaN below 0, -inf at 0."""
    if x != x:
        return x
    if x < 0.0:
        return math.nan
    if x == 0.0:
        return -math.inf
    if x == math.inf:
        return x
    m, k = _split(x)
    return _log_kernel(k, m - 1.0, 0.0)     # m - 1 is exact


def log1p(x: float) -> float:
    """log(1 + x), below 1 ulp; NaN below -1, -inf at -1."""
    if x != x:
        return x
    if x < -1.0:
        return math.nan
    if x == -1.0:
        return -math.inf
    if x == math.inf:
        return x
    if -TINY_EXP < x < TINY_EXP:
        return x
    u = 1.0 + x
    c = x - (u - 1.0) if x <= 1.0 else 1.0 - (u - x)    # 1 + x = u + c exactly (Fast2Sum)
    m, k = _split(u)
    return _log_kernel(k, m - 1.0, c / u)


def _rem_pio2(x: float) -> tuple[int, float, float]:
    """(n mod 4, hi, lo) with x = n pi/2 + (hi + lo), |hi| <= pi/4, for finite |x| > pi/4:
    x 2/pi mod 4 from the exact product of x's 53-bit significand with 192 bits of 2/pi."""
    frac, e2 = math.frexp(abs(x))
    m = int(math.ldexp(frac, 53))
    E = e2 - 53                         # |x| = m 2^E
    p = E - 2 if E > 2 else 0
    fbits = p + 192 - E
    P = m * ((TWO_OVER_PI >> (TWO_OVER_PI_BITS - p - 192)) & WINDOW)
    n = (P >> fbits) & 3
    F = P & ((1 << fbits) - 1)
    negative = F >> (fbits - 1)         # fraction >= 1/2: x = (n + 1) pi/2 - (1 - F) pi/2
    if negative:
        F = (1 << fbits) - F
        n = (n + 1) & 3
    h = F.bit_length() - 1
    fh = float(F >> (h - 52)) * math.ldexp(1.0, h - 52 - fbits)
    low = F >> (h - 105) if h >= 105 else F << (105 - h)
    fl = float(low & ((1 << 53) - 1)) * math.ldexp(1.0, h - 105 - fbits)
    ph = fh * PIO2_HI
    pl = _product_error(fh, PIO2_HI, ph) + (fh * PIO2_LO + fl * PIO2_HI)
    rh = ph + pl
    rl = pl - (rh - ph)
    if bool(negative) != (x < 0.0):
        rh, rl = -rh, -rl
    return ((4 - n) & 3 if x < 0.0 else n), rh, rl


def _sin_kernel(x: float, y: float) -> float:
    """sin(x + y) for |x| <= pi/4: Taylor series to x^19, y to first order."""
    z = x * x
    v = z * x
    r = _horner(SIN_TAYLOR, z)
    return x - ((z * (0.5 * y - v * r) - y) - v * -0.16666666666666666)


def _cos_kernel(x: float, y: float) -> float:
    """cos(x + y) for |x| <= pi/4: Taylor series to x^20, y to first order."""
    z = x * x
    r = z * _horner(COS_TAYLOR, z)
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * r - x * y))


def _sin_quadrant(x: float, shift: int) -> float:
    """sin(x + shift pi/2): sin for shift 0, cos for shift 1."""
    a = abs(x)
    if x != x:
        return x
    if a == math.inf:
        return math.nan
    if a < TINY_SIN:
        return 1.0 if shift else x
    n, hi, lo = _rem_pio2(x) if a > PIO4 else (0, x, 0.0)
    quadrant = (n + shift) & 3
    if quadrant == 0:
        return _sin_kernel(hi, lo)
    if quadrant == 1:
        return _cos_kernel(hi, lo)
    if quadrant == 2:
        return -_sin_kernel(hi, lo)
    return -_cos_kernel(hi, lo)


def sin(x: float) -> float:
    """Sine, below 1 ulp for every finite x; NaN for NaN and +-inf."""
    return _sin_quadrant(x, 0)


def cos(x: float) -> float:
    """Cosine, below 1 ulp for every finite x; NaN for NaN and +-inf."""
    return _sin_quadrant(x, 1)


def _exp_pair(a: float) -> tuple[float, float, float, float]:
    """e^a and e^-a as double-doubles (eh, el, ih, il), |a| < 22."""
    k, eh, el = _exp_parts(a)
    scale = math.ldexp(1.0, k)
    eh = eh * scale
    el = el * scale
    ih = 1.0 / eh
    p = eh * ih                         # 1/(eh + el) = ih (1 + (1 - (eh + el) ih)) to second order
    return eh, el, ih, (((1.0 - p) - _product_error(eh, ih, p)) - el * ih) * ih


def _dd_sum(uh: float, ul: float, vh: float, vl: float) -> float:
    """(uh + ul) + (vh + vl) rounded once (Knuth's TwoSum of the heads)."""
    s = uh + vh
    bv = s - uh
    e = (uh - (s - bv)) + (vh - bv)
    return s + (e + (ul + vl))


def _exp_half(a: float) -> float:
    """e^a / 2 for a >= 22 (where e^-a < 2^-63 e^a), as (e^(a/2))^2 / 2 from a double-double
    e^(a/2), so that it stays finite up to ln(2 DBL_MAX)."""
    if a > 710.5:
        return math.inf
    k, hi, lo = _exp_parts(0.5 * a)
    p = hi * hi
    y = p + (_product_error(hi, hi, p) + 2.0 * hi * lo)
    return _scale(0.5 * y, 2 * k)


def sinh(x: float) -> float:
    """Hyperbolic sine: Taylor series below 1, else from e^|x| as a double-double."""
    if x != x:
        return x
    a = abs(x)
    if a < TINY_SINH:
        return x
    if a < 1.0:
        z = x * x
        return x + x * (z * _horner(SINH_TAYLOR, z))
    if a < 22.0:
        eh, el, ih, il = _exp_pair(a)
        return (-0.5 if x < 0.0 else 0.5) * _dd_sum(eh, el, -ih, -il)
    return -_exp_half(a) if x < 0.0 else _exp_half(a)


def cosh(x: float) -> float:
    """Hyperbolic cosine, from e^|x| as a double-double (no cancellation in e^a + e^-a)."""
    if x != x:
        return x
    a = abs(x)
    if a < TINY_SIN:
        return 1.0
    if a < 22.0:
        eh, el, ih, il = _exp_pair(a)
        return 0.5 * _dd_sum(eh, el, ih, il)
    return _exp_half(a)
