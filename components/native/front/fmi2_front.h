/* The FMI 2.0 part of the front library, shared by the two FMI 2.0 fronts (fmi2_glue.c,
 * components/fmi/fmi2_shim.c): the importer's logger, the checks every call starts with, the
 * getters' and setters' frame, and the functions both answer alike (fmi2_front.c). A call is
 * first checked against the instance's state (MASK_* of fmi2_states.h), then its arguments;
 * a refused call returns fmi2Error and leaves the instance as it was. */
#ifndef RDOB_FMI2_FRONT_H
#define RDOB_FMI2_FRONT_H

#include "fmi2Functions.h"
#include "fmi2_states.h"
#include "fmi_front.h"

/* --- provided by the front ---------------------------------------------------------------------- */

/* The importer's callbacks (fmi2Instantiate). */
const fmi2CallbackFunctions *callbacks_of(const Instance *inst);

/* The instance's state, a State of fmi2_states.h. */
int machine_state(const Instance *inst);

/* The answer to a call on the NULL instance, named `function`. */
fmi2Status no_instance(const char *function);

/* --- provided by fmi2_front.c ------------------------------------------------------------------- */

/* fmi2SetupExperiment's arguments: a finite start, a stop (if defined) not before it. */
int check_experiment(Instance *inst, double start, int stop_defined, double stop);

/* --- the frame of the FMI functions ------------------------------------------------------------- */

/* Refuse a call in the wrong state; declares `inst`. */
#define ENTER(c, mask, fname)                                                                        \
    Instance *inst = (Instance *)(c);                                                                \
    if (!inst) return no_instance("fmi2" fname);                                                     \
    if (!(machine_state(inst) & (mask))) {                                                           \
        refuse(inst, "fmi2" fname " is not allowed in state '%s'", state_name(machine_state(inst))); \
        return fmi2Error;                                                                            \
    }

#define NEED_ARRAY(p, n, what) \
    if (!check_array(inst, p, n, what)) return fmi2Error

/* The value references and the values of a get or set: one test when both are there. */
#define NEED_VR_AND_VALUES(vr, value, n)  \
    if ((n) > 0 && (!(vr) || !(value))) { \
        NEED_ARRAY(vr, n, "vr");          \
        NEED_ARRAY(value, n, "value");    \
    }

/* The body of a function the model description says the FMU does not provide (`why`). */
#define NOT_PROVIDED(call, why) \
    return refuse(inst, "fmi2" call " is not provided by %s (%s)", MODEL_NAME, why), fmi2Error

/* fmi2GetReal, fmi2GetInteger and fmi2GetBoolean, alike but for the C type: after the checks of
 * the call, GET(fname, type) returns its status (the front reads the values or forwards the call). */
#define FMI2_GETTER(fname, ctype, type, GET)                                                                        \
    FMI2_Export fmi2Status fmi2##fname(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, ctype value[]) { \
        ENTER(c, MASK_Get, #fname);                                                                                 \
        NEED_VR_AND_VALUES(vr, value, nvr);                                                                         \
        GET(fname, type);                                                                                           \
    }
#define FMI2_GETTERS(GET)                              \
    FMI2_GETTER(GetReal, fmi2Real, REAL, GET)          \
    FMI2_GETTER(GetInteger, fmi2Integer, INTEGER, GET) \
    FMI2_GETTER(GetBoolean, fmi2Boolean, BOOLEAN, GET)

/* fmi2SetReal, fmi2SetInteger and fmi2SetBoolean, alike but for the C type and its conversion to
 * the double the table holds: after the checks of the call each value in turn passes
 * SET_ONE(inst, vr, type, value, call), which refuses it (0) or takes it, and then
 * DONE(fname) returns the status. */
#define FMI2_SETTER(fname, ctype, type, convert, SET_ONE, DONE)                                    \
    FMI2_Export fmi2Status fmi2##fname(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                                       const ctype value[]) {                                      \
        ENTER(c, MASK_Set, #fname);                                                                \
        NEED_VR_AND_VALUES(vr, value, nvr);                                                        \
        for (size_t i = 0; i < nvr; i++)                                                           \
            if (!SET_ONE(inst, vr[i], type, convert(value[i]), "fmi2" #fname)) return fmi2Error;   \
        DONE(fname);                                                                               \
    }
#define AS_DOUBLE(x) ((double)(x))
#define AS_BOOLEAN(x) ((x) != fmi2False ? 1.0 : 0.0)
#define FMI2_SETTERS(SET_ONE, DONE)                                         \
    FMI2_SETTER(SetReal, fmi2Real, REAL, AS_DOUBLE, SET_ONE, DONE)          \
    FMI2_SETTER(SetInteger, fmi2Integer, INTEGER, AS_DOUBLE, SET_ONE, DONE) \
    FMI2_SETTER(SetBoolean, fmi2Boolean, BOOLEAN, AS_BOOLEAN, SET_ONE, DONE)

#endif
