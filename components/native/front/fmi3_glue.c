/* FMI 3.0 front of the native rdob-cosim FMUs: co-simulation (with and without event mode)
 * and model exchange in one binary, on the front library (fmi_front.h) and the same model
 * files as the FMI 2.0 front (models/model.h).
 *
 * The discipline of fmi2_glue.c: each function first checks that it is allowed in the
 * instance's state (the MASK_* sets below, from the state machines of FMI 3.0 sections 3.2
 * and 4.2), then its arguments, then acts. A refused call returns fmi3Error, leaves the
 * instance as it was and logs one line naming the variable, the value and the time, also
 * when logging is off.
 *
 * Co-simulation runs the FMI 2.0 kind's steps: the sample instants k Ts in (t, t + h] with
 * the inputs held (fmi2_glue.c sample_instants), the same bits. With eventModeUsed the
 * events inside a step are the importer's to handle (FMI 3.0 section 4.2.2):
 * - the sample instants of a block with a discrete state are time events, and so are
 *   CgLp's fixed reset instants start + reset_phase + j reset_period (off the sample
 *   grid too); a crossing of the interpolated input is located, and its reset made, in
 *   the interval that ends at the sample instant where the input that crossed is taken,
 *   so it is handed over at that instant;
 * - with earlyReturnAllowed fmi3DoStep stops at the first event before the step's end
 *   (earlyReturn, eventHandlingNeeded, lastSuccessfulTime the event's time); without it
 *   the step runs to its end and eventHandlingNeeded says that it held an event;
 * - event positions are sample counts (the integer k and the fraction in [0, 1) of the
 *   sample arithmetic), compared as such: an event is never mistaken for a communication
 *   point that is close in seconds;
 * - the reset's jump stays inside the exact solution over the sample interval that holds
 *   it (cglp.c advance): y and reset_count show it at the sample instant that ends that
 *   interval, as in the FMI 2.0 kind. fmi3UpdateDiscreteStates changes no state of a
 *   co-simulation instance: it makes the outputs those of the inputs set in event mode.
 * Without event mode the FMU handles its events itself and gives the FMI 2.0 outputs.
 *
 * Model exchange is fmi2_glue.c's: the model's discrete state changes in
 * fmi3UpdateDiscreteStates alone (model_event_update).
 *
 * Real-time: everything is allocated at instantiation; stepping, the getters and setters,
 * the derivatives, indicators and event update allocate nothing. Only fmi3GetFMUState and
 * fmi3DeserializeFMUState allocate (a state copy).
 */
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model.h"

const char *const TYPE_NAMES[] = {"Float64", "Int32", "Boolean"};

/* --- the state machine (FMI 3.0 sections 3.2 and 4.2; no configuration mode: no structural parameters) */

typedef enum {
    Instantiated = 1 << 0,
    InitializationMode = 1 << 1,
    EventMode = 1 << 2,
    StepMode = 1 << 3,           /* co-simulation */
    ContinuousTimeMode = 1 << 4, /* model exchange */
    Terminated = 1 << 5
} State;

#define ANY_LIVE (Instantiated | InitializationMode | EventMode | StepMode | ContinuousTimeMode | Terminated)
#define RUNNING (EventMode | StepMode | ContinuousTimeMode)
#define MASK_EnterInitializationMode Instantiated
#define MASK_ExitInitializationMode InitializationMode
#define MASK_EnterEventMode (StepMode | ContinuousTimeMode)
#define MASK_Terminate RUNNING
#define MASK_Get (InitializationMode | RUNNING | Terminated)
#define MASK_Set (Instantiated | InitializationMode | RUNNING)
#define MASK_SetFixed (Instantiated | InitializationMode)
#define MASK_UpdateDiscreteStates EventMode
#define MASK_EnterStepMode EventMode
#define MASK_DoStep StepMode
#define MASK_EnterContinuousTimeMode EventMode
#define MASK_CompletedIntegratorStep ContinuousTimeMode
#define MASK_SetTime (EventMode | ContinuousTimeMode)
#define MASK_SetContinuousStates (EventMode | ContinuousTimeMode)
#define MASK_GetStates (InitializationMode | RUNNING | Terminated)
#define MASK_GetNominals (Instantiated | MASK_GetStates)

static const char *state_name(int state) {
    switch (state) {
    case Instantiated: return "instantiated";
    case InitializationMode: return "initialization mode";
    case EventMode: return "event mode";
    case StepMode: return "step mode";
    case ContinuousTimeMode: return "continuous-time mode";
    case Terminated: return "terminated";
    default: return "error";
    }
}

/* --- the instance ------------------------------------------------------------------------------ */

/* Everything an FMU state holds: a plain struct, copied as it is. */
typedef struct {
    int state;
    int stale;         /* a parameter changed since model_setup */
    int outputs_valid; /* vars() outputs are those of the current inputs */
    double v[N_VARIABLES];
    double start_time;
    long long k;   /* discrete: the last sample instant reached; continuous: steps */
    double t_base; /* continuous: time and k when the current step size began */
    long long k_base;
    double h_last;    /* continuous: last step size (NaN: none yet) */
    double step_size; /* discrete: last whole step accepted from an instant, its n and frac */
    long long step_n;
    double step_frac;
    double frac;                              /* discrete: samples since instant k, 0 <= frac < 1 */
    double held[N_INPUTS > 0 ? N_INPUTS : 1]; /* frac > 0: the inputs instant k took */
    int me;                                   /* instantiated for model exchange */
    int event_mode, early_return;             /* co-simulation: eventModeUsed, earlyReturnAllowed */
    double next_instant;                      /* event mode: index j of the next fixed reset instant */
    double t_me;                              /* model exchange: the time fmi3SetTime gave */
} Machine;

