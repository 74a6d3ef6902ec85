/* FMI 2.0 front shared by every native rdob-cosim FMU: co-simulation and, in its
 * own section at the end, model exchange (one binary, as Reference-FMUs).
 *
 * Structure after the Modelica Association's Reference-FMUs (src/fmi2Functions.c):
 * each function first checks that it is allowed in the instance's current
 * state (the MASK_* sets of fmi2_states.h, from the state table of FMI 2.0 4.2.4),
 * then checks its arguments, then acts. A refused call returns fmi2Error,
 * leaves the instance as it was (so an importer may correct and go on, or
 * restore an FMU state) and logs one line naming the variable, the value and
 * the time, also when logging is off: an error nobody can read helps no one.
 *
 * Real-time: everything is allocated in fmi2Instantiate; fmi2DoStep and the
 * get/set value functions allocate nothing and do no I/O but the logger.
 * Only fmi2GetFMUstate/fmi2DeSerializeFMUstate allocate (a state copy).
 */
#include "portable.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_front.h"
#include "machine.h"
#include "model.h"

/* The variable table, the log categories, the call checks and the functions both FMI 2.0
 * fronts answer alike: the front library, fmi_front.h and fmi2_front.h. States and allowed
 * calls: fmi2_states.h. What the native fronts of both FMI versions drive alike (steps, held
 * inputs, values, FMU states, model exchange's arrays): machine.h. */

struct Instance {
    Core core; /* first: machine.h */
    fmi2CallbackFunctions cb;
};

/* The words of the shared messages and the FMU state's header ("RDOB", layout 2: Machine has frac
 * and held, steps between instants), in machine.h's order. */
const Version VERSION = {"fmi2",     Instantiated,        ANY_LIVE, MASK_SetFixed, 0x52444f42u, 2u, "FMU state", "GUID",
                         "FMUstate", sizeof(fmi2Boolean), 0};

void rest_extra(Instance *inst) { (void)inst; }

int state_fits(Instance *inst, const Machine *m, const void *extra) {
    (void)extra;
    if (m->me != inst->core.m.me)
        return refuse(inst, "fmi2SetFMUstate: the FMU state is of a %s instance, this one runs %s",
                      m->me ? "model-exchange" : "co-simulation", inst->core.m.me ? "model exchange" : "co-simulation");
    return 1;
}

/* --- what the front library asks of the front ------------------------------------ */

const fmi2CallbackFunctions *callbacks_of(const Instance *inst) { return &inst->cb; }
int machine_state(const Instance *inst) { return inst->core.m.state; }

/* NULL instances are refused without a message: there is no logger to write it to. */
fmi2Status no_instance(const char *function) {
    (void)function;
    return fmi2Error;
}

#define STATUS(ok) ((ok) ? fmi2OK : fmi2Error)
#define FMI(name) fmi2##name

/* --- creation and destruction ------------------------------------------------------- */

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation, (void)visible;
    if (!functions) return NULL;
    /* A temporary instance on the stack, so that refusals below are logged like any other. */
    Instance probe;
    memset(&probe, 0, sizeof probe);
    probe.cb = *functions;
    probe_init(&probe, instanceName);
    if (!instanceName || !*instanceName) {
        refuse(&probe, "fmi2Instantiate: the instance name must not be empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        refuse(&probe, "fmi2Instantiate: fmuType %d is neither ModelExchange (0) nor CoSimulation (1)", (int)fmuType);
        return NULL;
    }
    probe.core.m.me = fmuType == fmi2ModelExchange;
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        refuse(&probe, "fmi2Instantiate: GUID '%s' is not this FMU's (%s %s)", fmuGUID ? fmuGUID : "(null)", MODEL_NAME,
               MODEL_GUID);
        return NULL;
    }
    Instance *inst = instance_new(&probe, sizeof probe, loggingOn != fmi2False, "fmi2Instantiate");
    if (!inst) return NULL;
    machine_rest(inst, 0.0);
    inst->core.m.stale = 1;
    log_message(inst, LOG_ALL, "instantiated %s (native, %s, %s)", MODEL_NAME, MODEL_GUID,
                inst->core.m.me ? "model exchange" : "co-simulation");
    return inst;
}

