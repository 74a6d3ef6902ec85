/* Interface between the FMI front (fmi2_glue.c) and one model's equations.
 *
 * Layout after the Modelica Association's Reference-FMUs: the glue owns the
 * FMI state machine, the variables (by value reference), logging and FMU
 * states; a model file supplies its numeric core through the functions at
 * the end and touches FMI only through the helpers declared here, so an
 * FMI 3.0 front could drive the same model files.
 *
 * variables.h is generated per model by components/native_build.py from the
 * pythonfmu slave's declarations (components/fmi/): value references VR_*,
 * MODEL_VARIABLES (the table), MODEL_IDENTIFIER, MODEL_GUID, MODEL_DISCRETE.
 */
#ifndef RDOB_MODEL_H
#define RDOB_MODEL_H

#include <stddef.h>   /* size_t, offsetof */
#include <stdint.h>
#include <string.h>

#include "variables.h"

typedef struct Instance Instance;       /* fmi2_glue.c */
typedef struct ModelState ModelState;   /* defined by each model file */

/* --- provided by the glue ------------------------------------------------ */

/* Every variable's value by value reference; Integer and Boolean variables
 * hold whole numbers (Boolean 0 or 1). */
double *vars(Instance *inst);

/* The model's numeric state: model_state_size bytes, plain data (no pointers),
 * copied as they are into FMU states. */
ModelState *state_of(Instance *inst);

/* Discrete: the last sample instant reached, from the start; continuous: steps taken. */
long long steps_taken(const Instance *inst);

/* Discrete: time [s] of the i-th sample that model_step runs (i = 0: the last sample
 * instant at or before now); continuous: now. */
double time_at(const Instance *inst, long long i);

/* Report a refusal: "<instance>: <message> (t = ... s)" at fmi2Error,
 * whether logging is on or off. Returns 0 so that `return refuse(...)` reads. */
int refuse(Instance *inst, const char *format, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;

/* A discrete event (CgLp reset), category logEvents, only when logging is on. */
void log_event(Instance *inst, const char *format, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;

/* a and b have the same bits (-0.0 is not 0.0 to every model; a NaN is itself),
 * compared as integers: inline code where memcmp is a library call. */
static inline int same_bits(double a, double b) {
    uint64_t x, y;
    memcpy(&x, &a, sizeof x);
    memcpy(&y, &b, sizeof y);
    return x == y;
}

/* --- provided by each model file ----------------------------------------- */

extern const size_t model_state_size;

/* The bytes of the state from this offset to its end are all that model_step
 * changes; those before it are fixed by model_setup (or a cache that stays
 * consistent by itself, such as the plant's propagator of its step length).
 * fmi2DoStep keeps a copy of this part alone for the rollback of a refused step;
 * FMU states copy the whole. offsetof(struct ModelState, first changing field),
 * or model_state_size for a model without state. */
extern const size_t model_mutable_offset;

/* Validate the parameters in vars() and set the core up at rest (the
 * Python slave's make_core). Returns 0 after refuse(). */
int model_setup(Instance *inst);

/* Outputs for the current inputs, written into vars(); commits nothing. */
void model_outputs(Instance *inst);

/* Advance with the inputs in vars() held: n samples of Ts (MODEL_DISCRETE; the
 * glue puts each sample's inputs there and decides which samples a step of h
 * runs) or one step of h seconds (continuous). Returns 0 after refuse(). */
int model_step(Instance *inst, long long n, double h);

#endif