struct Instance {
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment environment;
    Head head;
    Machine m;
    ModelState *model;
    ModelState *before_step; /* the state a refused step rolls back to */
};

double *vars(Instance *inst) { return inst->m.v; }
ModelState *state_of(Instance *inst) { return inst->model; }
long long steps_taken(const Instance *inst) { return inst->m.k; }
double start_time_of(const Instance *inst) { return inst->m.start_time; }
Head *head_of(Instance *inst) { return &inst->head; }

/* Discrete: start + (k + i) Ts (no accumulated rounding); continuous: t_base + (k - k_base) h. */
double time_at(const Instance *inst, long long i) {
    const Machine *m = &inst->m;
    if (m->me) return m->t_me;
#if MODEL_DISCRETE
    return m->start_time + (double)(m->k + i) * m->v[VR_Ts];
#else
    (void)i;
    return m->k == m->k_base ? m->t_base : m->t_base + (double)(m->k - m->k_base) * m->h_last;
#endif
}

double time_now(const Instance *inst) {
#if MODEL_DISCRETE
    if (!inst->m.me) return time_at(inst, 0) + inst->m.frac * inst->m.v[VR_Ts];
#endif
    return time_at(inst, 0);
}

/* The FMI 3.0 logger takes the text as it is (no format). */
void emit(Instance *inst, int status, const char *category, const char *text) {
    if (inst->logger) inst->logger(inst->environment, (fmi3Status)status, category, text);
}

#define ENTER(instance, mask, fname)                                                           \
    Instance *inst = (Instance *)(instance);                                                   \
    if (!inst) return fmi3Error; /* no logger to write to */                                   \
    if (!(inst->m.state & (mask))) {                                                           \
        refuse(inst, "fmi3" fname " is not allowed in state '%s'", state_name(inst->m.state)); \
        return fmi3Error;                                                                      \
    }
#define NEED_ARRAY(p, n, what) \
    if (!check_array(inst, p, n, what)) return fmi3Error
#define FAIL(...) return refuse(inst, __VA_ARGS__), fmi3Error

/* A function of one interface only, `me` 1 for model exchange. */
#define ONLY(me_wanted, fname)                                                                                      \
    if (inst->m.me != (me_wanted))                                                                                  \
    FAIL("fmi3" fname " is a %s function, this instance runs %s", (me_wanted) ? "model-exchange" : "co-simulation", \
         inst->m.me ? "model exchange" : "co-simulation")

/* --- helpers ----------------------------------------------------------------------------------- */

static void set_start_values(Machine *m) {
    for (int i = 0; i < N_VARIABLES; i++) m->v[i] = VARIABLES[i].start;
}

static void rest(Machine *m, double start_time) {
    m->start_time = start_time;
    m->k = 0;
    m->t_base = start_time;
    m->k_base = 0;
    m->h_last = NAN;
    m->step_size = NAN;
    m->step_n = 0;
    m->step_frac = 0.0;
    m->frac = 0.0;
    memset(m->held, 0, sizeof m->held);
    m->outputs_valid = 0;
    m->next_instant = 0.0;
    m->t_me = start_time;
}

static int setup(Instance *inst) {
    rest(&inst->m, inst->m.start_time);
    memset(inst->model, 0, model_state_size);
    if (!model_setup(inst) || (inst->m.me && !model_me_setup(inst))) {
        inst->m.stale = 1;
        return 0;
    }
    inst->m.stale = 0;
    return 1;
}

/* The value references of one causality, in table order (found once: the table is constant). */
static size_t vrs_of(Causality causality, const size_t **vrs) {
    static size_t list[2][N_VARIABLES];
    static long count[2] = {-1, -1};
    int which = causality == INPUT;
    if (count[which] < 0) {
        long found = 0;
        for (size_t vr = 0; vr < N_VARIABLES; vr++)
            if (VARIABLES[vr].causality == causality) list[which][found++] = vr;
        count[which] = found;
    }
    *vrs = list[which];
    return (size_t)count[which];
}

/* Exchange the current inputs with those instant k took (Machine.held); twice restores them. */
static void swap_held(Instance *inst) {
    const size_t *inputs;
    for (size_t i = 0, n = vrs_of(INPUT, &inputs); i < n; i++) {
        double current = inst->m.v[inputs[i]];
        inst->m.v[inputs[i]] = inst->m.held[i];
        inst->m.held[i] = current;
    }
}

/* Co-simulation outputs at the time now: from the held inputs between instants. */
static void outputs_now(Instance *inst) {
    if (inst->m.frac > 0.0) {
        swap_held(inst);
        model_outputs(inst);
        swap_held(inst);
    } else {
        model_outputs(inst);
    }
}

/* Outputs, and in ME the states and derivatives as variables. */
static void refresh_outputs(Instance *inst) {
    if (!inst->m.me) {
        outputs_now(inst);
        return;
    }
    model_me_outputs(inst);
#if MODEL_N_STATES > 0
    model_me_get_states(inst, inst->m.v + VR_FIRST_STATE);
    model_me_derivatives(inst, inst->m.v + VR_FIRST_DERIVATIVE);
#endif
#if MODEL_N_INDICATORS > 0 /* FMI 3.0: the event indicators are variables */
    model_me_event_indicators(inst, inst->m.v + VR_FIRST_INDICATOR);
#endif
}

/* --- creation and destruction ------------------------------------------------------------------ */

