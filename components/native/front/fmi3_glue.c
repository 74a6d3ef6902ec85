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
 * - at a fixed reset instant reset_count already counts it (cglp.c fixed_within, as between
 *   the instants of any FMI 2.0 step); the jump stays inside the exact solution over the
 *   sample interval that holds it (cglp.c advance), so the discrete y shows it at the sample
 *   instant that ends that interval, as in the FMI 2.0 kind. fmi3UpdateDiscreteStates changes
 *   no state of a co-simulation instance: it makes the outputs those of the inputs set in
 *   event mode.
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

#include <limits.h>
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
    double next_instant;          /* event mode: index j of the next fixed reset instant */
} Events;

struct Instance {
    Core core; /* first: machine.h */
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment environment;
    Events ev;
};

/* The words of the shared messages and the FMU state's header ("RDB3", layout 2: Events after
 * Machine), in machine.h's order. */
const Version VERSION = {
    "fmi3",     Instantiated,        ANY_LIVE,      MASK_SetFixed, 0x33424452u, 2u, "FMI 3.0 FMU state", "token",
    "FMUState", sizeof(fmi3Boolean), sizeof(Events)};

void rest_extra(Instance *inst) { inst->ev.next_instant = 0.0; }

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
    (void)resourcePath, (void)visible, (void)requiredIntermediateVariables, (void)intermediateUpdate;
    if (nRequiredIntermediateVariables > 0) { /* providesIntermediateUpdate is false */
        Instance probe;
        memset(&probe, 0, sizeof probe);
        probe.logger = logMessage;
        probe.environment = instanceEnvironment;
        probe_init(&probe, instanceName);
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

#if MODEL_DISCRETE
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
static int first_event(const Instance *inst, Position now, Position end, Position *event) {
    const Machine *m = &inst->core.m;
    Position next = {now.k + 1, 0.0}, none = {end.k + 1, 0.0};
    *event = model_mutable_offset < model_state_size ? next : none;
#ifdef VR_reset_period
    if (m->v[VR_reset_period] > 0.0) {
        double j = inst->ev.next_instant;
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
static void pass_instants(Instance *inst, Position now) {
#ifdef VR_reset_period
    const Machine *m = &inst->core.m;
    if (m->v[VR_reset_period] > 0.0)
        while (!before(now, fixed_instant(m, inst->ev.next_instant))) inst->ev.next_instant += 1.0;
#else
    (void)inst, (void)now;
#endif
}
#endif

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
    double h = communicationStepSize;
    if (!check_step(inst, currentCommunicationPoint, h)) return fmi3Error;
    long long n = 1;
    double frac_end = 0.0;
    int event = 0, early = 0;
    if (!step_instants(inst, h, 1, &n, &frac_end)) return fmi3Error;
#if MODEL_DISCRETE
    if (inst->ev.event_mode) {
        Position now = {m->k, m->frac}, end = {m->k + n, frac_end}, at;
        event = first_event(inst, now, end, &at);
        if (event && inst->ev.early_return && before(at, end)) { /* stop at the event */
            early = 1;
            n = at.k - m->k;
            frac_end = at.frac;
            h = ((double)n + frac_end - m->frac) * m->v[VR_Ts];
        }
    }
#else
    (void)m;
#endif
    if (!advance_step(inst, n, frac_end, h)) return fmi3Error;
#if MODEL_DISCRETE
    Position reached = {m->k, m->frac};
    pass_instants(inst, reached);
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
static double next_cs_event(const Instance *inst) {
#if MODEL_DISCRETE
    const Machine *m = &inst->core.m;
    Position now = {m->k, m->frac}, far = {LLONG_MAX / 2, 0.0}, at;
    if (!first_event(inst, now, far, &at)) return INFINITY;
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
