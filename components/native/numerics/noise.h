/* Counter-based Gaussian sensor noise (components/model/plant.py standard_normal). */
#ifndef RDOB_NOISE_H
#define RDOB_NOISE_H

#include <stdint.h>

/* Sample k of seed: outputs 2k+1 and 2k+2 of SplitMix64 seeded with seed give
 * u1 in (0, 1] and u2 in [0, 1); the sample is sqrt(-2 ln u1) cos(2 pi u2). */
double standard_normal(uint64_t seed, uint64_t k);

#endif
