/* The FMI 3.0 Co-Simulation front of a loop FMU: each call is the FMI 2.0 loop's (loop_front.c, compiled in the
 * same binary with FMI2_FUNCTION_PREFIX loop2_: loop2.c), so the FMI 3.0 loop FMU gives the FMI 2.0 one's bits. The
 * value references are the FMI 2.0 loop's; LOOP_TIME_VR (loop_plan.h) is the independent variable time. No event mode,
 * no early return; the types the loop has are Float64, Int32 and Boolean, any other type's call is
 * refused. */
#include "portable.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#define FMI2_FUNCTION_PREFIX loop2_
#include "fmi2Functions.h" /* the loop2_fmi2... functions of loop_front.c */
#include "loop_plan.h"
#include "fmi3Functions.h"

double loop2_LoopTime(fmi2Component c); /* loop_front.c's time now */

#define MAX_BATCH 64

typedef struct {
    fmi2Component loop;
    fmi2CallbackFunctions cb;
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
} Front;

static void forward(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                    fmi2String message, ...) {
    (void)name;
    Front *f = (Front *)env;
    if (!f->log) return;
    char text[1024];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    f->log(f->env, (fmi3Status)status, category, text);
}

static fmi3Status refuse(fmi3Instance instance, const char *what) {
    Front *f = (Front *)instance;
    if (f && f->log) f->log(f->env, fmi3Error, "logStatusError", what);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    if (!instance) return fmi3Error;
    return (fmi3Status)fmi2SetDebugLogging(((Front *)instance)->loop, loggingOn, nCategories, categories);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)earlyReturnAllowed, (void)requiredIntermediateVariables, (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    Front probe = {NULL, {NULL, NULL, NULL, NULL, NULL}, logMessage, instanceEnvironment};
    if (eventModeUsed) {
        refuse(&probe, "fmi3InstantiateCoSimulation: a loop FMU has no event mode (hasEventMode=\"false\")");
        return NULL;
    }
    Front *f = (Front *)calloc(1, sizeof(Front));
    if (!f) return NULL;
    *f = probe;
    fmi2CallbackFunctions cb = {forward, calloc, free, NULL, f};
    f->cb = cb;
    f->loop = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken, resourcePath, &f->cb,
                              visible ? fmi2True : fmi2False, loggingOn ? fmi2True : fmi2False);
    if (!f->loop) {
        free(f);
        return NULL;
    }
    return f;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    Front probe = {NULL, {NULL, NULL, NULL, NULL, NULL}, logMessage, instanceEnvironment};
    refuse(&probe, "fmi3InstantiateModelExchange: a loop FMU has Co-Simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    Front probe = {NULL, {NULL, NULL, NULL, NULL, NULL}, logMessage, instanceEnvironment};
    refuse(&probe, "fmi3InstantiateScheduledExecution: a loop FMU has Co-Simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Front *f = (Front *)instance;
    if (!f) return;
    fmi2FreeInstance(f->loop);
    free(f);
}

#define LOOP_OF(instance)           \
    Front *f = (Front *)(instance); \
    if (!f) return fmi3Error;

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    LOOP_OF(instance);
    fmi2Status s = fmi2SetupExperiment(f->loop, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
    return (fmi3Status)(s > fmi2Warning ? s : fmi2EnterInitializationMode(f->loop));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    LOOP_OF(instance);
    return (fmi3Status)fmi2ExitInitializationMode(f->loop);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return refuse(instance, "fmi3EnterEventMode: no event mode"); }

fmi3Status fmi3Terminate(fmi3Instance instance) {
    LOOP_OF(instance);
    return (fmi3Status)fmi2Terminate(f->loop);
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    LOOP_OF(instance);
    return (fmi3Status)fmi2Reset(f->loop);
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    LOOP_OF(instance);
    fmi2Status s = fmi2DoStep(f->loop, currentCommunicationPoint, communicationStepSize,
                              noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = loop2_LoopTime(f->loop);
    return (fmi3Status)s;
}

/* --- values: Float64 (and time), Int32 and Boolean are the loop's Real, Integer and Boolean ------------- */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Float64 values[], size_t nValues) {
    LOOP_OF(instance);
    if (nValues != nValueReferences) return refuse(instance, "fmi3GetFloat64: nValues is not nValueReferences");
    for (size_t i = 0; i < nValueReferences; i++) {
        fmi2Status s = valueReferences[i] == LOOP_TIME_VR ? (values[i] = loop2_LoopTime(f->loop), fmi2OK)
                                                          : fmi2GetReal(f->loop, &valueReferences[i], 1, &values[i]);
        if (s > fmi2Warning) return (fmi3Status)s;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Float64 values[], size_t nValues) {
    LOOP_OF(instance);
    if (nValues != nValueReferences) return refuse(instance, "fmi3SetFloat64: nValues is not nValueReferences");
    return (fmi3Status)fmi2SetReal(f->loop, valueReferences, nValueReferences, values);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues) {
    LOOP_OF(instance);
    if (nValues != nValueReferences) return refuse(instance, "fmi3GetInt32: nValues is not nValueReferences");
    return (fmi3Status)fmi2GetInteger(f->loop, valueReferences, nValueReferences, values);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues) {
    LOOP_OF(instance);
    if (nValues != nValueReferences) return refuse(instance, "fmi3SetInt32: nValues is not nValueReferences");
    return (fmi3Status)fmi2SetInteger(f->loop, valueReferences, nValueReferences, values);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          fmi3Boolean values[], size_t nValues) {
    LOOP_OF(instance);
    if (nValues != nValueReferences) return refuse(instance, "fmi3GetBoolean: nValues is not nValueReferences");
    for (size_t i0 = 0; i0 < nValueReferences; i0 += MAX_BATCH) {
        fmi2Boolean v[MAX_BATCH];
        size_t n = nValueReferences - i0 < MAX_BATCH ? nValueReferences - i0 : MAX_BATCH;
        fmi2Status s = fmi2GetBoolean(f->loop, valueReferences + i0, n, v);
        if (s > fmi2Warning) return (fmi3Status)s;
        for (size_t i = 0; i < n; i++) values[i0 + i] = v[i] != fmi2False;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                          const fmi3Boolean values[], size_t nValues) {
    LOOP_OF(instance);
    if (nValues != nValueReferences) return refuse(instance, "fmi3SetBoolean: nValues is not nValueReferences");
    for (size_t i0 = 0; i0 < nValueReferences; i0 += MAX_BATCH) {
        fmi2Boolean v[MAX_BATCH];
        size_t n = nValueReferences - i0 < MAX_BATCH ? nValueReferences - i0 : MAX_BATCH;
        for (size_t i = 0; i < n; i++) v[i] = values[i0 + i] ? fmi2True : fmi2False;
        fmi2Status s = fmi2SetBoolean(f->loop, valueReferences + i0, n, v);
        if (s > fmi2Warning) return (fmi3Status)s;
    }
    return fmi3OK;
}

/* --- the types a loop FMU has none of, and what it does not offer ---------------------------------------- */

#define NO_TYPE(T)                                                                                                  \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3##T values[],       \
                          size_t nValues) {                                                                         \
        (void)vr, (void)nvr, (void)values, (void)nValues;                                                           \
        return refuse(instance, "fmi3Get" #T ": the loop has no " #T " variables");                                 \
    }                                                                                                               \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3##T values[], \
                          size_t nValues) {                                                                         \
        (void)vr, (void)nvr, (void)values, (void)nValues;                                                           \
        return refuse(instance, "fmi3Set" #T ": the loop has no " #T " variables");                                 \
    }
NO_TYPE(Float32)
NO_TYPE(Int8)
NO_TYPE(UInt8)
NO_TYPE(Int16)
NO_TYPE(UInt16)
NO_TYPE(UInt32)
NO_TYPE(Int64)
NO_TYPE(UInt64)
NO_TYPE(String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)vr, (void)nvr, (void)valueSizes, (void)values, (void)nValues;
    return refuse(instance, "fmi3GetBinary: the loop has no Binary variables");
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)vr, (void)nvr, (void)valueSizes, (void)values, (void)nValues;
    return refuse(instance, "fmi3SetBinary: the loop has no Binary variables");
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)vr, (void)nvr, (void)values;
    return refuse(instance, "fmi3GetClock: the loop has no clocks");
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    (void)vr, (void)nvr, (void)values;
    return refuse(instance, "fmi3SetClock: the loop has no clocks");
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr, size_t *n) {
    (void)vr, (void)n;
    return refuse(instance, "fmi3GetNumberOfVariableDependencies: see the ModelStructure");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t e1[],
                                       fmi3ValueReference independents[], size_t e2[], fmi3DependencyKind kinds[],
                                       size_t n) {
    (void)dependent, (void)e1, (void)independents, (void)e2, (void)kinds, (void)n;
    return refuse(instance, "fmi3GetVariableDependencies: see the ModelStructure");
}
/* FMU states: the FMI 2.0 loop's (which holds the time too). */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *s) {
    LOOP_OF(instance);
    return (fmi3Status)fmi2GetFMUstate(f->loop, (fmi2FMUstate *)s);
}
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState s) {
    LOOP_OF(instance);
    return (fmi3Status)fmi2SetFMUstate(f->loop, (fmi2FMUstate)s);
}
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *s) {
    LOOP_OF(instance);
    return (fmi3Status)fmi2FreeFMUstate(f->loop, (fmi2FMUstate *)s);
}
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState s, size_t *n) {
    LOOP_OF(instance);
    return (fmi3Status)fmi2SerializedFMUstateSize(f->loop, (fmi2FMUstate)s, n);
}
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState s, fmi3Byte b[], size_t n) {
    LOOP_OF(instance);
    return (fmi3Status)fmi2SerializeFMUstate(f->loop, (fmi2FMUstate)s, (fmi2Byte *)b, n);
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte b[], size_t n, fmi3FMUState *s) {
    LOOP_OF(instance);
    return (fmi3Status)fmi2DeSerializeFMUstate(f->loop, (const fmi2Byte *)b, n, (fmi2FMUstate *)s);
}
fmi3Status fmi3EnterStepMode(fmi3Instance instance) { return refuse(instance, "fmi3EnterStepMode: no event mode"); }
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr, (void)nvr, (void)orders, (void)values, (void)nValues;
    return refuse(instance, "fmi3GetOutputDerivatives: not provided");
}

