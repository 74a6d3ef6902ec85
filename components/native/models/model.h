/* Interface between the FMI fronts (machine.c, driven by fmi2_glue.c and fmi3_glue.c) and one
 * model's equations.
 *
 * Layout after the Modelica Association's Reference-FMUs: the glue owns the
 * FMI state machine, the variables (by value reference), logging and FMU
 * states; a model file supplies its numeric core through the functions at
 * the end and touches FMI only through the helpers declared here and the
 * front library's refuse (fmi_front.h), so an FMI 3.0 front could drive the
 * same model files.
 *
 * variables.h is generated per model by components/packaging/native_build.py from the
 * pythonfmu slave's declarations (components/fmi/): value references VR_*,
 * MODEL_VARIABLES (the table), MODEL_IDENTIFIER, MODEL_GUID, MODEL_DISCRETE,
 * and for Model Exchange (native_build.py ME_DECLARATIONS) MODEL_N_STATES,
 * MODEL_N_INDICATORS, VR_FIRST_STATE and VR_FIRST_DERIVATIVE.
 *
 * One model file serves both interfaces from the same parameters and
 * model_setup: co-simulation through model_step, model exchange through the
 * model_me_* functions and model_event_update, whose state lives in the same
 * ModelState.
 */
#ifndef RDOB_MODEL_H
#define RDOB_MODEL_H

#include <stddef.h> /* size_t, offsetof */
#include <stdint.h>
#include <string.h>

#include "fmi_front.h" /* Instance (the front's), refuse */
#include "variables.h"

typedef struct ModelState ModelState; /* defined by each model file */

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

/* Co-simulation of a discrete block: the samples since the last instant reached, 0 <= frac < 1
 * (a step that is not a multiple of Ts, an FMI 3.0 early return); 0 at an instant and in model
 * exchange. model_outputs is then called with the inputs that instant took. */
double sample_fraction(const Instance *inst);

/* The start time (fmi2SetupExperiment): model exchange counts its samples from it. */
double start_time_of(const Instance *inst);

/* A refusal: refuse(inst, format, ...) of fmi_front.h, "<instance>: <message> (t = ... s)"
 * at fmi2Error whether logging is on or off; it returns 0 so that `return refuse(...)` reads. */

/* A discrete event (CgLp reset), category logEvents, only when logging is on:
 * log_event(inst, format, ...). */
#define log_event(inst, ...) log_message(inst, LOG_EVENTS, __VA_ARGS__)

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
 * consistent by itself, such as the plant's propagator of its step length), or
 * model exchange's part, which no co-simulation step touches.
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

/* Co-simulation of a discrete block: the first of the model's own events (besides its sample
 * instants) strictly after the sample position now, instant k plus frac samples (0 <= frac < 1):
 * 1 and its position (*at_k, *at_frac, 0 <= *at_frac < 1), or 0 for none. Events are positions on
 * the sample grid, never times compared in seconds (Reference-FMUs' nextEventTime, for a front
 * that hands the events to the importer: FMI 3.0 event mode). */
int model_next_event(Instance *inst, long long k, double frac, long long *at_k, double *at_frac);

/* model_next_event of a block without events of its own. */
#define MODEL_NO_OWN_EVENTS                                                                            \
    int model_next_event(Instance *inst, long long k, double frac, long long *at_k, double *at_frac) { \
        (void)inst, (void)k, (void)frac, (void)at_k, (void)at_frac;                                    \
        return 0;                                                                                      \
    }

/* --- Model Exchange (FMI 2.0 chapter 3), provided by each model file ------------
 * Continuous states x (MODEL_N_STATES), their derivatives and the event
 * indicators (MODEL_N_INDICATORS) are functions of the time (time_at(inst, 0)),
 * x, the inputs in vars() and the discrete state, which changes in
 * model_event_update alone. None of them allocates. Arrays of a model
 * without states or indicators are not touched. */

/* After model_setup: the ME part of the state at rest. Refuses (returns 0) the
 * parameter values ME does not provide, in one line. */
int model_me_setup(Instance *inst);

void model_me_get_states(Instance *inst, double x[]);
void model_me_set_states(Instance *inst, const double x[]);
void model_me_derivatives(Instance *inst, double dx[]);

/* The states' nominal magnitudes (components/model/cores.py state_nominals: the same operations),
 * each > 0: an importer's solver takes its absolute tolerance as rtol times nominal. */
void model_me_nominals(Instance *inst, double nominal[]);
void model_me_event_indicators(Instance *inst, double z[]);

/* Directional derivatives at the current time, states, inputs and discrete state (the ME part of
 * fmi2/3GetDirectionalDerivative): d[vr] of each state derivative (VR_FIRST_DERIVATIVE + i) and
 * Real output for the seeds s[vr] of the states (VR_FIRST_STATE + i) and the inputs, both indexed
 * by value reference (the rest of d is 0). Exact: the linear parts' matrices, and 0 for what is
 * constant between events (a held sample). */
void model_me_directional(Instance *inst, const double s[], double d[]);

/* Outputs at the current time, states and inputs, written into vars(). */
void model_me_outputs(Instance *inst);

/* The discrete jump (a reset, a sample) at an event, the one place it is applied
 * (Reference-FMUs' eventUpdate); *states_changed = 1 when x jumped. */
void model_event_update(Instance *inst, int *states_changed);

/* After an accepted integrator step: 1 when an event must be handled now. */
int model_me_step_event(Instance *inst);

/* The next time event after the current time, INFINITY for none. */
double model_me_next_time_event(Instance *inst);

/* The ME functions of a model without continuous states or event indicators. */
#define MODEL_ME_NO_STATES                                                                  \
    void model_me_get_states(Instance *inst, double x[]) { (void)inst, (void)x; }           \
    void model_me_set_states(Instance *inst, const double x[]) { (void)inst, (void)x; }     \
    void model_me_derivatives(Instance *inst, double dx[]) { (void)inst, (void)dx; }        \
    void model_me_nominals(Instance *inst, double nominal[]) { (void)inst, (void)nominal; } \
    void model_me_event_indicators(Instance *inst, double z[]) { (void)inst, (void)z; }     \
    int model_me_step_event(Instance *inst) {                                               \
        (void)inst;                                                                         \
        return 0;                                                                           \
    }

/* ... and also without a discrete state: an algebraic function of the inputs and the
 * time, its outputs those of model_outputs (Sum, Reference). */
#define MODEL_ME_ALGEBRAIC                                         \
    MODEL_ME_NO_STATES                                             \
    int model_me_setup(Instance *inst) {                           \
        (void)inst;                                                \
        return 1;                                                  \
    }                                                              \
    void model_me_outputs(Instance *inst) { model_outputs(inst); } \
    void model_event_update(Instance *inst, int *states_changed) { \
        (void)inst;                                                \
        *states_changed = 0;                                       \
    }

#endif