static Instance *instantiate(fmi3String name, fmi3String token, fmi3Boolean loggingOn,
                             fmi3InstanceEnvironment environment, fmi3LogMessageCallback logger, int me, int event_mode,
                             int early_return, const char *call) {
    Instance probe; /* on the stack, so that refusals below are logged like any other */
    memset(&probe, 0, sizeof probe);
    probe.logger = logger;
    probe.environment = environment;
    snprintf(probe.head.name, sizeof probe.head.name, "%s", name ? name : "?");
    probe.m.state = Instantiated;
    probe.m.h_last = NAN;
    set_start_values(&probe.m);
    if (!name || !*name) return refuse(&probe, "%s: the instance name must not be empty", call), NULL;
    if (!token || strcmp(token, MODEL_GUID) != 0)
        return refuse(&probe, "%s: instantiation token '%s' is not this FMU's (%s %s)", call, token ? token : "(null)",
                      MODEL_NAME, MODEL_GUID),
               NULL;
    Instance *inst = (Instance *)calloc(1, sizeof(Instance));
    ModelState *model = (ModelState *)calloc(1, model_state_size ? model_state_size : 1);
    ModelState *before_step = (ModelState *)calloc(1, model_state_size ? model_state_size : 1);
    if (!inst || !model || !before_step) {
        free(inst);
        free(model);
        free(before_step);
        return refuse(&probe, "%s: out of memory", call), NULL;
    }
    *inst = probe;
    inst->model = model;
    inst->before_step = before_step;
    inst->head.logging_on = loggingOn;
    for (int j = 0; j < N_CATEGORIES; j++) inst->head.categories[j] = 1;
    inst->m.me = me;
    inst->m.event_mode = event_mode;
    inst->m.early_return = early_return;
    rest(&inst->m, 0.0);
    inst->m.stale = 1;
    log_message(inst, LOG_ALL, "instantiated %s (native, FMI 3.0, %s, %s)", MODEL_NAME, MODEL_GUID,
                me           ? "model exchange"
                : event_mode ? "co-simulation with event mode"
                             : "co-simulation");
    return inst;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath, (void)visible;
    return instantiate(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage, 1, 0, 0,
                       "fmi3InstantiateModelExchange");
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath, (void)visible, (void)requiredIntermediateVariables, (void)intermediateUpdate;
    if (nRequiredIntermediateVariables > 0) { /* providesIntermediateUpdate is false */
        Instance probe;
        memset(&probe, 0, sizeof probe);
        probe.logger = logMessage;
        probe.environment = instanceEnvironment;
        snprintf(probe.head.name, sizeof probe.head.name, "%s", instanceName ? instanceName : "?");
        return refuse(&probe, "fmi3InstantiateCoSimulation: %s provides no intermediate variables (%lu asked for)",
                      MODEL_NAME, (unsigned long)nRequiredIntermediateVariables),
               NULL;
    }
    return instantiate(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage, 0, eventModeUsed,
                       eventModeUsed && earlyReturnAllowed, "fmi3InstantiateCoSimulation");
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)instanceEnvironment, (void)logMessage, (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    return NULL; /* the model description declares no ScheduledExecution */
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance *inst = (Instance *)instance;
    if (!inst) return;
    free(inst->model);
    free(inst->before_step);
    free(inst);
}

/* --- inquiry, logging, initialisation, termination, reset ------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    ENTER(instance, ANY_LIVE, "SetDebugLogging");
    NEED_ARRAY(categories, nCategories, "categories");
    return choose_categories(inst, loggingOn, nCategories, categories, "fmi3SetDebugLogging") ? fmi3OK : fmi3Error;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined, (void)tolerance;
    ENTER(instance, MASK_EnterInitializationMode, "EnterInitializationMode");
    if (!isfinite(startTime))
        FAIL("fmi3EnterInitializationMode: start time %s is not finite", nonfinite_text(startTime));
    if (stopTimeDefined && !(stopTime >= startTime))
        FAIL("fmi3EnterInitializationMode: stop time %g is before the start time %g", stopTime, startTime);
    double previous = inst->m.start_time;
    inst->m.start_time = startTime;
    if (!setup(inst)) {
        inst->m.start_time = previous;
        return fmi3Error;
    }
    inst->m.state = InitializationMode;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER(instance, MASK_ExitInitializationMode, "ExitInitializationMode");
    if (inst->m.stale && !setup(inst)) return fmi3Error;
    inst->m.state = inst->m.me || inst->m.event_mode ? EventMode : StepMode;
    log_message(inst, LOG_ALL, "initialised at t = %g s", time_now(inst));
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENTER(instance, MASK_Terminate, "Terminate");
    inst->m.state = Terminated;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ENTER(instance, ANY_LIVE, "Reset");
    set_start_values(&inst->m);
    rest(&inst->m, 0.0);
    inst->m.stale = 1;
    inst->m.state = Instantiated;
    memset(inst->model, 0, model_state_size);
    return fmi3OK;
}

/* --- getting and setting values ---------------------------------------------------------------- */

