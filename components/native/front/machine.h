/* The instance machine both FMI fronts of the native FMUs drive (fmi2_glue.c for FMI 2.0,
 * fmi3_glue.c for FMI 3.0): the sample arithmetic of a step, the inputs held between sample
 * instants, the rollback of a step whose outputs are not finite, the values the getters read
 * and the setters write, the FMU state with its checked header, and model exchange's arrays.
 * A front keeps its FMI version's API: its state machine (the State values and MASK_* sets),
 * the functions' signatures and types, and what only its version has (FMI 3.0's events in
 * co-simulation). The words of a message that name the version come from VERSION, so that each
 * front says what it said.
 *
 * A front's struct Instance begins with a Core (C11 6.7.2.1: a pointer to a struct, converted,
 * points to its first member), so that this library reaches the machine without knowing the
 * front's callbacks. */
#ifndef RDOB_MACHINE_H
#define RDOB_MACHINE_H

#include <math.h>
#include <stddef.h>
#include <stdint.h>

#include "fmi_front.h"
#include "model.h"

#define SAMPLE_TOL 1e-9 /* [samples] validation.SAMPLE_TOL, reset_element.TOL */

/* Everything an FMU state holds of the machine: a plain struct, copied as it is (the layout of
 * the FMI 2.0 FMU state, layout 2: a change of it is a new VERSION.state_version). */
typedef struct {
    int state;         /* a State of the front */
    int stale;         /* a parameter changed since model_setup */
    int outputs_valid; /* vars() outputs are those of the current inputs */
    double v[N_VARIABLES];
    double start_time; /* [s] */
    long long k;       /* discrete: the last sample instant reached; continuous: steps */
    double t_base;     /* [s] continuous: time and k when the current step size began */
    long long k_base;
    double h_last;    /* [s] continuous: last step size (NaN: none yet) */
    double step_size; /* [s] discrete: last whole step accepted from an instant, its n and frac */
    long long step_n;
    double step_frac;
    double frac;                              /* [samples] discrete: since instant k, 0 <= frac < 1 */
    double held[N_INPUTS > 0 ? N_INPUTS : 1]; /* frac > 0: the inputs instant k took */
    int me;                                   /* instantiated for model exchange */
    double t_me;                              /* [s] model exchange: the time SetTime gave */
} Machine;

/* The first member of every native front's struct Instance. */
typedef struct {
    Head head; /* name, log choice */
    Machine m;
    ModelState *model;
    ModelState *before_step; /* the state a refused step rolls back to */
    void *extra;             /* the front's own part of an FMU state, VERSION.extra_size bytes (or NULL) */
} Core;

static inline Core *core(const Instance *inst) { return (Core *)inst; }

/* --- provided by the front ---------------------------------------------------------------------- */

/* What differs between the FMI versions in this library's messages and FMU states. */
typedef struct {
    const char *prefix;     /* of the functions' names: "fmi2", "fmi3" */
    int state_instantiated; /* the State after instantiation and reset */
    int states_live;        /* the States an FMU state may hold */
    int states_parameters;  /* the States in which a fixed parameter may be set */
    uint32_t state_magic;   /* of the FMU state's header */
    uint32_t state_version; /* of its layout */
    const char *state_kind; /* "FMU state": what a wrong magic or version is not */
    const char *token_name; /* "GUID": what tells the FMUs apart */
    const char *state_arg;  /* the FMU state argument's name: "FMUstate", "FMUState" */
    size_t boolean_size;    /* sizeof the version's Boolean */
    size_t extra_size;      /* Core.extra's bytes */
} Version;

extern const Version VERSION;

/* The front's part of rest (a new start or a reset): its extra state at rest. */
void rest_extra(Instance *inst);

/* Whether a valid FMU state (its machine and extra) fits this instance's interface, or 0 after
 * refusing: a state is set only on an instance of the kind it came from. */
int state_fits(Instance *inst, const Machine *m, const void *extra);

/* --- the instance ------------------------------------------------------------------------------- */

/* A probe instance, on the caller's stack, of this name: refusals of an instantiation are logged
 * through it like any other; the front sets its callbacks. */
void probe_init(Instance *probe, const char *name);

