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

#include <stddef.h>
#include <stdint.h>

#include "fmi_front.h"
#include "model.h"

#define SAMPLE_TOL 1e-9 /* [samples] validation.SAMPLE_TOL, reset_element.TOL */

/* Everything an FMU state holds of the machine: a plain struct, copied as it is (the layout of
 * the FMI 2.0 FMU state, STATE_VERSION 2 of fmi2_glue.c). */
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
    size_t boolean_size;    /* sizeof the version's Boolean */
    size_t extra_size;      /* Core.extra's bytes */
} Version;

extern const Version VERSION;

/* The front's part of rest (a new start or a reset): its extra state at rest. */
void rest_extra(Instance *inst);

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

/* --- values ------------------------------------------------------------------------------------- */

/* The values of a getter whose call checks passed, written as the version's types. */
int read_values(Instance *inst, const unsigned vr[], size_t nvr, VarType type, const char *call, void *out);

/* One value of a setter, set as it passes: earlier ones of a refused call stay set. */
int set_value(Instance *inst, unsigned vr, VarType type, double value, const char *call);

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

size_t snapshot_size(void);

/* GetFMUstate: into *state (allocated when NULL); 0 after refusing. `call` without the prefix. */
int snapshot_take(Instance *inst, void **state, const char *call);

/* A state of this FMU and version, or 0 after refusing. */
int snapshot_valid(Instance *inst, const void *state, const char *call);

/* The machine and the front's extra that a valid state holds. */
const Machine *snapshot_machine(const void *state);
const void *snapshot_extra(const void *state);

/* SetFMUstate after the front's checks: the instance as the state has it. */
void snapshot_restore(Instance *inst, const void *state);

void snapshot_free(void **state);

/* SerializeFMUstate of a valid state into size bytes; 0 after refusing. */
int snapshot_serialize(Instance *inst, const void *state, void *bytes, size_t size, const char *call);

/* DeSerializeFMUstate: a new state from size bytes (not NULL: the front checked), or NULL after
 * refusing. */
void *snapshot_read(Instance *inst, const void *bytes, size_t size, const char *call);

/* --- model exchange ----------------------------------------------------------------------------- */

int me_set_time(Instance *inst, double time, const char *call);
int me_set_states(Instance *inst, const double x[], size_t nx, const char *call);
int me_get_states(Instance *inst, double x[], size_t nx, const char *call);
int me_derivatives(Instance *inst, double derivatives[], size_t nx, const char *call);
int me_indicators(Instance *inst, double indicators[], size_t ni, const char *call);
int me_nominals(Instance *inst, double nominals[], size_t nx, const char *call);

#endif
