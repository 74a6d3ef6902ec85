/* FMI 3.0 front of the native rdob-cosim FMUs: co-simulation (with and without event mode)
 * and model exchange in one binary, on the front library (fmi_front.h), the instance machine
 * both native fronts drive (machine.h) and the same model files as the FMI 2.0 front
 * (models/model.h).
 *
 * The discipline of fmi2_glue.c: each function first checks that it is allowed in the
 * instance's state (the MASK_* sets below, from the state machines of FMI 3.0 sections 3.2
 * and 4.2), then its arguments, then acts. A refused call returns fmi3Error, leaves the
 * instance as it was and logs one line naming the variable, the value and the time, also
 * when logging is off.
 *
 * Co-simulation runs the FMI 2.0 kind's steps: the sample instants k Ts in (t, t + h] with
 * the inputs held (machine.c step_instants, advance_step), the same bits. With eventModeUsed the
 * events are the importer's to handle (FMI 3.0 section 4.2, fmi3DoStep's eventHandlingNeeded,
 * earlyReturn and lastSuccessfulTime; docs/interop.md):
 * - the events are the sample instants k Ts of a block with a discrete state and the model's own
 *   (model.h model_next_event: CgLp's fixed reset instants, off the sample grid too); the front
 *   knows no model's variables;
 * - fmi3DoStep stops at an event, at the step's end or, with earlyReturnAllowed, at the first one
 *   inside the step (earlyReturn, lastSuccessfulTime its time), and shows its left limit: the
 *   outputs held since the instant before, the sample not taken; events inside a step without
 *   early return are handled in the step, as without event mode;
 * - fmi3UpdateDiscreteStates takes the sample with the inputs the importer set in event mode
 *   (the state from the inputs held over the interval before it, the outputs from those set), or
 *   passes the model's event (reset_count then counts a fixed reset instant);
 * - event positions are sample counts (the integer k and the fraction in [0, 1) of the sample
 *   arithmetic), compared as such: an event is never mistaken for a communication point that is
 *   close in seconds.
 * Without event mode the FMU handles its events itself and gives the FMI 2.0 outputs.
 *
 * Model exchange is machine.c's, as in FMI 2.0: the model's discrete state changes in
 * fmi3UpdateDiscreteStates alone (model_event_update).
 *
 * Real-time: everything is allocated at instantiation; stepping, the getters and setters,
 * the derivatives, indicators and event update allocate nothing. Only fmi3GetFMUState and
 * fmi3DeserializeFMUState allocate (a state copy).
 */
#include "portable.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "machine.h"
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

/* The co-simulation events' part of an FMU state, beside machine.h's Machine. */
typedef struct {
    int event_mode, early_return; /* eventModeUsed, earlyReturnAllowed */
    int pending;                  /* fmi3DoStep stopped at the left limit of an event */
    double pending_frac;          /* its position after its instant [samples] (0: a sample instant) */
} Events;

struct Instance {
    Core core; /* first: machine.h */
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment environment;
    Events ev;
};

/* The words of the shared messages and the FMU state's header ("RDB3", layout 3: Events, with the
 * pending event, after Machine), in machine.h's order. */
const Version VERSION = {
    "fmi3",     Instantiated,        ANY_LIVE,      MASK_SetFixed, 0x33424452u, 3u, "FMI 3.0 FMU state", "token",
    "FMUState", sizeof(fmi3Boolean), sizeof(Events)};

void rest_extra(Instance *inst) {
    inst->ev.pending = 0;
    inst->ev.pending_frac = 0.0;
}

int state_fits(Instance *inst, const Machine *m, const void *extra) {
    const Events *ev = (const Events *)extra;
    if (m->me != inst->core.m.me || ev->event_mode != inst->ev.event_mode || ev->early_return != inst->ev.early_return)
        return refuse(inst, "fmi3SetFMUState: the FMU state is of an instance of another interface or event mode");
    return 1;
}

/* The FMI 3.0 logger takes the text as it is (no format). */
void emit(Instance *inst, int status, const char *category, const char *text) {
    if (inst->logger) inst->logger(inst->environment, (fmi3Status)status, category, text);
}