/* The instance on the heap from the probe (instance_size its bytes): NULL after refusing (`call`:
 * out of memory). Logging as the importer asked, every category. */
Instance *instance_new(const Instance *probe, size_t instance_size, int logging_on, const char *call);

void instance_free(Instance *inst);

/* Reset: the start values, at rest at t = 0, in state_instantiated. */
void machine_reset(Instance *inst);

/* At rest from start_time [s]: no step taken, no input held. */
void machine_rest(Instance *inst, double start_time);

/* model_setup (and model_me_setup) with the instance at rest; 0 after a refusal. */
int machine_setup(Instance *inst);

/* ExitInitializationMode: set up if a parameter changed, then in state `running`. */
int exit_initialization(Instance *inst, int running);

/* Terminate and Reset of an FMI version, alike but for the types (given) and the front's
 * ENTER(instance, mask, "name"), STATUS(ok), Terminated, MASK_Terminate and MASK_Reset. */
#define END_FUNCTIONS(Status, Handle)          \
    Status FMI(Terminate)(Handle c) {          \
        ENTER(c, MASK_Terminate, "Terminate"); \
        core(inst)->m.state = Terminated;      \
        return STATUS(1);                      \
    }                                          \
    Status FMI(Reset)(Handle c) {              \
        ENTER(c, MASK_Reset, "Reset");         \
        machine_reset(inst);                   \
        return STATUS(1);                      \
    }

/* --- values ------------------------------------------------------------------------------------- */

/* The values of a getter whose call checks passed, written as the version's types. */
int read_values_checked(Instance *inst, const unsigned vr[], size_t nvr, VarType type, const char *call, void *out);

/* One value of a setter, set as it passes: earlier ones of a refused call stay set. */
int set_value_checked(Instance *inst, unsigned vr, VarType type, double value, const char *call);

/* Per value reference, what the inline paths below test in one load: 1 << its type for an input
 * (a value set_value takes as it comes, if finite), (1 << its type) << READ_SHIFT for a value
 * read from the table (not time), and NEEDS_OUTPUTS for an output or ME variable that the model
 * computes when asked. */
enum { INPUT_TYPE_MASK = 7, READ_SHIFT = 3, NEEDS_OUTPUTS = 64 };
extern const unsigned char VARIABLE_ACCESS[N_VARIABLES];

/* Outputs (and in ME states, derivatives, indicators) of the current inputs, into the table. */
void refresh_outputs(Instance *inst);

/* read_values_checked, its common case inline: the Real or Integer values of a set-up instance,
 * the outputs computed once if a value needs them. Any other call or value (an error too) is
 * read there from its start, where it gives the same values and the same refusal. */
static inline int read_values(Instance *inst, const unsigned vr[], size_t nvr, VarType type, const char *call,
                              void *out) {
    Machine *m = &core(inst)->m;
    if (type == BOOLEAN || m->stale) return read_values_checked(inst, vr, nvr, type, call, out);
    const unsigned readable = (1u << type) << READ_SHIFT;
    for (size_t i = 0; i < nvr; i++) {
        unsigned r = vr[i];
        if (r >= N_VARIABLES || !(VARIABLE_ACCESS[r] & readable))
            return read_values_checked(inst, vr, nvr, type, call, out);
        if ((VARIABLE_ACCESS[r] & NEEDS_OUTPUTS) && !m->outputs_valid) {
            refresh_outputs(inst);
            m->outputs_valid = 1;
        }
        if (type == REAL) ((double *)out)[i] = m->v[r];
        else ((int32_t *)out)[i] = (int32_t)m->v[r];
    }
    return 1;
}

/* set_value_checked, its common case inline: an input of the call's type set to a finite value,
 * as set_value_checked sets it; every other value goes there. */
static inline int set_value(Instance *inst, unsigned vr, VarType type, double value, const char *call) {
    Machine *m = &core(inst)->m;
    if (vr < N_VARIABLES && (VARIABLE_ACCESS[vr] & INPUT_TYPE_MASK) == 1u << type && isfinite(value)) {
        /* an input set to the same bits keeps the outputs, so does any input between instants
         * of a co-simulation: the outputs are then the last instant's */
        if (!same_bits(m->v[vr], value) && (m->me || m->frac == 0.0)) m->outputs_valid = 0;
        m->v[vr] = value;
        return 1;
    }
    return set_value_checked(inst, vr, type, value, call);
}