/* Model Exchange, Scheduled Execution, clocks, configuration mode, derivatives: none in a loop FMU. The arguments
 * are named only where the standard's prototype (fmi3FunctionTypes.h) needs them. */
#define REFUSE(name, ...)                                                     \
    fmi3Status fmi3##name(fmi3Instance instance, __VA_ARGS__) {               \
        return refuse(instance, "fmi3" #name ": not provided by a loop FMU"); \
    }
#define REFUSE0(name)                                                         \
    fmi3Status fmi3##name(fmi3Instance instance) {                            \
        return refuse(instance, "fmi3" #name ": not provided by a loop FMU"); \
    }

#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
REFUSE(GetDirectionalDerivative, const fmi3ValueReference u[], size_t nu, const fmi3ValueReference k[], size_t nk,
       const fmi3Float64 seed[], size_t ns, fmi3Float64 sensitivity[], size_t nsens)
REFUSE(GetAdjointDerivative, const fmi3ValueReference u[], size_t nu, const fmi3ValueReference k[], size_t nk,
       const fmi3Float64 seed[], size_t ns, fmi3Float64 sensitivity[], size_t nsens)
REFUSE0(EnterConfigurationMode)
REFUSE0(ExitConfigurationMode)
REFUSE(GetIntervalDecimal, const fmi3ValueReference vr[], size_t n, fmi3Float64 i[], fmi3IntervalQualifier q[])
REFUSE(GetIntervalFraction, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[], fmi3UInt64 r[],
       fmi3IntervalQualifier q[])
