/* Matrix exponential of a small square matrix (components/lti.py expm). */
#ifndef RDOB_EXPM_H
#define RDOB_EXPM_H

#define EXPM_MAX 5         /* the plant's augmented [[A, B], [0, 0]] */

/* E = expm(M), n <= EXPM_MAX, row-major n x n; no allocation. */
void expm(int n, const double *M, double *E);

#endif
