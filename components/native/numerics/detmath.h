/* Deterministic elementary functions: exp, log, log1p, sin, cos, sinh, cosh of doubles from
 * +, -, *, / and exact operations only (integer arithmetic, scaling by powers of two), so
 * they give the same bits on every CPU, compiler and C library; the platform libm does not
 * (glibc picks FMA variants per CPU, msvcrt rounds otherwise). components/model/detmath.py
 * repeats every operation in the same order, so the Python cores give the same bits too.
 *
 * Accuracy (tests/test_detmath.py, against mpmath): below 1 ulp, see docs/reproducibility.md.
 * - exp: Cody-Waite reduction x = k ln2 + r with ln2 split in two (k LN2_HI exact), Taylor
 *   series of degree 14 on |r| <= ln2/2, 1 + r summed exactly, 2^k by exact scaling.
 * - log, log1p: x = 2^k (1 + f), sqrt(2)/2 < 1 + f <= sqrt(2), log(1 + f) = 2 atanh(s),
 *   s = f / (2 + f), Taylor series in s^2 to s^25; log1p adds the rounding error of 1 + x.
 * - sin, cos: x = n pi/2 + r with r as a double-double, from the exact product of x's
 *   integer significand with a 192-bit window of the bits of 2/pi (Payne-Hanek in integer
 *   arithmetic on 32- and 64-bit words, the fraction's bits taken by shifts and masks), which
 *   holds for every finite double; Taylor series to x^19 / x^20 on
 *   |r| <= pi/4 with r's tail as a first-order correction.
 * - sinh, cosh: Taylor series for |x| < 1, else from exp(|x|) as a double-double.
 *
 * Header-only and static: each model file gets its own copy, so no symbol needs a prefix
 * when several FMUs are linked into one binary. */
#ifndef RDOB_DETMATH_H
#define RDOB_DETMATH_H

#include <float.h>
#include <stdint.h>
#include <string.h>

/* x87 arithmetic (32-bit x86 without SSE2) would round to 64 bits first: other bits */
#if defined(FLT_EVAL_METHOD) && FLT_EVAL_METHOD != 0
#error "detmath.h needs doubles evaluated in double precision (FLT_EVAL_METHOD 0; on 32-bit x86: -msse2 -mfpmath=sse)"
#endif

/* No contraction into fused multiply-adds, whatever the compiler's default flags: each
 * operation rounds once, as in Python. GCC ignores the standard pragma, clang and MSVC
 * have their own spellings besides. */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC push_options
#pragma GCC optimize("fp-contract=off")
#elif defined(_MSC_VER)
#pragma fp_contract(off)
#else
#pragma STDC FP_CONTRACT OFF
#endif

#define DETMATH_SHIFT 6755399441055744.0       /* 1.5 2^52: (x + SHIFT) - SHIFT rounds x to an integer */
#define DETMATH_LN2_HI 0.6931471806019545      /* ln 2 to a multiple of 2^-32: k LN2_HI is exact, |k| < 2^24 */
#define DETMATH_LN2_LO -4.2009150726810846e-11 /* ln 2 - LN2_HI */
#define DETMATH_INV_LN2 1.4426950408889634
#define DETMATH_PIO2_HI 1.5707963267948966 /* pi/2 = PIO2_HI + PIO2_LO to 107 bits */
#define DETMATH_PIO2_LO 6.123233995736766e-17
#define DETMATH_PIO4 0.7853981633974483
#define DETMATH_SQRT2 1.4142135623730951
#define DETMATH_EXP_MAX 709.782712893384 /* largest x with exp(x) finite */
#define DETMATH_EXP_MIN -745.2           /* exp(x) rounds to 0 below */

static inline uint64_t detmath_bits(double x) {
    uint64_t u;
    memcpy(&u, &x, sizeof u);
    return u;
}

static inline double detmath_from_bits(uint64_t u) {
    double x;
    memcpy(&x, &u, sizeof x);
    return x;
}

static inline double detmath_inf(void) { return detmath_from_bits(UINT64_C(0x7ff0000000000000)); }
static inline double detmath_nan(void) { return detmath_from_bits(UINT64_C(0x7ff8000000000000)); }

/* 2^k for -1022 <= k <= 1023, exactly */
static inline double detmath_pow2(int k) { return detmath_from_bits((uint64_t)(k + 1023) << 52); }