static fmi3Status get_values(Instance *inst, const fmi3ValueReference vr[], size_t nvr, size_t nValues, VarType type,
                             const char *call, void *out) {
    NEED_ARRAY(vr, nvr, "valueReferences");
    NEED_ARRAY(out, nValues, "values");
    if (nValues != nvr)
        FAIL("%s: %lu values for %lu scalar variables", call, (unsigned long)nValues, (unsigned long)nvr);
    if (nvr > 0 && inst->m.stale && !setup(inst)) return fmi3Error;
    for (size_t i = 0; i < nvr; i++) {
        if (!check_vr(inst, vr[i], type, call)) return fmi3Error;
        if (VARIABLES[vr[i]].causality >= OUTPUT && !inst->m.outputs_valid) {
            refresh_outputs(inst);
            inst->m.outputs_valid = 1;
        }
        double v = vr[i] == VR_time ? time_now(inst) : inst->m.v[vr[i]];
        if (type == REAL) ((fmi3Float64 *)out)[i] = v;
        else if (type == INTEGER) ((fmi3Int32 *)out)[i] = (fmi3Int32)v;
        else ((fmi3Boolean *)out)[i] = v != 0.0;
    }
    return fmi3OK;
}

/* One value of a setter, set as it passes: earlier ones of a refused call stay set. */
static int set_value(Instance *inst, fmi3ValueReference vr, VarType type, double value, const char *call) {
    const Variable *var = settable(inst, vr, type, value, inst->m.state & MASK_SetFixed, call);
    if (!var) return 0;
    if (vr == VR_time) return refuse(inst, "%s: 'time' is the independent variable, it cannot be set", call);
    if (var->causality == LOCAL)
        return refuse(inst, "%s: '%s' is a continuous state or derivative, set the states with fmi3SetContinuousStates",
                      call, var->name);
    if (var->causality == PARAMETER) {
        inst->m.stale = 1;
    } else {
        if (!isfinite(value)) return refuse(inst, "input '%s' = %s is not finite", var->name, nonfinite_text(value));
        if (!same_bits(inst->m.v[vr], value) && (inst->m.me || inst->m.frac == 0.0)) inst->m.outputs_valid = 0;
    }
    inst->m.v[vr] = value;
    return 1;
}

