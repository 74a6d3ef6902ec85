/* Transposed direct form II, same operations as components/model/lti.py DiscreteTF. */
#include "portable.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "checks.h"
#include "df2t.h"

/* Schur-Cohn (step-down) test: all roots of z^n + p1 z^(n-1) + ... + pn strictly
 * inside the unit circle iff every reflection coefficient has |k| < 1. It needs
 * no polynomial roots, which C lacks (Python uses numpy.roots; both refuse a
 * pole radius >= 1). */
static int schur_cohn_stable(const double *a, int n) {
    double p[DF2T_MAX_COEFFICIENTS], q[DF2T_MAX_COEFFICIENTS];
    memcpy(p, a, (size_t)(n + 1) * sizeof p[0]);
    for (int m = n; m >= 1; m--) {
        double k = p[m] / p[0];
        if (!(fabs(k) < 1.0)) return 0;
        for (int i = 0; i < m; i++) q[i] = (p[i] - k * p[m - i]) / (1.0 - k * k);
        memcpy(p, q, (size_t)m * sizeof p[0]);
    }
    return 1;
}

int df2t_setup(Instance *inst, Df2t *f, const double *b, const double *a, int n, const char *bname, const char *aname,
               const char *path) {
    char name[64];
    for (int i = 0; i < n; i++) {
        snprintf(name, sizeof name, "%s[%d]", bname, i);
        if (!check_finite(inst, name, b[i])) return 0;
    }
    for (int i = 0; i < n; i++) {
        snprintf(name, sizeof name, "%s[%d]", aname, i);
        if (!check_finite(inst, name, a[i])) return 0;
    }
    if (n < 1 || a[0] == 0.0)
        return refuse(inst, "%s: leading denominator coefficient %s[0] must be non-zero", path, aname);
    double bn[DF2T_MAX_COEFFICIENTS], an[DF2T_MAX_COEFFICIENTS];
    int nb = n, na = n;
    for (int i = 0; i < n; i++) {
        bn[i] = b[i] / a[0];
        an[i] = a[i] / a[0];
    }
    while (na > 0 && an[na - 1] == 0.0) na--; /* numpy.trim_zeros(., "b") */
    while (nb > 0 && bn[nb - 1] == 0.0) nb--;
    if (na > 1 && !schur_cohn_stable(an, na - 1))
        return refuse(inst, "%s: a pole of %s is on or outside the unit circle (unstable filter; Schur-Cohn test)",
                      path, aname);
    if (nb == 0) bn[nb++] = 0.0;
    int len = na > nb ? na : nb;
    memset(f, 0, sizeof *f);
    for (int i = 0; i < len; i++) {
        f->b[i] = i < nb ? bn[i] : 0.0;
        f->a[i] = i < na ? an[i] : 0.0;
    }
    f->order = len - 1;
    return 1;
}

double df2t_output(const Df2t *f, const Df2tState *x, double u) { return f->b[0] * u + (f->order ? x->s[0] : 0.0); }

double df2t_update(const Df2t *f, Df2tState *x, double u) {
    double y = df2t_output(f, x, u), *s = x->s;
    const int order = f->order;
    /* A loop of at most DF2T_MAX_COEFFICIENTS - 2 passes that leaves at the order: compilers unroll it
     * into straight code. A loop over the order alone is vectorised for long filters, with run-time
     * overlap tests of s, b and a that cost a filter of order 2 to 4 more than its arithmetic. */
    for (int i = 0; i < DF2T_MAX_COEFFICIENTS - 2; i++) {
        if (i >= order - 1) break;
        s[i] = s[i + 1] + f->b[i + 1] * u - f->a[i + 1] * y;
    }
    if (order) s[order - 1] = f->b[order] * u - f->a[order] * y;
    return y;
}
