/* The front library, FMI 2.0 part: fmi2_front.h. The FMI functions here are those that both
 * FMI 2.0 fronts answer alike: the inquiries, the log choice, the String variables (there are
 * none) and what neither provides. */
#include "portable.h"

#include "fmi2_front.h"

#include <math.h>

const char *const TYPE_NAMES[] = {"Real", "Integer", "Boolean"};

/* The logger takes a printf format: escape '%' so that a message is passed as it is (to loggers
 * that format it, and to those that do not). */
void emit(Instance *inst, int status, const char *category, const char *text) {
    const fmi2CallbackFunctions *cb = callbacks_of(inst);
    char escaped[8192 + 64]; /* the longest text passed on (fmi2_shim.c's), a few '%' doubled */
    size_t j = 0;
    if (!cb->logger) return;
    for (const char *p = text; *p && j + 2 < sizeof escaped; p++) {
        if (*p == '%') escaped[j++] = '%';
        escaped[j++] = *p;
    }
    escaped[j] = '\0';
    cb->logger(cb->componentEnvironment, head_of(inst)->name, (fmi2Status)status, category, escaped);
}

int check_experiment(Instance *inst, double start, int stop_defined, double stop) {
    if (!isfinite(start))
        return refuse(inst, "fmi2SetupExperiment: start time %s is not finite", nonfinite_text(start));
    if (stop_defined && !(stop >= start))
        return refuse(inst, "fmi2SetupExperiment: stop time %g is before the start time %g", stop, start);
    return 1;
}

/* --- inquire version, logging ------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ENTER(c, MASK_SetDebugLogging, "SetDebugLogging");
    NEED_ARRAY(categories, nCategories, "categories");
    if (!choose_categories(inst, loggingOn != fmi2False, nCategories, categories, "fmi2SetDebugLogging"))
        return fmi2Error;
    return fmi2OK;
}

/* --- String variables: none ----------------------------------------------------------------------- */

/* A get or set of String values: refused unless it names none. */
static fmi2Status no_strings(Instance *inst, const fmi2ValueReference vr[], size_t nvr, const char *call) {
    if (nvr == 0) return fmi2OK;
    refuse(inst, "%s: %s has no String variables (value reference %u)", call, MODEL_NAME, vr ? (unsigned)vr[0] : 0u);
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ENTER(c, MASK_Get, "GetString");
    (void)value;
    return no_strings(inst, vr, nvr, "fmi2GetString");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    ENTER(c, MASK_Set, "SetString");
    (void)value;
    return no_strings(inst, vr, nvr, "fmi2SetString");
}

/* --- not provided (the model description says so) ------------------------------------------------ */

#if !MODEL_DIRECTIONAL /* the native front's: fmi2_glue.c */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    ENTER(c, ANY_LIVE, "GetDirectionalDerivative");
    NOT_PROVIDED("GetDirectionalDerivative", "providesDirectionalDerivative is false");
}
#endif

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    ENTER(c, ANY_LIVE, "SetRealInputDerivatives");
    NOT_PROVIDED("SetRealInputDerivatives", "canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    ENTER(c, ANY_LIVE, "GetRealOutputDerivatives");
    NOT_PROVIDED("GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ENTER(c, ANY_LIVE, "CancelStep");
    NOT_PROVIDED("CancelStep", "fmi2DoStep never returns fmi2Pending");
}

#define STATUS_FUNCTION(fname, type)                                               \
    fmi2Status fmi2##fname(fmi2Component c, const fmi2StatusKind s, type *value) { \
        (void)s, (void)value;                                                      \
        ENTER(c, ANY_LIVE, #fname);                                                \
        NOT_PROVIDED(#fname, "fmi2DoStep never returns fmi2Pending");              \
    }
STATUS_FUNCTION(GetStatus, fmi2Status)
STATUS_FUNCTION(GetRealStatus, fmi2Real)
STATUS_FUNCTION(GetIntegerStatus, fmi2Integer)
STATUS_FUNCTION(GetBooleanStatus, fmi2Boolean)
STATUS_FUNCTION(GetStringStatus, fmi2String)
