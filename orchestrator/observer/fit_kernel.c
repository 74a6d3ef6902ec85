/* The harmonic fit's per-run arithmetic (orchestrator/observer/results.py, harmonic_fit), in C with the
 * rounding of the numpy code it replaces, operation for operation:
 *   - a sum over a 1-D array is numpy's pairwise sum (numpy/_core/src/umath/loops_utils.h.src,
 *     DOUBLE_pairwise_sum, from the identity 0), the order numpy's add.reduce uses on a contiguous array;
 *   - a sum over the rows of a block (numpy's reduction over the first axis) adds row after row;
 *   - every product is rounded before it is added: compiled with -ffp-contract=off (no fused multiply-add).
 * So the C and the numpy code give the same bits on every machine (tests/test_metric_registry.py). */
#include <stddef.h>

#define PW_BLOCKSIZE 128

static double pairwise_sum(const double *a, ptrdiff_t n) {
    if (n < 8) {
        double res = 0.0;
        for (ptrdiff_t i = 0; i < n; i++) res += a[i];
        return res;
    }
    if (n <= PW_BLOCKSIZE) {
        double r[8];
        ptrdiff_t i;
        for (int j = 0; j < 8; j++) r[j] = a[j];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++) r[j] += a[i + j];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++) res += a[i];
        return res;
    }
    ptrdiff_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise_sum(a, n2) + pairwise_sum(a + n2, n - n2);
}

/* Two lanes of doubles (GCC's and clang's vector extension, SSE2 or NEON; unaligned access allowed): each lane
 * rounds as a scalar does, so a lane-wise product and sum are those of the scalar loop, two at a time. */
typedef double lanes __attribute__((vector_size(16), aligned(8)));

/* c[b k], s[b k] = sum over the rows r of block b (block rows, the last one shorter) of e[r] cos[r k], e[r] sin[r k];
 * cos and sin are block x width (results._phasors), the same table for every block. Each sum adds row after row,
 * from 0, in registers: 8 columns at a time, for every block in turn, so that those columns of the table stay in
 * the cache from one block to the next. */
void rdob_block_sums(const double *e, ptrdiff_t n, const double *cos, const double *sin, ptrdiff_t width,
                     ptrdiff_t block, double *c, double *s) {
    ptrdiff_t blocks = (n + block - 1) / block, wide = width - width % 8;
    for (ptrdiff_t k = 0; k < wide; k += 8) {
        for (ptrdiff_t b = 0; b < blocks; b++) {
            const double *eb = e + b * block;
            ptrdiff_t rows = n - b * block < block ? n - b * block : block;
            lanes c0 = {0.0, 0.0}, c1 = c0, c2 = c0, c3 = c0, s0 = c0, s1 = c0, s2 = c0, s3 = c0;
            for (ptrdiff_t r = 0; r < rows; r++) {
                const double *cr = cos + r * width + k, *sr = sin + r * width + k;
                double v = eb[r];
                c0 += v * *(const lanes *)cr;
                c1 += v * *(const lanes *)(cr + 2);
                c2 += v * *(const lanes *)(cr + 4);
                c3 += v * *(const lanes *)(cr + 6);
                s0 += v * *(const lanes *)sr;
                s1 += v * *(const lanes *)(sr + 2);
                s2 += v * *(const lanes *)(sr + 4);
                s3 += v * *(const lanes *)(sr + 6);
            }
            double *cb = c + b * width + k, *sb = s + b * width + k;
            *(lanes *)cb = c0;
            *(lanes *)(cb + 2) = c1;
            *(lanes *)(cb + 4) = c2;
            *(lanes *)(cb + 6) = c3;
            *(lanes *)sb = s0;
            *(lanes *)(sb + 2) = s1;
            *(lanes *)(sb + 4) = s2;
            *(lanes *)(sb + 6) = s3;
        }
    }
    for (ptrdiff_t k = wide; k < width; k++) {
        for (ptrdiff_t b = 0; b < blocks; b++) {
            const double *eb = e + b * block;
            ptrdiff_t rows = n - b * block < block ? n - b * block : block;
            double ck = 0.0, sk = 0.0;
            for (ptrdiff_t r = 0; r < rows; r++) {
                ck += eb[r] * cos[r * width + k];
                sk += eb[r] * sin[r * width + k];
            }
            c[b * width + k] = ck;
            s[b * width + k] = sk;
        }
    }
}

/* x with L L^T x = r (results.cholesky_substitute): L and upper = L^T row-major n x n, diagonal its diagonal;
 * y and scratch n doubles each. */
void rdob_substitute(const double *L, const double *upper, const double *diagonal, const double *r, ptrdiff_t n,
                     double *y, double *x, double *scratch) {
    for (ptrdiff_t i = 0; i < n; i++) {
        for (ptrdiff_t j = 0; j < i; j++) scratch[j] = L[i * n + j] * y[j];
        y[i] = (r[i] - pairwise_sum(scratch, i)) / diagonal[i];
    }
    for (ptrdiff_t i = n - 1; i >= 0; i--) {
        ptrdiff_t m = n - 1 - i;
        for (ptrdiff_t j = 0; j < m; j++) scratch[j] = upper[i * n + i + 1 + j] * x[i + 1 + j];
        x[i] = (y[i] - pairwise_sum(scratch, m)) / diagonal[i];
    }
}

/* (2 sum h rhs - sum h (G h)) / count, G = gram[1:, 1:] (gram row-major (m+1) x (m+1)), h and rhs m doubles
 * (results.harmonic_fit's ``removed``); scratch 2 m doubles. */
double rdob_removed(const double *gram, const double *h, const double *rhs, ptrdiff_t m, double count,
                    double *scratch) {
    double *products = scratch, *gh = scratch + m;
    for (ptrdiff_t i = 0; i < m; i++) {
        const double *row = gram + (i + 1) * (m + 1) + 1;
        for (ptrdiff_t j = 0; j < m; j++) products[j] = row[j] * h[j];
        gh[i] = pairwise_sum(products, m);
    }
    for (ptrdiff_t i = 0; i < m; i++) products[i] = h[i] * rhs[i];
    double first = 2.0 * pairwise_sum(products, m);
    for (ptrdiff_t i = 0; i < m; i++) products[i] = h[i] * gh[i];
    return (first - pairwise_sum(products, m)) / count;
}