#define GETTER(fname, ctype, type)                                                                           \
    fmi3Status fmi3##fname(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, ctype values[], \
                           size_t nValues) {                                                                 \
        ENTER(instance, MASK_Get, #fname);                                                                   \
        return get_values(inst, vr, nvr, nValues, type, "fmi3" #fname, values);                              \
    }
#define SETTER(fname, ctype, type)                                                                                   \
    fmi3Status fmi3##fname(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const ctype values[],   \
                           size_t nValues) {                                                                         \
        ENTER(instance, MASK_Set, #fname);                                                                           \
        NEED_ARRAY(vr, nvr, "valueReferences");                                                                      \
        NEED_ARRAY(values, nValues, "values");                                                                       \
        if (nValues != nvr)                                                                                          \
            FAIL("fmi3" #fname ": %lu values for %lu scalar variables", (unsigned long)nValues, (unsigned long)nvr); \
        for (size_t i = 0; i < nvr; i++)                                                                             \
            if (!set_value(inst, vr[i], type, (double)values[i], "fmi3" #fname)) return fmi3Error;                   \
        return fmi3OK;                                                                                               \
    }
GETTER(GetFloat64, fmi3Float64, REAL)
GETTER(GetInt32, fmi3Int32, INTEGER)
GETTER(GetBoolean, fmi3Boolean, BOOLEAN)
SETTER(SetFloat64, fmi3Float64, REAL)
SETTER(SetInt32, fmi3Int32, INTEGER)
SETTER(SetBoolean, fmi3Boolean, BOOLEAN)

/* The types this FMU has no variable of: a get or set is refused unless it names none. */
static fmi3Status none_of(Instance *inst, size_t nvr, const fmi3ValueReference vr[], const char *call,
                          const char *type) {
    if (nvr == 0) return fmi3OK;
    FAIL("%s: %s has no %s variables (value reference %u)", call, MODEL_NAME, type, vr ? (unsigned)vr[0] : 0u);
}
#define NO_TYPE(get, set, ctype, type)                                                                           \
    fmi3Status fmi3##get(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, ctype values[],       \
                         size_t nValues) {                                                                       \
        (void)values, (void)nValues;                                                                             \
        ENTER(instance, MASK_Get, #get);                                                                         \
        return none_of(inst, nvr, vr, "fmi3" #get, type);                                                        \
    }                                                                                                            \
    fmi3Status fmi3##set(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const ctype values[], \
                         size_t nValues) {                                                                       \
        (void)values, (void)nValues;                                                                             \
        ENTER(instance, MASK_Set, #set);                                                                         \
        return none_of(inst, nvr, vr, "fmi3" #set, type);                                                        \
    }
NO_TYPE(GetFloat32, SetFloat32, fmi3Float32, "Float32")
NO_TYPE(GetInt8, SetInt8, fmi3Int8, "Int8")
NO_TYPE(GetUInt8, SetUInt8, fmi3UInt8, "UInt8")
NO_TYPE(GetInt16, SetInt16, fmi3Int16, "Int16")
NO_TYPE(GetUInt16, SetUInt16, fmi3UInt16, "UInt16")
NO_TYPE(GetUInt32, SetUInt32, fmi3UInt32, "UInt32")
NO_TYPE(GetInt64, SetInt64, fmi3Int64, "Int64")
NO_TYPE(GetUInt64, SetUInt64, fmi3UInt64, "UInt64")
NO_TYPE(GetString, SetString, fmi3String, "String")

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)valueSizes, (void)values, (void)nValues;
    ENTER(instance, MASK_Get, "GetBinary");
    return none_of(inst, nvr, vr, "fmi3GetBinary", "Binary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueSizes, (void)values, (void)nValues;
    ENTER(instance, MASK_Set, "SetBinary");
    return none_of(inst, nvr, vr, "fmi3SetBinary", "Binary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)values;
    ENTER(instance, MASK_Get, "GetClock");
    return none_of(inst, nvr, vr, "fmi3GetClock", "Clock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    (void)values;
    ENTER(instance, MASK_Set, "SetClock");
    return none_of(inst, nvr, vr, "fmi3SetClock", "Clock");
}

/* --- FMU states: a copy of Machine and the model state, with a header -------------------------- */

#define STATE_MAGIC 0x33424452u /* "RDB3" */
#define STATE_VERSION 1u

typedef struct {
    uint32_t magic, version;
    uint64_t size; /* of the whole serialised state */
    char guid[40]; /* MODEL_GUID: a state only fits the FMU it came from */
} StateHeader;

typedef struct {
    StateHeader header;
    Machine m;
    /* followed by model_state_size bytes */
} Snapshot;

static size_t snapshot_size(void) { return sizeof(Snapshot) + model_state_size; }

static void header_init(StateHeader *h) {
    memset(h, 0, sizeof *h);
    h->magic = STATE_MAGIC;
    h->version = STATE_VERSION;
    h->size = (uint64_t)snapshot_size();
    snprintf(h->guid, sizeof h->guid, "%s", MODEL_GUID);
}

static int valid_snapshot(Instance *inst, const Snapshot *s, const char *call) {
    StateHeader expect;
    header_init(&expect);
    if (!s) return refuse(inst, "fmi3%s: FMU state is NULL", call);
    if (s->header.magic != expect.magic || s->header.version != expect.version)
        return refuse(inst, "fmi3%s: not an rdob-cosim FMI 3.0 FMU state (version %u)", call, (unsigned)STATE_VERSION);
    if (s->header.size != expect.size || memcmp(s->header.guid, expect.guid, sizeof expect.guid))
        return refuse(inst, "fmi3%s: the FMU state is of another FMU (token %.38s, size %lu)", call, s->header.guid,
                      (unsigned long)s->header.size);
    return 1;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ENTER(instance, ANY_LIVE, "GetFMUState");
    NEED_ARRAY(FMUState, 1, "FMUState");
    Snapshot *s = (Snapshot *)*FMUState;
    if (!s && !(s = (Snapshot *)calloc(1, snapshot_size()))) FAIL("fmi3GetFMUState: out of memory");
    header_init(&s->header);
    s->m = inst->m;
    memcpy(s + 1, inst->model, model_state_size);
    *FMUState = s;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    ENTER(instance, ANY_LIVE, "SetFMUState");
    const Snapshot *s = (const Snapshot *)FMUState;
    if (!valid_snapshot(inst, s, "SetFMUState")) return fmi3Error;
    if (s->m.me != inst->m.me || s->m.event_mode != inst->m.event_mode || s->m.early_return != inst->m.early_return)
        FAIL("fmi3SetFMUState: the FMU state is of an instance of another interface or event mode");
    inst->m = s->m;
    memcpy(inst->model, s + 1, model_state_size);
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ENTER(instance, ANY_LIVE, "FreeFMUState");
    if (FMUState) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    ENTER(instance, ANY_LIVE, "SerializedFMUStateSize");
    NEED_ARRAY(size, 1, "size");
    if (!valid_snapshot(inst, (const Snapshot *)FMUState, "SerializedFMUStateSize")) return fmi3Error;
    *size = snapshot_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    ENTER(instance, ANY_LIVE, "SerializeFMUState");
    NEED_ARRAY(serializedState, size, "serializedState");
    if (!valid_snapshot(inst, (const Snapshot *)FMUState, "SerializeFMUState")) return fmi3Error;
    if (size < snapshot_size())
        FAIL("fmi3SerializeFMUState: buffer of %lu bytes, the state needs %lu", (unsigned long)size,
             (unsigned long)snapshot_size());
    memcpy(serializedState, FMUState, snapshot_size());
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    ENTER(instance, ANY_LIVE, "DeserializeFMUState");
    NEED_ARRAY(serializedState, 1, "serializedState");
    NEED_ARRAY(FMUState, 1, "FMUState");
    if (size != snapshot_size())
        FAIL("fmi3DeserializeFMUState: %lu bytes, a %s state has %lu", (unsigned long)size, MODEL_NAME,
             (unsigned long)snapshot_size());
    Snapshot copy; /* header and machine only: check them before allocating */
    memcpy(&copy, serializedState, sizeof copy);
    if (!valid_snapshot(inst, &copy, "DeserializeFMUState")) return fmi3Error;
    if (!(copy.m.state & ANY_LIVE)) FAIL("fmi3DeserializeFMUState: invalid machine state %d", copy.m.state);
    if (!(copy.m.frac >= 0.0 && copy.m.frac < 1.0 && (MODEL_ANY_STEP || copy.m.frac == 0.0)))
        FAIL("fmi3DeserializeFMUState: invalid time within the sample (%g samples)", copy.m.frac);
    Snapshot *s = (Snapshot *)calloc(1, snapshot_size());
    if (!s) FAIL("fmi3DeserializeFMUState: out of memory");
    memcpy(s, serializedState, snapshot_size());
    *FMUState = s;
    return fmi3OK;
}

/* --- co-simulation: steps and their events ------------------------------------------------------ */

/* A position on the sample grid: instant k plus frac samples, 0 <= frac < 1 (discrete blocks). */
typedef struct {
    long long k;
    double frac;
} Position;

#if MODEL_DISCRETE
#define SAMPLE_TOL 1e-9 /* [samples] validation.SAMPLE_TOL, reset_element.TOL */

/* The sample instants a step of h [s] reaches from frac samples after an instant, and the
 * samples after the last of them at its end (fmi2_glue.c, validation.sample_instants). */
static void sample_instants(double frac, double h, double Ts, double *n, double *frac_end) {
    double x = frac + h / Ts;
    *n = floor(x + SAMPLE_TOL);
    double rest = x - *n; /* exact (Sterbenz) */
    *frac_end = rest > SAMPLE_TOL ? rest : 0.0;
}

/* a before b on the grid */
static int before(Position a, Position b) { return a.k < b.k || (a.k == b.k && a.frac < b.frac); }

/* The fixed reset instant j of CgLp (reset_period > 0) on the grid, as cglp.c instants() places
 * it: within SAMPLE_TOL of an instant it is that instant. */
#ifdef VR_reset_period
static Position fixed_instant(const Machine *m, double j) {
    double s = (m->v[VR_reset_phase] + j * m->v[VR_reset_period]) / m->v[VR_Ts], r = floor(s + 0.5);
    if (fabs(s - r) <= SAMPLE_TOL) s = r;
    Position p = {(long long)floor(s), s - floor(s)};
    return p;
}
#endif

/* The first event strictly after the position now, up to `end`: the next instant of a block with a
 * discrete state, a fixed reset instant; 0 when there is none up to end. */
static int first_event(const Machine *m, Position now, Position end, Position *event) {
    Position next = {now.k + 1, 0.0}, none = {end.k + 1, 0.0};
    *event = model_mutable_offset < model_state_size ? next : none;
#ifdef VR_reset_period
    if (m->v[VR_reset_period] > 0.0) {
        double j = m->next_instant;
        Position p = fixed_instant(m, j);
        while (!before(now, p)) p = fixed_instant(m, ++j); /* instants reached before now (a state set back) */
        if (before(p, *event)) *event = p;
    }
#else
    (void)m;
#endif
    return !before(end, *event);
}

/* After a step to `now`: the fixed instants it passed are behind. */
static void pass_instants(Machine *m, Position now) {
#ifdef VR_reset_period
    if (m->v[VR_reset_period] > 0.0)
        while (!before(now, fixed_instant(m, m->next_instant))) m->next_instant += 1.0;
#else
    (void)m, (void)now;
#endif
}
#endif

/* Advance by n instants to frac_end samples after the last (discrete) or by h (continuous), the
 * inputs held (fmi2_glue.c fmi2DoStep); a step whose outputs are not finite is rolled back. */
static int advance(Instance *inst, long long n, double frac_end, double h) {
    Machine *m = &inst->m;
    long long k = m->k, k_base = m->k_base;
    double t_base = m->t_base, h_last = m->h_last, frac = m->frac, held[N_INPUTS > 0 ? N_INPUTS : 1];
    memcpy(held, m->held, sizeof held);
    size_t from = model_mutable_offset, changing = model_state_size - from;
    memcpy((char *)inst->before_step + from, (const char *)inst->model + from, changing);
#if MODEL_DISCRETE
    if (m->frac > 0.0 && n > 0) { /* instant k took its inputs in an earlier step */
        swap_held(inst);
        int ok = model_step(inst, 1, h);
        swap_held(inst);
        if (!ok) return 0;
        m->k += 1;
        if (n > 1 && !model_step(inst, n - 1, h)) return 0;
        m->k += n - 1;
    } else if (n > 0) {
        if (!model_step(inst, n, h)) return 0;
        m->k += n;
    }
    if (frac_end > 0.0 && (n > 0 || m->frac == 0.0)) { /* instant k + n takes these inputs */
        const size_t *inputs;
        for (size_t i = 0, count = vrs_of(INPUT, &inputs); i < count; i++) m->held[i] = m->v[inputs[i]];
    }
    m->frac = frac_end;
#else
    (void)frac_end;
    double t_now = time_now(inst);
    if (!model_step(inst, n, h)) return 0;
    if (h != m->h_last) { /* a new step size: time continues from here */
        m->t_base = t_now;
        m->k_base = m->k;
        m->h_last = h;
    }
    m->k += 1;
#endif
    outputs_now(inst);
    const size_t *outputs;
    for (size_t o = 0, count = vrs_of(OUTPUT, &outputs); o < count; o++) {
        size_t vr = outputs[o];
        if (isfinite(m->v[vr])) continue;
        char inputs[256] = "";
        size_t used = 0;
        for (size_t i = 0; i < N_VARIABLES && used < sizeof inputs; i++)
            if (VARIABLES[i].causality == INPUT)
                used += (size_t)snprintf(inputs + used, sizeof inputs - used, "%s%s = %g", used ? ", " : "",
                                         VARIABLES[i].name, m->v[i]);
        double value = m->v[vr];
        m->k = k, m->k_base = k_base, m->t_base = t_base, m->h_last = h_last, m->frac = frac;
        memcpy(m->held, held, sizeof held);
        memcpy((char *)inst->model + from, (const char *)inst->before_step + from, changing);
        m->outputs_valid = 0;
        return refuse(inst,
                      "the step with %s makes output '%s' not finite (%g); the state is kept as it was before the step",
                      inputs, VARIABLES[vr].name, value);
    }
    m->outputs_valid = 1;
    return 1;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(instance, MASK_DoStep, "DoStep");
    NEED_ARRAY(eventHandlingNeeded, 1, "eventHandlingNeeded");
    NEED_ARRAY(terminateSimulation, 1, "terminateSimulation");
    NEED_ARRAY(earlyReturn, 1, "earlyReturn");
    NEED_ARRAY(lastSuccessfulTime, 1, "lastSuccessfulTime");
    Machine *m = &inst->m;
    double h = communicationStepSize;
    if (!check_step(inst, currentCommunicationPoint, h)) return fmi3Error;
    long long n = 1;
    double frac_end = 0.0;
    int event = 0, early = 0;
#if MODEL_DISCRETE
    double Ts = m->v[VR_Ts];
    if (h == m->step_size && m->frac == 0.0) { /* the 10 kHz path */
        n = m->step_n;
        frac_end = m->step_frac;
    } else {
        double r;
        sample_instants(m->frac, h, Ts, &r, &frac_end);
        /* a step that ends where it began within SAMPLE_TOL (OMSimulator's last step of ~5e-18 s) is none */
        int none = r == 0.0 && frac_end == 0.0 && m->frac == 0.0;
        if (!MODEL_ANY_STEP && !none && (frac_end != 0.0 || !(r >= 1.0)))
            FAIL("step size %g s is not a positive integer multiple of Ts = %g s", h, Ts);
        if (!(r <= 9.0e15)) FAIL("step size %g s is more than 9e15 samples of Ts = %g s", h, Ts);
        n = (long long)r;
        if (m->frac == 0.0) {
            m->step_size = h;
            m->step_n = n;
            m->step_frac = frac_end;
        }
    }
    if (m->event_mode) {
        Position now = {m->k, m->frac}, end = {m->k + n, frac_end}, at;
        event = first_event(m, now, end, &at);
        if (event && m->early_return && before(at, end)) { /* stop at the event */
            early = 1;
            n = at.k - m->k;
            frac_end = at.frac;
            h = ((double)n + frac_end - m->frac) * Ts;
        }
    }
#else
    (void)m;
#endif
    if (!advance(inst, n, frac_end, h)) return fmi3Error;
#if MODEL_DISCRETE
    Position reached = {m->k, m->frac};
    pass_instants(m, reached);
#endif
    *eventHandlingNeeded = event != 0;
    *terminateSimulation = false;
    *earlyReturn = early != 0;
    *lastSuccessfulTime = early ? time_now(inst) : currentCommunicationPoint + communicationStepSize;
    if (early) log_message(inst, LOG_EVENTS, "early return at t = %.9f s for an event", *lastSuccessfulTime);
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    ENTER(instance, MASK_EnterStepMode, "EnterStepMode");
    ONLY(0, "EnterStepMode");
    inst->m.state = StepMode;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ENTER(instance, MASK_EnterEventMode, "EnterEventMode");
    if (!inst->m.me && !inst->m.event_mode)
        FAIL("fmi3EnterEventMode: this co-simulation instance was instantiated with eventModeUsed = false");
    inst->m.state = EventMode;
    return fmi3OK;
}

/* The next event of a co-simulation instance in event mode [s], INFINITY for none. */
static double next_cs_event(const Instance *inst) {
#if MODEL_DISCRETE
    const Machine *m = &inst->m;
    Position now = {m->k, m->frac}, far = {LLONG_MAX / 2, 0.0}, at;
    if (!first_event(m, now, far, &at)) return INFINITY;
    return m->start_time + ((double)at.k + at.frac) * m->v[VR_Ts];
#else
    (void)inst;
    return INFINITY;
#endif
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    ENTER(instance, MASK_UpdateDiscreteStates, "UpdateDiscreteStates");
    if (inst->m.stale && !setup(inst)) return fmi3Error; /* parameters set in initialisation mode */
    int changed = 0;
    double next = INFINITY;
    if (inst->m.me) {
        model_event_update(inst, &changed);
        next = model_me_next_time_event(inst);
    } else {
        next = next_cs_event(inst);
    }
    inst->m.outputs_valid = 0;
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = false;
    if (terminateSimulation) *terminateSimulation = false;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = false;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = changed != 0;
    if (nextEventTimeDefined) *nextEventTimeDefined = isfinite(next);
    if (nextEventTime) *nextEventTime = isfinite(next) ? next : 0.0;
    return fmi3OK;
}

/* --- model exchange ---------------------------------------------------------------------------- */

/* An array of n values where the model has `expected`: NULL or a wrong length is refused. */
static int check_length(Instance *inst, const void *p, size_t n, size_t expected, const char *call, const char *what) {
    if (n != expected)
        return refuse(inst, "fmi3%s: %lu %s asked for, %s has %lu", call, (unsigned long)n, what, MODEL_NAME,
                      (unsigned long)expected);
    if (n > 0 && !p) return refuse(inst, "fmi3%s: the array of %s is NULL", call, what);
    if (inst->m.stale && !setup(inst)) return 0;
    return 1;
}

/* The frame of a model-exchange function on an array p of n values where the model has `expected`. */
#define ME_ARRAY(mask, fname, p, n, expected, what) \
    ENTER(instance, mask, fname);                   \
    ONLY(1, fname);                                 \
    if (!check_length(inst, p, n, expected, fname, what)) return fmi3Error

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    ENTER(instance, MASK_EnterContinuousTimeMode, "EnterContinuousTimeMode");
    ONLY(1, "EnterContinuousTimeMode");
    inst->m.state = ContinuousTimeMode;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(instance, MASK_CompletedIntegratorStep, "CompletedIntegratorStep");
    NEED_ARRAY(enterEventMode, 1, "enterEventMode");
    NEED_ARRAY(terminateSimulation, 1, "terminateSimulation");
    *enterEventMode = model_me_step_event(inst) != 0;
    *terminateSimulation = false;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    ENTER(instance, MASK_SetTime, "SetTime");
    ONLY(1, "SetTime");
    if (!isfinite(time)) FAIL("fmi3SetTime: time %s is not finite", nonfinite_text(time));
    if (!same_bits(time, inst->m.t_me)) inst->m.outputs_valid = 0;
    inst->m.t_me = time;
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    ME_ARRAY(MASK_SetContinuousStates, "SetContinuousStates", x, nx, MODEL_N_STATES, "states");
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(x[i]))
            FAIL("fmi3SetContinuousStates: state %lu = %s is not finite", (unsigned long)i + 1, nonfinite_text(x[i]));
    if (nx > 0) model_me_set_states(inst, x);
    inst->m.outputs_valid = 0;
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nx) {
    ME_ARRAY(MASK_GetStates, "GetContinuousStateDerivatives", derivatives, nx, MODEL_N_STATES, "derivatives");
    if (nx == 0) return fmi3OK;
    model_me_derivatives(inst, derivatives);
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(derivatives[i]))
            FAIL("fmi3GetContinuousStateDerivatives: derivative %lu is %s (states or inputs too large)",
                 (unsigned long)i + 1, nonfinite_text(derivatives[i]));
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t ni) {
    ME_ARRAY(MASK_GetStates, "GetEventIndicators", eventIndicators, ni, MODEL_N_INDICATORS, "event indicators");
    if (ni > 0) model_me_event_indicators(inst, eventIndicators);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    ME_ARRAY(MASK_GetStates, "GetContinuousStates", x, nx, MODEL_N_STATES, "states");
    if (nx > 0) model_me_get_states(inst, x);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nx) {
    ENTER(instance, MASK_GetNominals, "GetNominalsOfContinuousStates");
    ONLY(1, "GetNominalsOfContinuousStates");
    if (nx != MODEL_N_STATES || (nx > 0 && !nominals))
        FAIL("fmi3GetNominalsOfContinuousStates: %lu nominals asked for, %s has %d states", (unsigned long)nx,
             MODEL_NAME, MODEL_N_STATES);
    for (size_t i = 0; i < nx; i++) nominals[i] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    ENTER(instance, ANY_LIVE, "GetNumberOfEventIndicators");
    NEED_ARRAY(nEventIndicators, 1, "nEventIndicators");
    *nEventIndicators = MODEL_N_INDICATORS;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    ENTER(instance, ANY_LIVE, "GetNumberOfContinuousStates");
    NEED_ARRAY(nContinuousStates, 1, "nContinuousStates");
    *nContinuousStates = MODEL_N_STATES;
    return fmi3OK;
}

/* --- not provided (the model description says so) ---------------------------------------------- */

#define NOT_PROVIDED(fname, why)      \
    ENTER(instance, ANY_LIVE, fname); \
    FAIL("fmi3" fname " is not provided by %s (%s)", MODEL_NAME, why)

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    NOT_PROVIDED("EvaluateDiscreteStates", "no clocks: the discrete states change in fmi3UpdateDiscreteStates");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    NOT_PROVIDED("EnterConfigurationMode", "no structural parameters");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    NOT_PROVIDED("ExitConfigurationMode", "no structural parameters");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference, (void)nDependencies;
    NOT_PROVIDED("GetNumberOfVariableDependencies", "the dependencies are in the model description");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    NOT_PROVIDED("GetVariableDependencies", "the dependencies are in the model description");
}

#define DERIVATIVE_FUNCTION(fname, flag)                                                                              \
    fmi3Status fmi3##fname(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,              \
                           const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, \
                           fmi3Float64 sensitivity[], size_t nSensitivity) {                                          \
        (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;     \
        (void)nSensitivity;                                                                                           \
        NOT_PROVIDED(#fname, flag " is false");                                                                       \
    }
DERIVATIVE_FUNCTION(GetDirectionalDerivative, "providesDirectionalDerivatives")
DERIVATIVE_FUNCTION(GetAdjointDerivative, "providesAdjointDerivatives")

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr, (void)nvr, (void)orders, (void)values, (void)nValues;
    NOT_PROVIDED("GetOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    NOT_PROVIDED("ActivateModelPartition", "no scheduled execution");
}

/* Clocks: none (the model description declares no Clock variable). */
#define CLOCK_FUNCTION(fname, a, b, c, ...)                                                                 \
    fmi3Status fmi3##fname(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, __VA_ARGS__) { \
        (void)a, (void)b, (void)c;                                                                          \
        ENTER(instance, ANY_LIVE, #fname);                                                                  \
        return none_of(inst, nvr, vr, "fmi3" #fname, "Clock");                                              \
    }
CLOCK_FUNCTION(GetIntervalDecimal, x, q, q, fmi3Float64 x[], fmi3IntervalQualifier q[])
CLOCK_FUNCTION(GetIntervalFraction, x, r, q, fmi3UInt64 x[], fmi3UInt64 r[], fmi3IntervalQualifier q[])
CLOCK_FUNCTION(GetShiftDecimal, x, x, x, fmi3Float64 x[])
CLOCK_FUNCTION(GetShiftFraction, x, r, r, fmi3UInt64 x[], fmi3UInt64 r[])
CLOCK_FUNCTION(SetIntervalDecimal, x, x, x, const fmi3Float64 x[])
CLOCK_FUNCTION(SetIntervalFraction, x, r, r, const fmi3UInt64 x[], const fmi3UInt64 r[])
CLOCK_FUNCTION(SetShiftDecimal, x, x, x, const fmi3Float64 x[])
CLOCK_FUNCTION(SetShiftFraction, x, r, r, const fmi3UInt64 x[], const fmi3UInt64 r[])
