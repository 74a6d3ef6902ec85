/* detmath_probe IN OUT: each function of components/native/numerics/detmath.h (exp, log,
 * log1p, sin, cos, sinh, cosh, in this order) on every double of the file IN (little-endian),
 * written one function after the other to the file OUT; for tests/test_detmath.py, also
 * cross-compiled and run under qemu-user and wine. */
#include <stdio.h>
#include <stdlib.h>

#include "detmath.h"

static double (*const FUNCTIONS[])(double) = {detmath_exp, detmath_log,  detmath_log1p, detmath_sin,
                                              detmath_cos, detmath_sinh, detmath_cosh};

int main(int argc, char **argv) {
    FILE *in = argc == 3 ? fopen(argv[1], "rb") : NULL, *out = in ? fopen(argv[2], "wb") : NULL;
    if (!out) {
        fprintf(stderr, "usage: detmath_probe IN OUT\n");
        return 2;
    }
    size_t n = 0, size = 1024;
    double *x = malloc(size * sizeof *x);
    while (x && fread(x + n, sizeof *x, 1, in) == 1)
        if (++n == size) x = realloc(x, (size *= 2) * sizeof *x);
    if (!x) return 3;
    for (size_t f = 0; f < sizeof FUNCTIONS / sizeof FUNCTIONS[0]; f++)
        for (size_t i = 0; i < n; i++) {
            double y = FUNCTIONS[f](x[i]);
            fwrite(&y, sizeof y, 1, out);
        }
    free(x);
    fclose(in);
    return fclose(out) != 0;
}
