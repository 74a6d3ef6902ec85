/* Discrete transfer function in transposed direct form II (components/model/lti.py
 * DiscreteTF): coefficients as scipy.signal.lfilter's, ascending powers of z^-1. */
#ifndef RDOB_DF2T_H
#define RDOB_DF2T_H

#include "model.h"

#define DF2T_MAX_COEFFICIENTS 9 /* components/fmi/blocks.py MAX_ORDER + 1 */

/* The coefficients, fixed at setup; the state lives apart (Df2tState) so that a
 * model keeps it in the part of its state that a step changes (model.h). */
typedef struct {
    int order;
    double b[DF2T_MAX_COEFFICIENTS], a[DF2T_MAX_COEFFICIENTS];
} Df2t;

typedef struct {
    double s[DF2T_MAX_COEFFICIENTS - 1];
} Df2tState;

/* check_coefficients + DiscreteTF(b, a): finite, a[0] != 0, normalised by a[0],
 * trailing zeros trimmed, poles strictly inside the unit circle (the state starts
 * at zero: the glue zeroes the model state before setup).
 * bname/aname name the coefficient parameters in messages ("b", "a_b", ...). */
int df2t_setup(Instance *inst, Df2t *f, const double *b, const double *a, int n, const char *bname, const char *aname,
               const char *path);

/* y(k) = b0 u(k) + s0(k), the state untouched. */
double df2t_output(const Df2t *f, const Df2tState *x, double u);

/* y(k), and the state advanced to k+1 (the recursion lfilter runs). */
double df2t_update(const Df2t *f, Df2tState *x, double u);

#endif
