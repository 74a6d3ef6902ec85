/* Balanced scaling-and-squaring Taylor expm, operation for operation as
 * components/model/lti.py balance() and expm(), so the plant's ZOH propagator
 * (eq. plantnominal, exact per step) has the same bits in C and Python. */
#include "portable.h"

#include <math.h>
#include <string.h>

#include "expm.h"

#define EXPM_TERMS 18 /* components/model/lti.py EXPM_TERMS */
#define AT(X, i, j) X[(i)*EXPM_MAX + (j)]

static void matmul(int n, const double *X, const double *Y, double *out) {
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double acc = 0.0;
            for (int m = 0; m < n; m++) acc += AT(X, i, m) * AT(Y, m, j);
            AT(out, i, j) = acc;
        }
}

/* Parlett-Reinsch balancing by powers of two: B = D^-1 B D in place, D = diag(d). */
static void balance(int n, double *B, double *d) {
    for (int i = 0; i < n; i++) d[i] = 1.0;
    int done = 0;
    while (!done) {
        done = 1;
        for (int i = 0; i < n; i++) {
            double c = 0.0, r = 0.0;
            for (int j = 0; j < n; j++)
                if (j != i) {
                    c += fabs(AT(B, j, i));
                    r += fabs(AT(B, i, j));
                }
            if (c == 0.0 || r == 0.0) continue;
            double g = r / 2.0, f = 1.0, s = c + r;
            while (c < g) {
                f *= 2.0;
                c *= 4.0;
            }
            g = r * 2.0;
            while (c > g) {
                f /= 2.0;
                c /= 4.0;
            }
            if ((c + r) / f < 0.95 * s) {
                done = 0;
                d[i] *= f;
                for (int j = 0; j < n; j++) AT(B, i, j) /= f;
                for (int j = 0; j < n; j++) AT(B, j, i) *= f;
            }
        }
    }
}

/* B = M balanced (d its scaling); the squarings s: the 1-norm of B / 2^s <= 1/2. */
static int balanced(int n, const double *M, double *B, double *d) {
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) AT(B, i, j) = M[i * n + j];
    balance(n, B, d);
    double norm = 0.0;
    for (int j = 0; j < n; j++) {
        double col = 0.0;
        for (int i = 0; i < n; i++) col += fabs(AT(B, i, j));
        if (col > norm) norm = col;
    }
    int s = 0;
    if (norm > 0.5) {
        frexp(norm, &s);
        s += 1;
    }
    return s;
}

int expm_squarings(int n, const double *M) {
    double B[EXPM_MAX * EXPM_MAX], d[EXPM_MAX];
    return balanced(n, M, B, d);
}

void expm(int n, const double *M, double *E) {
    double B[EXPM_MAX * EXPM_MAX], X[EXPM_MAX * EXPM_MAX], T[EXPM_MAX * EXPM_MAX];
    double W[EXPM_MAX * EXPM_MAX], S[EXPM_MAX * EXPM_MAX], d[EXPM_MAX];
    int s = balanced(n, M, B, d);
    double scale = ldexp(1.0, -s);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            AT(X, i, j) = AT(B, i, j) * scale;
            AT(S, i, j) = (i == j ? 1.0 : 0.0) + AT(X, i, j);
        }
    memcpy(T, X, sizeof T);
    for (int k = 2; k <= EXPM_TERMS; k++) {
        matmul(n, T, X, W);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                AT(T, i, j) = AT(W, i, j) / (double)k;
                AT(S, i, j) = AT(S, i, j) + AT(T, i, j);
            }
    }
    for (int q = 0; q < s; q++) {
        matmul(n, S, S, W);
        memcpy(S, W, sizeof S);
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) E[i * n + j] = AT(S, i, j) * d[i] / d[j];
}