REFUSE(GetShiftDecimal, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[])
REFUSE(GetShiftFraction, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[], fmi3UInt64 r[])
REFUSE(SetIntervalDecimal, const fmi3ValueReference vr[], size_t n, const fmi3Float64 i[])
REFUSE(SetIntervalFraction, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[], const fmi3UInt64 r[])
REFUSE(SetShiftDecimal, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[])
REFUSE(SetShiftFraction, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[], const fmi3UInt64 r[])
REFUSE0(EvaluateDiscreteStates)
REFUSE(UpdateDiscreteStates, fmi3Boolean *a, fmi3Boolean *b, fmi3Boolean *c, fmi3Boolean *d, fmi3Boolean *e,
       fmi3Float64 *t)
REFUSE0(EnterContinuousTimeMode)
REFUSE(CompletedIntegratorStep, fmi3Boolean no, fmi3Boolean *enter, fmi3Boolean *stop)
REFUSE(SetTime, fmi3Float64 time)
REFUSE(SetContinuousStates, const fmi3Float64 x[], size_t n)
REFUSE(GetContinuousStateDerivatives, fmi3Float64 dx[], size_t n)
REFUSE(GetEventIndicators, fmi3Float64 z[], size_t n)
REFUSE(GetContinuousStates, fmi3Float64 x[], size_t n)
REFUSE(GetNominalsOfContinuousStates, fmi3Float64 x[], size_t n)
REFUSE(GetNumberOfEventIndicators, size_t *n)
REFUSE(GetNumberOfContinuousStates, size_t *n)
REFUSE(ActivateModelPartition, fmi3ValueReference clock, fmi3Float64 t)
