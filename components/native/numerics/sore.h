/* Propagators of the SORE R (eq. Reset-lag): exact for a linearly interpolated
 * input, and the trapezoidal rule. */
#ifndef RDOB_SORE_H
#define RDOB_SORE_H

typedef struct {
    double a, b, c, d, b0, b1;
} Sore; /* A = [[a, b], [c, d]], B = [b0, b1] */
typedef struct {
    double p00, p01, p10, p11, g0[2], g1[2];
} RampPropagator;

/* x(h) = P x(0) + g0 e(0) + g1 e(h) for dx/dt = A x + B e, e linear on [0, h];
 * components/model/reset_element.py sore_ramp_propagator, operation for operation. */
RampPropagator sore_ramp_propagator(const Sore *sys, double h);

/* The trapezoidal rule over h as x(h) = P x(0) + g0 e(0) + g1 e(h), g0 = g1
 * (method 1); components/model/reset_element.py trapezoid_propagator, likewise. */
RampPropagator sore_trapezoid(const Sore *sys, double h);

#endif
