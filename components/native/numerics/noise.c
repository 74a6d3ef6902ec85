/* SplitMix64 (Vigna) as a counter-based generator and the Box-Muller cosine
 * branch; the same bits as components/model/plant.py standard_normal (log and cos of detmath.h). */
#include "portable.h"

#include <math.h>

#include "detmath.h"
#include "noise.h"

#define GOLDEN UINT64_C(0x9E3779B97F4A7C15)
#define PI 3.141592653589793 /* Python's math.pi */

static uint64_t splitmix64(uint64_t x) {
    uint64_t z = x + GOLDEN;
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    return z ^ (z >> 31);
}

double standard_normal(uint64_t seed, uint64_t k) {
    uint64_t base = seed + UINT64_C(2) * k * GOLDEN;
    uint64_t w1 = splitmix64(base), w2 = splitmix64(base + GOLDEN);
    double u1 = (double)((w1 >> 11) + 1) * 0x1p-53; /* (0, 1]: log(u1) finite */
    double u2 = (double)(w2 >> 11) * 0x1p-53;       /* [0, 1) */
    return sqrt(-2.0 * detmath_log(u1)) * detmath_cos(2.0 * PI * u2);
}