/* --- co-simulation steps ------------------------------------------------------------------------ */

/* (n, frac_end) of a step of h [s] from now (RdobSlave._instants): n sample instants reached and
 * frac_end samples after the last (components/model/validation.py sample_instants: the same
 * operations and the same rule); a whole-sample block refuses a step that does not end on an
 * instant after at least one sample, but a step that ends where it began when none_allowed. */
int step_instants(Instance *inst, double h, int none_allowed, long long *n, double *frac_end);

/* The sample instants a step of h [s] reaches from frac samples after an instant (as a double),
 * and the samples after the last of them at its end. */
void sample_instants(double frac, double h, double Ts, double *n, double *frac_end);

/* Advance by n instants to frac_end samples after the last (discrete) or by h [s] (continuous),
 * the inputs held; a step whose outputs are not finite is refused and rolled back. */
int advance_step(Instance *inst, long long n, double frac_end, double h);

/* --- FMU states: a copy of Machine, the front's extra and the model state, with a header -------- */
/* Each function below refuses (0) or acts (1); `call` is the FMI function's name without the
 * version's prefix. */

size_t snapshot_size(void);

/* A state of this FMU and version, or 0 after refusing. */
int snapshot_valid(Instance *inst, const void *state, const char *call);

/* The machine and the front's extra that a valid state holds. */
const Machine *snapshot_machine(const void *state);
const void *snapshot_extra(const void *state);

/* GetFMUstate: into *state (allocated when NULL). */
int snapshot_take(Instance *inst, void **state, const char *call);
/* SetFMUstate: the instance as a valid state that fits it (state_fits) has it. */
int snapshot_set(Instance *inst, const void *state, const char *call);
int snapshot_free(void **state);
/* SerializedFMUstateSize of a valid state. */
int snapshot_measure(Instance *inst, const void *state, size_t *size, const char *call);
/* SerializeFMUstate of a valid state into size bytes. */
int snapshot_serialize(Instance *inst, const void *state, void *bytes, size_t size, const char *call);
/* DeSerializeFMUstate: *state a new state from size bytes. */
int snapshot_read(Instance *inst, const void *bytes, size_t size, void **state, const char *call);

/* The six FMU state functions of an FMI version, alike but for the names and types (given) and
 * the front's ENTER(instance, mask, "name"), MASK_FMUstate and STATUS(ok). */