#define ENTER(instance, mask, fname)                                                                \
    Instance *inst = (Instance *)(instance);                                                        \
    if (!inst) return fmi3Error; /* no logger to write to */                                        \
    if (!(inst->core.m.state & (mask))) {                                                           \
        refuse(inst, "fmi3" fname " is not allowed in state '%s'", state_name(inst->core.m.state)); \
        return fmi3Error;                                                                           \
    }
#define NEED_ARRAY(p, n, what) \
    if (!check_array(inst, p, n, what)) return fmi3Error
#define FAIL(...) return refuse(inst, __VA_ARGS__), fmi3Error
#define STATUS(ok) ((ok) ? fmi3OK : fmi3Error)
#define FMI(name) fmi3##name

/* A function of one interface only, `me` 1 for model exchange. */
#define ONLY(me_wanted, fname)                                                                                      \
    if (inst->core.m.me != (me_wanted))                                                                             \
    FAIL("fmi3" fname " is a %s function, this instance runs %s", (me_wanted) ? "model-exchange" : "co-simulation", \
         inst->core.m.me ? "model exchange" : "co-simulation")

/* --- creation and destruction ------------------------------------------------------------------ */

static Instance *instantiate(fmi3String name, fmi3String token, fmi3Boolean loggingOn,
                             fmi3InstanceEnvironment environment, fmi3LogMessageCallback logger, int me, int event_mode,
                             int early_return, const char *call) {
    Instance probe; /* on the stack, so that refusals below are logged like any other */
    memset(&probe, 0, sizeof probe);
    probe.logger = logger;
    probe.environment = environment;
    probe_init(&probe, name);
    if (!name || !*name) return refuse(&probe, "%s: the instance name must not be empty", call), NULL;
    if (!token || strcmp(token, MODEL_GUID) != 0)
        return refuse(&probe, "%s: instantiation token '%s' is not this FMU's (%s %s)", call, token ? token : "(null)",
                      MODEL_NAME, MODEL_GUID),
               NULL;
    Instance *inst = instance_new(&probe, sizeof probe, loggingOn, call);
    if (!inst) return NULL;
    inst->core.extra = &inst->ev;
    inst->core.m.me = me;
    inst->ev.event_mode = event_mode;
    inst->ev.early_return = early_return;
    machine_rest(inst, 0.0);
    inst->core.m.stale = 1;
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
    /* providesIntermediateUpdate is false: the callback is never called, so the variables an
     * importer would read in it (requiredIntermediateVariables) are not an error (FMI 3.0 4.2.1) */
    (void)resourcePath, (void)visible, (void)requiredIntermediateVariables, (void)intermediateUpdate;
    (void)nRequiredIntermediateVariables;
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

void fmi3FreeInstance(fmi3Instance instance) { instance_free((Instance *)instance); }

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
    double previous = inst->core.m.start_time;
    inst->core.m.start_time = startTime;
    if (!machine_setup(inst)) {
        inst->core.m.start_time = previous;
        return fmi3Error;
    }
    inst->core.m.state = InitializationMode;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER(instance, MASK_ExitInitializationMode, "ExitInitializationMode");
    return STATUS(exit_initialization(inst, inst->core.m.me || inst->ev.event_mode ? EventMode : StepMode));
}

#define MASK_Reset ANY_LIVE
END_FUNCTIONS(fmi3Status, fmi3Instance)

/* --- getting and setting values (machine.h) ---------------------------------------------------- */

/* The arrays of a get or set: one value a variable (no arrays among the variables). */
static int check_values(Instance *inst, const fmi3ValueReference vr[], size_t nvr, const void *values, size_t nValues,
                        const char *call) {
    if (!check_array(inst, vr, nvr, "valueReferences") || !check_array(inst, values, nValues, "values")) return 0;
    if (nValues != nvr)
        return refuse(inst, "%s: %lu values for %lu scalar variables", call, (unsigned long)nValues,
                      (unsigned long)nvr);
    return 1;
}