/* y 2^k rounded once (y near 1, |k| <= 1100): the first product is exact */
static inline double detmath_scale(double y, int k) {
    if (k > 1000) return y * detmath_pow2(1000) * detmath_pow2(k - 1000);
    if (k < -1000) return y * detmath_pow2(-1000) * detmath_pow2(k + 1000);
    return y * detmath_pow2(k);
}

/* The rounding error of a * b, exactly (Dekker's product with Veltkamp's split; no FMA) */
static inline double detmath_product_error(double a, double b, double p) {
    double ca = 134217729.0 * a, cb = 134217729.0 * b;
    double ah = ca - (ca - a), bh = cb - (cb - b), al = a - ah, bl = b - bh;
    return ((ah * bh - p) + ah * bl + al * bh) + al * bl;
}

/* c[0] + x (c[1] + x (c[2] + ... + x c[n-1])) */
static inline double detmath_horner(const double *c, int n, double x) {
    double p = c[n - 1];
    for (int i = n - 2; i >= 0; i--) p = c[i] + x * p;
    return p;
}

/* exp(x) = 2^k (hi + lo) for EXP_MIN <= x <= EXP_MAX, hi + lo to ~2^-56 relative */
static inline int detmath_exp_parts(double x, double *hi, double *lo) {
    double kd = x * DETMATH_INV_LN2 + DETMATH_SHIFT;
    kd = kd - DETMATH_SHIFT;
    double rh = x - kd * DETMATH_LN2_HI, rl = kd * DETMATH_LN2_LO, r = rh - rl; /* rh exact */
    /* 1/k!, k = 2..14 */
    static const double E[13] = {0.5,
                                 0.16666666666666666,
                                 0.041666666666666664,
                                 0.008333333333333333,
                                 0.001388888888888889,
                                 0.0001984126984126984,
                                 2.48015873015873e-05,
                                 2.7557319223985893e-06,
                                 2.755731922398589e-07,
                                 2.505210838544172e-08,
                                 2.08767569878681e-09,
                                 1.6059043836821613e-10,
                                 1.1470745597729725e-11};
    double q = r * r * detmath_horner(E, 13, r);
    double s = 1.0 + rh, t = ((1.0 - s) + rh) + (q - rl); /* 1 + rh = s + ((1 - s) + rh) exactly */
    *hi = s + t;
    *lo = t - (*hi - s);
    return (int)kd;
}

static inline double detmath_exp(double x) {
    if (x != x) return x; /* its own bits */
    if (x > DETMATH_EXP_MAX) return detmath_inf();
    if (x < DETMATH_EXP_MIN) return 0.0;
    if (x > -0x1p-54 && x < 0x1p-54) return 1.0 + x;
    double hi, lo;
    int k = detmath_exp_parts(x, &hi, &lo);
    return detmath_scale(hi, k);
}

/* k ln2 + log(1 + f) + c for sqrt(2)/2 - 1 < f <= sqrt(2) - 1 and a small correction c */
static inline double detmath_log_kernel(int k, double f, double c) {
    double s = f / (2.0 + f), z = s * s, hfsq = 0.5 * f * f, dk = (double)k;
    /* 2/(2k+1) */
    static const double L[12] = {0.6666666666666666,  0.4,
                                 0.2857142857142857,  0.2222222222222222,
                                 0.18181818181818182, 0.15384615384615385,
                                 0.13333333333333333, 0.11764705882352941,
                                 0.10526315789473684, 0.09523809523809523,
                                 0.08695652173913043, 0.08};
    double R = z * detmath_horner(L, 12, z);
    /* log(1 + f) = 2 atanh(s) = f - (hfsq - s (hfsq + R)) */
    return dk * DETMATH_LN2_HI - ((hfsq - (s * (hfsq + R) + (dk * DETMATH_LN2_LO + c))) - f);
}

/* u = 2^k m with sqrt(2)/2 < m <= sqrt(2), for finite u > 0 (exact) */
static inline double detmath_split(double u, int *k) {
    int e = 0;
    if (u < 0x1p-1022) {
        u = u * 0x1p54;
        e = -54;
    }
    uint64_t bits = detmath_bits(u);
    double m = detmath_from_bits((bits & UINT64_C(0x000fffffffffffff)) | UINT64_C(0x3ff0000000000000));
    e += (int)(bits >> 52) - 1023;
    if (m > DETMATH_SQRT2) {
        m = 0.5 * m;
        e += 1;
    }
    *k = e;
    return m;
}

static inline double detmath_log(double x) {
    if (x != x) return x; /* its own bits */
    if (x < 0.0) return detmath_nan();
    if (x == 0.0) return -detmath_inf();
    if (x > DBL_MAX) return x;
    int k;
    double m = detmath_split(x, &k);
    return detmath_log_kernel(k, m - 1.0, 0.0); /* m - 1 is exact */
}

