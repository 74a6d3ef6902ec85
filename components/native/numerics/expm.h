/* Matrix exponential of a small square matrix (components/model/lti.py expm). */
#ifndef RDOB_EXPM_H
#define RDOB_EXPM_H

#define EXPM_MAX 9 /* the plant's [[A, B], [0, 0]]: 7 states, 2 inputs */

/* E = expm(M), n <= EXPM_MAX, row-major n x n; no allocation. */
void expm(int n, const double *M, double *E);

/* The squarings expm(n, M, .) takes: the balanced M's 1-norm is below 2^(s - 1) (0: at most 1/2). */
int expm_squarings(int n, const double *M);

#endif