#define FMU_STATE_FUNCTIONS(Status, Handle, State, Byte, Get, Set, Free, SizeOf, Serialize, Deserialize) \
    Status FMI(Get)(Handle c, State * FMUstate) {                                                        \
        ENTER(c, MASK_FMUstate, #Get);                                                                   \
        return STATUS(snapshot_take(inst, FMUstate, #Get));                                              \
    }                                                                                                    \
    Status FMI(Set)(Handle c, State FMUstate) {                                                          \
        ENTER(c, MASK_FMUstate, #Set);                                                                   \
        return STATUS(snapshot_set(inst, FMUstate, #Set));                                               \
    }                                                                                                    \
    Status FMI(Free)(Handle c, State * FMUstate) {                                                       \
        ENTER(c, MASK_FMUstate, #Free);                                                                  \
        return STATUS(snapshot_free(FMUstate));                                                          \
    }                                                                                                    \
    Status FMI(SizeOf)(Handle c, State FMUstate, size_t * size) {                                        \
        ENTER(c, MASK_FMUstate, #SizeOf);                                                                \
        return STATUS(snapshot_measure(inst, FMUstate, size, #SizeOf));                                  \
    }                                                                                                    \
    Status FMI(Serialize)(Handle c, State FMUstate, Byte serializedState[], size_t size) {               \
        ENTER(c, MASK_FMUstate, #Serialize);                                                             \
        return STATUS(snapshot_serialize(inst, FMUstate, serializedState, size, #Serialize));            \
    }                                                                                                    \
    Status FMI(Deserialize)(Handle c, const Byte serializedState[], size_t size, State *FMUstate) {      \
        ENTER(c, MASK_FMUstate, #Deserialize);                                                           \
        return STATUS(snapshot_read(inst, serializedState, size, FMUstate, #Deserialize));               \
    }

/* --- model exchange ----------------------------------------------------------------------------- */

int me_set_time(Instance *inst, double time, const char *call);

/* The arrays of model exchange: the continuous states set or got, their derivatives, the event
 * indicators, the states' nominals. */
typedef enum { ME_SET_STATES, ME_GET_STATES, ME_DERIVATIVES, ME_INDICATORS, ME_NOMINALS } MeArray;

/* An array x of n values (written but for ME_SET_STATES), n as the model has them. */
int me_array(Instance *inst, MeArray what, double x[], size_t n, const char *call);

/* GetDirectionalDerivative: sensitivity[j] = sum_i d unknowns[j] / d knowns[i] seed[i], the unknowns
 * derivatives or Real outputs, the knowns states or inputs (model_me_directional). */
int me_directional(Instance *inst, const unsigned unknowns[], size_t n_unknowns, const unsigned knowns[],
                   size_t n_knowns, const double seed[], double sensitivity[], const char *call);

/* The function of one array, `ctype` its values' type. */
#define ME_ARRAY_FUNCTION(Status, Handle, name, mask, what, ctype)  \
    Status FMI(name)(Handle c, ctype x[], size_t n) {               \
        ME_ENTER(c, mask, #name);                                   \
        return STATUS(me_array(inst, what, (double *)x, n, #name)); \
    }

/* The model-exchange functions of an FMI version but its event mode, alike but for the names and
 * types (given: the derivatives' function's name) and the front's ME_ENTER(instance, mask,
 * "name"), STATUS(ok), NEED_ARRAY, ContinuousTimeMode and MASK_* (fmi2_states.h's names). */
#define ME_FUNCTIONS(Status, Handle, Real, Boolean, GetDerivatives)                                                   \
    Status FMI(EnterContinuousTimeMode)(Handle c) {                                                                   \
        ME_ENTER(c, MASK_EnterContinuousTimeMode, "EnterContinuousTimeMode");                                         \
        core(inst)->m.state = ContinuousTimeMode;                                                                     \
        return STATUS(1);                                                                                             \
    }                                                                                                                 \
    Status FMI(CompletedIntegratorStep)(Handle c, Boolean noSetFMUStatePriorToCurrentPoint, Boolean * enterEventMode, \
                                        Boolean * terminateSimulation) {                                              \
        (void)noSetFMUStatePriorToCurrentPoint;                                                                       \
        ME_ENTER(c, MASK_CompletedIntegratorStep, "CompletedIntegratorStep");                                         \
        NEED_ARRAY(enterEventMode, 1, "enterEventMode");                                                              \
        NEED_ARRAY(terminateSimulation, 1, "terminateSimulation");                                                    \
        *enterEventMode = model_me_step_event(inst) != 0;                                                             \
        *terminateSimulation = 0;                                                                                     \
        return STATUS(1);                                                                                             \
    }                                                                                                                 \
    Status FMI(SetTime)(Handle c, Real time) {                                                                        \
        ME_ENTER(c, MASK_SetTime, "SetTime");                                                                         \
        return STATUS(me_set_time(inst, time, "SetTime"));                                                            \
    }                                                                                                                 \
    ME_ARRAY_FUNCTION(Status, Handle, SetContinuousStates, MASK_SetContinuousStates, ME_SET_STATES, const Real)       \
    ME_ARRAY_FUNCTION(Status, Handle, GetDerivatives, MASK_GetDerivatives, ME_DERIVATIVES, Real)                      \
    ME_ARRAY_FUNCTION(Status, Handle, GetEventIndicators, MASK_GetEventIndicators, ME_INDICATORS, Real)               \
    ME_ARRAY_FUNCTION(Status, Handle, GetContinuousStates, MASK_GetContinuousStates, ME_GET_STATES, Real)             \
    ME_ARRAY_FUNCTION(Status, Handle, GetNominalsOfContinuousStates, MASK_GetNominals, ME_NOMINALS, Real)

#endif