static inline double detmath_log1p(double x) {
    if (x != x) return x; /* its own bits */
    if (x < -1.0) return detmath_nan();
    if (x == -1.0) return -detmath_inf();
    if (x > DBL_MAX) return x;
    if (x > -0x1p-54 && x < 0x1p-54) return x;
    double u = 1.0 + x;
    /* 1 + x = u + c exactly (Fast2Sum); log(u + c) = log(u) + c/u to second order */
    double c = x <= 1.0 ? x - (u - 1.0) : 1.0 - (u - x);
    int k;
    double m = detmath_split(u, &k);
    return detmath_log_kernel(k, m - 1.0, c / u);
}

/* 2/pi in 38 words of 32 bits, most significant first: bits 1..1216 after the binary point */
static const uint32_t DETMATH_TWO_OVER_PI[38] = {
    0xa2f9836e, 0x4e441529, 0xfc2757d1, 0xf534ddc0, 0xdb629599, 0x3c439041, 0xfe5163ab, 0xdebbc561,
    0xb7246e3a, 0x424dd2e0, 0x06492eea, 0x09d1921c, 0xfe1deb1c, 0xb129a73e, 0xe88235f5, 0x2ebb4484,
    0xe99c7026, 0xb45f7e41, 0x3991d639, 0x835339f4, 0x9c845f8b, 0xbdf9283b, 0x1ff897ff, 0xde05980f,
    0xef2f118b, 0x5a0a6d1f, 0x6d367ecf, 0x27cb09b7, 0x4f463f66, 0x9e5fea2d, 0x7527bac7, 0xebe5f17b,
    0x3d0739f7, 0x8a5292ea, 0x6bfb5fb1, 0x1f8d5d08, 0x56033046, 0xfc7b6bab};

/* The multi-word integers of the reduction: 32-bit limbs, least significant first, with two
 * zero limbs above the 256 bits that detmath_bits_at may read past its highest bit. */
#define DETMATH_LIMBS 8

/* bit b >= 0 of v */
static inline unsigned detmath_bit(const uint32_t v[DETMATH_LIMBS], int b) { return (v[b >> 5] >> (b & 31)) & 1u; }

/* 53 bits pos .. pos + 52 of v (pos <= 192, its limbs DETMATH_LIMBS + 2 with the top two 0);
 * bits below 0 are 0: the 64 bits from limb pos/32 on, shifted to pos, or for pos < 0 the
 * lowest bits shifted up by -pos */
static inline uint64_t detmath_bits_at(const uint32_t v[DETMATH_LIMBS + 2], int pos) {
    uint64_t r;
    if (pos <= -53) return 0;
    if (pos < 0) {
        r = ((uint64_t)v[1] << 32 | v[0]) << -pos;
    } else {
        int w = pos >> 5, s = pos & 31;
        r = ((uint64_t)v[w + 1] << 32 | v[w]) >> s;
        if (s > 11) r |= (uint64_t)v[w + 2] << (64 - s); /* the 53 bits reach limb w + 2 */
    }
    return r & UINT64_C(0x001fffffffffffff);
}

/* v mod 2^b, 0 < b < 32 DETMATH_LIMBS */
static inline void detmath_keep_low(uint32_t v[DETMATH_LIMBS], int b) {
    int w = b >> 5;
    v[w] &= (1u << (b & 31)) - 1u;
    for (int i = w + 1; i < DETMATH_LIMBS; i++) v[i] = 0;
}

/* The position of the highest set bit of v != 0 (31 - its count of leading zeros), in plain C: no
 * compiler builtin, which not every compiler has */
static inline int detmath_top_bit(uint32_t v) {
    int h = 0;
    if (v >> 16) h += 16, v >>= 16;
    if (v >> 8) h += 8, v >>= 8;
    if (v >> 4) h += 4, v >>= 4;
    if (v >> 2) h += 2, v >>= 2;
    return h + (int)(v >> 1);
}

/* The highest set bit of v below bit b (0 when there is none) */
static inline int detmath_leading_bit(const uint32_t v[DETMATH_LIMBS], int b) {
    for (int i = (b - 1) >> 5; i >= 0; i--)
        if (v[i]) return 32 * i + detmath_top_bit(v[i]);
    return 0;
}