void fmi2FreeInstance(fmi2Component c) { instance_free((Instance *)c); }

/* --- initialisation, termination, reset ---------------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined, (void)tolerance;
    ENTER(c, MASK_SetupExperiment, "SetupExperiment");
    if (!check_experiment(inst, startTime, stopTimeDefined, stopTime)) return fmi2Error;
    machine_rest(inst, startTime);
    inst->core.m.stale = 1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER(c, MASK_EnterInitializationMode, "EnterInitializationMode");
    if (!machine_setup(inst)) return fmi2Error;
    inst->core.m.state = InitializationMode;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER(c, MASK_ExitInitializationMode, "ExitInitializationMode");
    return STATUS(exit_initialization(inst, inst->core.m.me ? EventMode : StepComplete));
}

END_FUNCTIONS(fmi2Status, fmi2Component)

/* --- getting and setting values ------------------------------------------------------- */

/* The getters read the table, the setters write it (fmi2_front.h; String variables: none). */
#define READ(fname, type) return STATUS(read_values(inst, vr, nvr, type, "fmi2" #fname, value))
#define STORED(fname) return fmi2OK
FMI2_GETTERS(READ)
FMI2_SETTERS(set_value, STORED)

/* --- FMU states: machine.h ------------------------------------------------------------ */

FMU_STATE_FUNCTIONS(fmi2Status, fmi2Component, fmi2FMUstate, fmi2Byte, GetFMUstate, SetFMUstate, FreeFMUstate,
                    SerializedFMUstateSize, SerializeFMUstate, DeSerializeFMUstate)

/* --- stepping: machine.h ------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(c, MASK_DoStep, "DoStep");
    double h = communicationStepSize;
    if (!check_step(inst, currentCommunicationPoint, h)) return fmi2Error;
    long long n = 1;
    double frac_end = 0.0;
    if (!step_instants(inst, h, 0, &n, &frac_end)) return fmi2Error;
    return STATUS(advance_step(inst, n, frac_end, h));
}

/* === model exchange (FMI 2.0 chapter 3) ============================================
 * Kept apart from the co-simulation stepping above. The same discipline: each
 * call is checked against the state (MASK_* of fmi2_states.h), then its
 * arguments; a refusal logs one line and leaves the instance as it was. The
 * model's discrete state changes in fmi2NewDiscreteStates alone
 * (model_event_update); nothing here allocates. */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ENTER(c, MASK_EnterEventMode, "EnterEventMode");
    inst->core.m.state = EventMode;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    ENTER(c, MASK_NewDiscreteStates, "NewDiscreteStates");
    NEED_ARRAY(eventInfo, 1, "eventInfo");
    int changed = 0;
    model_event_update(inst, &changed);
    inst->core.m.outputs_valid = 0;
    double next = model_me_next_time_event(inst);
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = changed ? fmi2True : fmi2False;
    eventInfo->nextEventTimeDefined = isfinite(next) ? fmi2True : fmi2False;
    eventInfo->nextEventTime = isfinite(next) ? next : 0.0;
    return fmi2OK;
}

/* Continuous-time mode, the time, the states, derivatives, event indicators and nominals: machine.h. */
#define ME_ENTER ENTER
ME_FUNCTIONS(fmi2Status, fmi2Component, fmi2Real, fmi2Boolean, GetDerivatives)

/* The derivatives' and outputs' sensitivities to the states and inputs (model exchange): machine.h. */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    ENTER(c, MASK_GetDirectionalDerivative, "GetDirectionalDerivative");
    return STATUS(me_directional(inst, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown,
                                 "GetDirectionalDerivative"));
}
