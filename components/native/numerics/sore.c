/* SORE ramp propagator: the Taylor series for h|A| < 1, Cayley-Hamilton's closed
 * form in real arithmetic beyond; see components/model/reset_element.py sore_ramp_propagator,
 * whose operations (and their order) this repeats so both give the same bits. */
#include "portable.h"

#include <math.h>

#include "detmath.h"
#include "sore.h"

RampPropagator sore_ramp_propagator(const Sore *sys, double h) {
    double a = sys->a, b = sys->b, c = sys->c, d = sys->d, b0 = sys->b0, b1 = sys->b1;
    double p00, p01, p10, p11, m0[2], m1[2];
    if (h * (fabs(a) + fabs(b) + fabs(c) + fabs(d)) < 1.0) {
        /* term_k = (A h)^k / k!: Phi = sum term_k, M0 = h sum term_k B/(k+1), M1 = h^2 sum term_k B/(k+2) */
        double t00 = 1.0, t01 = 0.0, t10 = 0.0, t11 = 1.0;
        p00 = 1.0;
        p01 = 0.0;
        p10 = 0.0;
        p11 = 1.0;
        m0[0] = b0;
        m0[1] = b1;
        m1[0] = 0.5 * b0;
        m1[1] = 0.5 * b1;
        for (int k = 1; k < 40; k++) {
            double kk = (double)k;
            double n00 = (a * t00 + b * t10) * h / kk, n01 = (a * t01 + b * t11) * h / kk;
            double n10 = (c * t00 + d * t10) * h / kk, n11 = (c * t01 + d * t11) * h / kk;
            t00 = n00;
            t01 = n01;
            t10 = n10;
            t11 = n11;
            double tb0 = t00 * b0 + t01 * b1, tb1 = t10 * b0 + t11 * b1;
            p00 = p00 + t00;
            p01 = p01 + t01;
            p10 = p10 + t10;
            p11 = p11 + t11;
            m0[0] += tb0 / (kk + 1.0);
            m0[1] += tb1 / (kk + 1.0);
            m1[0] += tb0 / (kk + 2.0);
            m1[1] += tb1 / (kk + 2.0);
            if (fabs(t00) + fabs(t01) + fabs(t10) + fabs(t11) < 1e-18) break;
        }
        m0[0] = h * m0[0];
        m0[1] = h * m0[1];
        m1[0] = h * h * m1[0];
        m1[1] = h * h * m1[1];
    } else {
        double s = 0.5 * (a + d), det = a * d - b * c, q2 = s * s - det, ch, sh;
        if (q2 > 0.0) {
            double q = sqrt(q2);
            ch = detmath_cosh(q * h);
            sh = detmath_sinh(q * h) / q;
        } else if (q2 < 0.0) {
            double w = sqrt(-q2);
            ch = detmath_cos(w * h);
            sh = detmath_sin(w * h) / w;
        } else {
            ch = 1.0;
            sh = h;
        }
        double es = detmath_exp(s * h);
        p00 = es * (ch + sh * (a - s));
        p01 = es * sh * b;
        p10 = es * sh * c;
        p11 = es * (ch + sh * (d - s));
        /* M0 = A^-1 (Phi - I) B, M1 = A^-1 (h Phi B - M0) */
        double r0 = p00 * b0 + p01 * b1 - b0, r1 = p10 * b0 + p11 * b1 - b1;
        m0[0] = (d * r0 - b * r1) / det;
        m0[1] = (a * r1 - c * r0) / det;
        r0 = h * (p00 * b0 + p01 * b1) - m0[0];
        r1 = h * (p10 * b0 + p11 * b1) - m0[1];
        m1[0] = (d * r0 - b * r1) / det;
        m1[1] = (a * r1 - c * r0) / det;
    }
    RampPropagator r = {p00, p01, p10, p11, {m1[0] / h, m1[1] / h}, {0.0, 0.0}};
    r.g1[0] = m0[0] - r.g0[0];
    r.g1[1] = m0[1] - r.g0[1];
    return r;
}

RampPropagator sore_trapezoid(const Sore *sys, double h) {
    double a = sys->a, b = sys->b, c = sys->c, d = sys->d, q = 0.5 * h;
    double m00 = 1.0 - q * a, m01 = -q * b, m10 = -q * c, m11 = 1.0 - q * d;
    double det = m00 * m11 - m01 * m10;
    double i00 = m11 / det, i01 = -m01 / det, i10 = -m10 / det, i11 = m00 / det;
    double n00 = 1.0 + q * a, n01 = q * b, n10 = q * c, n11 = 1.0 + q * d;
    RampPropagator r = {i00 * n00 + i01 * n10,
                        i00 * n01 + i01 * n11,
                        i10 * n00 + i11 * n10,
                        i10 * n01 + i11 * n11,
                        {q * (i00 * sys->b0 + i01 * sys->b1), q * (i10 * sys->b0 + i11 * sys->b1)},
                        {0.0, 0.0}};
    r.g1[0] = r.g0[0];
    r.g1[1] = r.g0[1];
    return r;
}