/* x = n pi/2 + (hi + lo), |hi| <= pi/4, for finite |x| > pi/4; returns n mod 4. With
 * x = m 2^E (m the 53-bit significand), x 2/pi mod 4 = m T 2^-fbits mod 4 where T holds the
 * bits p+1 .. p+192 of 2/pi (the bits before p add multiples of 4): an exact integer
 * product, off by < 2^-137 in x 2/pi, so r keeps > 70 bits however close x is to n pi/2. */
static inline int detmath_rem_pio2(double x, double *hi, double *lo) {
    uint64_t bits = detmath_bits(x);
    uint64_t m = (bits & UINT64_C(0x000fffffffffffff)) | UINT64_C(0x0010000000000000);
    int E = (int)((bits >> 52) & 0x7ff) - 1075, p = E > 2 ? E - 2 : 0, fbits = p + 192 - E;
    uint32_t t[6], P[DETMATH_LIMBS + 2] = {0}, a[2] = {(uint32_t)m, (uint32_t)(m >> 32)};
    int w = p >> 5, s = p & 31;
    for (int i = 0; i < 6; i++)
        t[5 - i] = s ? DETMATH_TWO_OVER_PI[w + i] << s | DETMATH_TWO_OVER_PI[w + i + 1] >> (32 - s)
                     : DETMATH_TWO_OVER_PI[w + i];
    for (int j = 0; j < 2; j++) { /* P = m T */
        uint64_t carry = 0;
        for (int i = 0; i < 6; i++) {
            uint64_t v = (uint64_t)a[j] * t[i] + P[i + j] + carry;
            P[i + j] = (uint32_t)v;
            carry = v >> 32;
        }
        P[j + 6] = (uint32_t)carry;
    }
    int n = (int)(detmath_bit(P, fbits) | detmath_bit(P, fbits + 1) << 1);
    int negative = (int)detmath_bit(P, fbits - 1); /* fraction F >= 1/2: x = (n + 1) pi/2 - (1 - F) pi/2 */
    detmath_keep_low(P, fbits);
    if (negative) {
        uint64_t carry = 1; /* 2^fbits - F = (~F + 1) mod 2^fbits */
        for (int i = 0; i < DETMATH_LIMBS; i++) {
            uint64_t v = (uint64_t)(uint32_t)~P[i] + carry;
            P[i] = (uint32_t)v;
            carry = v >> 32;
        }
        detmath_keep_low(P, fbits);
        n = (n + 1) & 3;
    }
    int h = detmath_leading_bit(P, fbits);
    /* the fraction's bits h .. h-105 as a double-double, times pi/2 */
    double fh = (double)detmath_bits_at(P, h - 52) * detmath_pow2(h - 52 - fbits);
    double fl = (double)detmath_bits_at(P, h - 105) * detmath_pow2(h - 105 - fbits);
    double ph = fh * DETMATH_PIO2_HI;
    double pl = detmath_product_error(fh, DETMATH_PIO2_HI, ph) + (fh * DETMATH_PIO2_LO + fl * DETMATH_PIO2_HI);
    double rh = ph + pl, rl = pl - (rh - ph);
    if (negative != (x < 0.0)) {
        rh = -rh;
        rl = -rl;
    }
    *hi = rh;
    *lo = rl;
    return x < 0.0 ? (4 - n) & 3 : n;
}

/* sin(x + y) for |x| <= pi/4, |y| <= ulp(x): Taylor series to x^19 (error < 2^-63 of x),
 * y through sin(x + y) ~ sin(x) + y (1 - x^2/2) */
static inline double detmath_sin_kernel(double x, double y) {
    double z = x * x, v = z * x;
    /* (-1)^k/(2k+1)!, k = 2..9 */
    static const double S[8] = {0.008333333333333333,   -0.0001984126984126984, 2.7557319223985893e-06,
                                -2.505210838544172e-08, 1.6059043836821613e-10, -7.647163731819816e-13,
                                2.8114572543455206e-15, -8.22063524662433e-18};
    double r = detmath_horner(S, 8, z);
    return x - ((z * (0.5 * y - v * r) - y) - v * -0.16666666666666666);
}

/* cos(x + y) for |x| <= pi/4: Taylor series to x^20, y through cos(x + y) ~ cos(x) - x y;
 * 1 - x^2/2 with its rounding error carried */