#define GETTER(fname, ctype, type)                                                                           \
    fmi3Status fmi3##fname(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, ctype values[], \
                           size_t nValues) {                                                                 \
        ENTER(instance, MASK_Get, #fname);                                                                   \
        return STATUS(check_values(inst, vr, nvr, values, nValues, "fmi3" #fname) &&                         \
                      read_values(inst, vr, nvr, type, "fmi3" #fname, values));                              \
    }
#define SETTER(fname, ctype, type)                                                                                 \
    fmi3Status fmi3##fname(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const ctype values[], \
                           size_t nValues) {                                                                       \
        ENTER(instance, MASK_Set, #fname);                                                                         \
        if (!check_values(inst, vr, nvr, values, nValues, "fmi3" #fname)) return fmi3Error;                        \
        for (size_t i = 0; i < nvr; i++)                                                                           \
            if (!set_value(inst, vr[i], type, (double)values[i], "fmi3" #fname)) return fmi3Error;                 \
        return fmi3OK;                                                                                             \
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

/* --- FMU states: machine.h, with Events ---------------------------------------------------------- */

#define MASK_FMUstate ANY_LIVE
FMU_STATE_FUNCTIONS(fmi3Status, fmi3Instance, fmi3FMUState, fmi3Byte, GetFMUState, SetFMUState, FreeFMUState,
                    SerializedFMUStateSize, SerializeFMUState, DeserializeFMUState)

/* --- co-simulation: steps and their events ------------------------------------------------------ */

/* A position on the sample grid: instant k plus frac samples, 0 <= frac < 1 (discrete blocks). */
typedef struct {
    long long k;
    double frac;
} Position;

/* How far before an event its left limit stands [samples]: closer than any two instants can be
 * (SAMPLE_TOL), so that a model counting what lies up to the position (CgLp's fixed instants)
 * does not count the event itself. */
#define LEFT (2.0 * SAMPLE_TOL)

#if MODEL_DISCRETE
/* a before b on the grid */
static int before(Position a, Position b) { return a.k < b.k || (a.k == b.k && a.frac < b.frac); }

/* The first event strictly after `now`: the next sample instant of a block with a discrete state,
 * or the model's own next event (model.h model_next_event), whichever comes first; 0 for none. */
static int next_event(Instance *inst, Position now, Position *event) {
    int stateful = model_mutable_offset < model_state_size, found = stateful;
    Position own;
    if (stateful) event->k = now.k + 1, event->frac = 0.0;
    if (model_next_event(inst, now.k, now.frac, &own.k, &own.frac) && (!found || before(own, *event)))
        *event = own, found = 1;
    return found;
}

/* Stand at the left limit of the event `at` (after the position now, at or before the step's end):
 * every sample before it taken, its own sample or jump left to fmi3UpdateDiscreteStates. */
static int advance_to_event(Instance *inst, Position at, double h) {
    Machine *m = &inst->core.m;
    long long n = at.k - m->k;
    double frac = at.frac > 0.0 ? at.frac - LEFT : 1.0 - LEFT;
    if (at.frac == 0.0) n -= 1; /* a sample instant: the samples before it */
    if (!advance_step(inst, n, frac, h)) return 0;
    inst->ev.pending = 1;
    inst->ev.pending_frac = at.frac;
    return 1;
}
#endif

/* The event the last fmi3DoStep stopped at: a sample instant is taken (its state from the inputs
 * held over the interval before it, its outputs from the inputs set since), the model's own event
 * passed. */
static int complete_event(Instance *inst) {
    Machine *m = &inst->core.m;
    if (!inst->ev.pending) return 1;
#if MODEL_DISCRETE
    if (inst->ev.pending_frac == 0.0) {
        if (!advance_step(inst, 1, 0.0, m->v[VR_Ts])) return 0;
    } else {
        m->frac = inst->ev.pending_frac;
    }
#endif
    inst->ev.pending = 0;
    m->outputs_valid = 0;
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
    Machine *m = &inst->core.m;
    double h = communicationStepSize, reached = currentCommunicationPoint + communicationStepSize;
    if (!check_step(inst, currentCommunicationPoint, h)) return fmi3Error;
    if (!complete_event(inst)) return fmi3Error; /* an event the importer left unhandled */
    long long n = 1;
    double frac_end = 0.0;
    int event = 0, early = 0;
    if (!step_instants(inst, h, 1, &n, &frac_end)) return fmi3Error;
#if MODEL_DISCRETE
    Position now = {m->k, m->frac}, end = {m->k + n, frac_end}, at;
    if (inst->ev.event_mode && next_event(inst, now, &at) && !before(end, at)) {
        /* an event at the step's end, or inside it with early return, is the importer's to handle;
         * those inside a step without early return are handled here, as without event mode */
        if (!inst->ev.early_return) { /* the event at the end, if any: the first after its left limit */
            Position left = {end.frac > 0.0 ? end.k : end.k - 1, end.frac > 0.0 ? end.frac - LEFT : 1.0 - LEFT};
            if (before(left, now) || !next_event(inst, left, &at)) at = now;
        }
        if (inst->ev.early_return || (at.k == end.k && at.frac == end.frac)) {
            event = 1;
            early = before(at, end);
            if (early) reached = m->start_time + ((double)at.k + at.frac) * m->v[VR_Ts];
            if (!advance_to_event(inst, at, h)) return fmi3Error;
        }
    }
    if (!event && !advance_step(inst, n, frac_end, h)) return fmi3Error;
#else
    (void)m;
    if (!advance_step(inst, n, frac_end, h)) return fmi3Error;
#endif
    *eventHandlingNeeded = event != 0;
    *terminateSimulation = false;
    *earlyReturn = early != 0;
    *lastSuccessfulTime = reached;
    if (early) log_message(inst, LOG_EVENTS, "early return at t = %.9f s for an event", *lastSuccessfulTime);
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    ENTER(instance, MASK_EnterStepMode, "EnterStepMode");
    ONLY(0, "EnterStepMode");
    inst->core.m.state = StepMode;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ENTER(instance, MASK_EnterEventMode, "EnterEventMode");
    if (!inst->core.m.me && !inst->ev.event_mode)
        FAIL("fmi3EnterEventMode: this co-simulation instance was instantiated with eventModeUsed = false");
    inst->core.m.state = EventMode;
    return fmi3OK;
}

/* The next event of a co-simulation instance in event mode [s], INFINITY for none. */
static double next_cs_event(Instance *inst) {
#if MODEL_DISCRETE
    const Machine *m = &inst->core.m;
    Position now = {m->k, m->frac}, at;
    if (!next_event(inst, now, &at)) return INFINITY;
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
    if (inst->core.m.stale && !machine_setup(inst)) return fmi3Error; /* parameters set in initialisation mode */
    int changed = 0;
    double next = INFINITY;
    if (inst->core.m.me) {
        model_event_update(inst, &changed);
        next = model_me_next_time_event(inst);
    } else {
        if (!complete_event(inst)) return fmi3Error;
        next = next_cs_event(inst);
    }
    inst->core.m.outputs_valid = 0;
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = false;
    if (terminateSimulation) *terminateSimulation = false;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = false;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = changed != 0;
    if (nextEventTimeDefined) *nextEventTimeDefined = isfinite(next);
    if (nextEventTime) *nextEventTime = isfinite(next) ? next : 0.0;
    return fmi3OK;
}

/* --- model exchange (machine.h) --------------------------------------------------------------- */

/* The frame of a model-exchange function: the state, then the interface. */
#define ME_ENTER(instance, mask, fname) \
    ENTER(instance, mask, fname);       \
    ONLY(1, fname)

/* Continuous-time mode, the time, the states, derivatives, event indicators and nominals: machine.h. */
#define MASK_GetDerivatives MASK_GetStates
#define MASK_GetEventIndicators MASK_GetStates
#define MASK_GetContinuousStates MASK_GetStates
ME_FUNCTIONS(fmi3Status, fmi3Instance, fmi3Float64, fmi3Boolean, GetContinuousStateDerivatives)

/* The derivatives' and outputs' sensitivities to the states and inputs: machine.h (one value a
 * variable: no arrays among the variables). */
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    ME_ENTER(instance, MASK_GetStates, "GetDirectionalDerivative");
    if (nSeed != nKnowns || nSensitivity != nUnknowns)
        FAIL("fmi3GetDirectionalDerivative: %lu seeds for %lu knowns, %lu sensitivities for %lu unknowns",
             (unsigned long)nSeed, (unsigned long)nKnowns, (unsigned long)nSensitivity, (unsigned long)nUnknowns);
    return STATUS(
        me_directional(inst, unknowns, nUnknowns, knowns, nKnowns, seed, sensitivity, "GetDirectionalDerivative"));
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
