/* A C host timing every fmi2DoStep of a loop FMU (rdob export-fmu), as a 10 kHz real-time target calls it:
 * one fmi2DoStep of Ts and one fmi2GetReal of the outputs per cycle, timed together with CLOCK_MONOTONIC.
 *
 *     [FMU_RESOURCES=URI] loop_fmu_timing LIBRARY GUID STEPS VR...
 *
 * FMU_RESOURCES: the fmuResourceLocation passed to fmi2Instantiate (default none: a loop FMU needs none).
 * Compiled with -DUNTIMED, the cycles are not timed and nothing is sorted: what an instruction counter
 * (valgrind --tool=callgrind) sees is then the FMU's work and the loop around it.
 *
 * Prints the median, the 99.99th percentile and the maximum of the cycle times [us] and the last outputs. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env, (void)category;
    if (status != fmi2OK) fprintf(stderr, "%s [%d] %s\n", name, (int)status, message);
}

static int by_value(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

#define BIND(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name)

int main(int argc, char **argv) {
    if (argc < 5) return fprintf(stderr, "usage: %s LIBRARY GUID STEPS VR...\n", argv[0]), 2;
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) return fprintf(stderr, "%s\n", dlerror()), 1;
    BIND(Instantiate);
    BIND(SetupExperiment);
    BIND(EnterInitializationMode);
    BIND(ExitInitializationMode);
    BIND(DoStep);
    BIND(GetReal);
    BIND(Terminate);
    BIND(FreeInstance);
    long steps = atol(argv[3]);
    size_t n = (size_t)(argc - 4);
    fmi2ValueReference vr[64];
    double out[64], h = 1e-4;
    for (size_t i = 0; i < n && i < 64; i++) vr[i] = (fmi2ValueReference)atoi(argv[4 + i]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    const char *resources = getenv("FMU_RESOURCES");
    fmi2Component c =
        Instantiate("loop", fmi2CoSimulation, argv[2], resources ? resources : "", &cb, fmi2False, fmi2False);
    if (!c || SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK ||
        EnterInitializationMode(c) != fmi2OK || ExitInitializationMode(c) != fmi2OK || GetReal(c, vr, n, out))
        return fprintf(stderr, "initialization failed\n"), 1;
    double *us = malloc(sizeof(double) * (size_t)steps);
    for (long k = 0; k < steps; k++) {
#ifdef UNTIMED
        fmi2Status s = DoStep(c, (double)k * h, h, fmi2True);
        s = s > fmi2Warning ? s : GetReal(c, vr, n, out);
        if (s > fmi2Warning) return fprintf(stderr, "step %ld failed\n", k), 1;
        us[k] = 0.0;
#else
        struct timespec a, b;
        clock_gettime(CLOCK_MONOTONIC, &a);
        fmi2Status s = DoStep(c, (double)k * h, h, fmi2True);
        s = s > fmi2Warning ? s : GetReal(c, vr, n, out);
        clock_gettime(CLOCK_MONOTONIC, &b);
        if (s > fmi2Warning) return fprintf(stderr, "step %ld failed\n", k), 1;
        us[k] = (double)(b.tv_sec - a.tv_sec) * 1e6 + (double)(b.tv_nsec - a.tv_nsec) * 1e-3;
#endif
    }
#ifndef UNTIMED
    qsort(us, (size_t)steps, sizeof(double), by_value);
#endif
    printf("cycles %ld median_us %.3f p9999_us %.3f max_us %.3f\n", steps, us[steps / 2],
           us[(long)((double)steps * 0.9999)], us[steps - 1]);
    printf("last");
    for (size_t i = 0; i < n; i++) printf(" %.17g", out[i]);
    printf("\n");
    free(us);
    Terminate(c);
    FreeInstance(c);
    return 0;
}
