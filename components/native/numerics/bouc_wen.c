/* Bouc-Wen jump, the closed form of components/model/hysteresis.py _jump/_regime:
 * dh/dv = s a_dir - k h along the travelled input v, k = beta + gamma sign(s h). */
#include "portable.h"

#include "bouc_wen.h"
#include "detmath.h"

/* h after travel v of dh/dv = rate - k h (k >= 0 constant). */
static double regime(double h0, double rate, double k, double v) {
    if (k == 0.0) return h0 + rate * v;
    double h_inf = rate / k;
    return h_inf + (h0 - h_inf) * detmath_exp(-k * v);
}

static double jump(const BoucWen *bw, double h0, double du) {
    double s, v, rate;
    if (du > 0.0) {
        s = 1.0;
        v = du;
        rate = bw->a_up;
    } else if (du < 0.0) {
        s = -1.0;
        v = -du;
        rate = -bw->a_down;
    } else {
        return h0;
    }
    if (s * h0 < 0.0) { /* against the motion: k = beta - gamma until h = 0 */
        double k = bw->beta - bw->gamma;
        double v_zero = k != 0.0 ? detmath_log1p(-h0 * k / rate) / k : -h0 / rate;
        if (v_zero >= v) return regime(h0, rate, k, v);
        h0 = 0.0;
        v = v - v_zero;
    }
    return regime(h0, rate, bw->beta + bw->gamma, v);
}

double bouc_wen_peek(const BoucWen *bw, double u) { return jump(bw, bw->h, u - bw->u_last); }

double bouc_wen_commit(BoucWen *bw, double u) {
    bw->h = bouc_wen_peek(bw, u);
    bw->u_last = u;
    return bw->h;
}

double bouc_wen_slope(const BoucWen *bw, double u) {
    double du = u - bw->u_last, s = du < 0.0 ? -1.0 : 1.0, rate = du < 0.0 ? -bw->a_down : bw->a_up;
    double h = jump(bw, bw->h, du), k = s * h < 0.0 ? bw->beta - bw->gamma : bw->beta + bw->gamma;
    return s * (rate - k * h);
}