static inline double detmath_cos_kernel(double x, double y) {
    double z = x * x;
    /* (-1)^k/(2k)!, k = 2..10 */
    static const double C[9] = {0.041666666666666664,   -0.001388888888888889,   2.48015873015873e-05,
                                -2.755731922398589e-07, 2.08767569878681e-09,    -1.1470745597729725e-11,
                                4.779477332387385e-14,  -1.5619206968586225e-16, 4.110317623312165e-19};
    double r = z * detmath_horner(C, 9, z);
    double hz = 0.5 * z, w = 1.0 - hz;
    return w + (((1.0 - w) - hz) + (z * r - x * y));
}

/* sin(x + shift pi/2): sin for shift 0, cos for shift 1 */
static inline double detmath_sin_quadrant(double x, int shift) {
    double a = x < 0.0 ? -x : x, hi = x, lo = 0.0;
    int n = 0;
    if (x != x) return x;
    if (a > DBL_MAX) return detmath_nan();
    if (a < 0x1p-27) return shift ? 1.0 : x;
    if (a > DETMATH_PIO4) n = detmath_rem_pio2(x, &hi, &lo);
    switch ((n + shift) & 3) {
    case 0: return detmath_sin_kernel(hi, lo);
    case 1: return detmath_cos_kernel(hi, lo);
    case 2: return -detmath_sin_kernel(hi, lo);
    default: return -detmath_cos_kernel(hi, lo);
    }
}

static inline double detmath_sin(double x) { return detmath_sin_quadrant(x, 0); }
static inline double detmath_cos(double x) { return detmath_sin_quadrant(x, 1); }

/* e^a and e^-a as double-doubles (eh + el, ih + il), |a| < 22 */
static inline void detmath_exp_pair(double a, double *eh, double *el, double *ih, double *il) {
    int k = detmath_exp_parts(a, eh, el);
    double scale = detmath_pow2(k), p;
    *eh = *eh * scale;
    *el = *el * scale;
    *ih = 1.0 / *eh;
    p = *eh * *ih; /* 1/(eh + el) = ih (1 + (1 - (eh + el) ih)) to second order */
    *il = (((1.0 - p) - detmath_product_error(*eh, *ih, p)) - *el * *ih) * *ih;
}

/* (uh + ul) + (vh + vl) rounded once (Knuth's TwoSum of the heads) */
static inline double detmath_dd_sum(double uh, double ul, double vh, double vl) {
    double s = uh + vh, bv = s - uh, e = (uh - (s - bv)) + (vh - bv);
    return s + (e + (ul + vl));
}

/* e^a / 2 for a >= 22 (where e^-a < 2^-63 e^a), as (e^(a/2))^2 / 2 from a double-double
 * e^(a/2), so that it stays finite up to ln(2 DBL_MAX) */
static inline double detmath_exp_half(double a) {
    double hi, lo;
    if (a > 710.5) return detmath_inf();
    int k = detmath_exp_parts(0.5 * a, &hi, &lo);
    double p = hi * hi, y = p + (detmath_product_error(hi, hi, p) + 2.0 * hi * lo);
    return detmath_scale(0.5 * y, 2 * k);
}

static inline double detmath_sinh(double x) {
    double a = x < 0.0 ? -x : x, eh, el, ih, il;
    if (x != x) return x; /* its own bits */
    if (a < 0x1p-28) return x;
    if (a < 1.0) { /* x + x^3/3! + ... + x^21/21! */
        double z = x * x;
        /* 1/(2k+1)!, k = 1..10 */
        static const double H[10] = {0.16666666666666666,    0.008333333333333333,   0.0001984126984126984,
                                     2.7557319223985893e-06, 2.505210838544172e-08,  1.6059043836821613e-10,
                                     7.647163731819816e-13,  2.8114572543455206e-15, 8.22063524662433e-18,
                                     1.9572941063391263e-20};
        return x + x * (z * detmath_horner(H, 10, z));
    }
    if (a < 22.0) {
        detmath_exp_pair(a, &eh, &el, &ih, &il);
        return (x < 0.0 ? -0.5 : 0.5) * detmath_dd_sum(eh, el, -ih, -il);
    }
    return x < 0.0 ? -detmath_exp_half(a) : detmath_exp_half(a);
}

static inline double detmath_cosh(double x) {
    double a = x < 0.0 ? -x : x, eh, el, ih, il;
    if (x != x) return x; /* its own bits */
    if (a < 0x1p-27) return 1.0;
    if (a < 22.0) { /* no cancellation in e^a + e^-a */
        detmath_exp_pair(a, &eh, &el, &ih, &il);
        return 0.5 * detmath_dd_sum(eh, el, ih, il);
    }
    return detmath_exp_half(a);
}

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC pop_options
#endif

#endif
