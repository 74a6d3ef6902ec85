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
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_front.h"
#include "model.h"

/* The variable table, the log categories, the call checks and the functions both FMI 2.0
 * fronts answer alike: the front library, fmi_front.h and fmi2_front.h. States and allowed
 * calls: fmi2_states.h. */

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
    double step_size; /* discrete: last step accepted from an instant, its n and frac */
    long long step_n;
    double step_frac;
    double frac;                              /* discrete: samples since instant k, 0 <= frac < 1 */
    double held[N_INPUTS > 0 ? N_INPUTS : 1]; /* frac > 0: the inputs instant k took */
    int me;                                   /* instantiated for model exchange */
    double t_me;                              /* model exchange: the time fmi2SetTime gave */
} Machine;

struct Instance {
    fmi2CallbackFunctions cb;
    Head head; /* name, log choice */
    Machine m;
    ModelState *model;
    ModelState *before_step; /* the state a refused step rolls back to (fmi2DoStep) */
};

double *vars(Instance *inst) { return inst->m.v; }
ModelState *state_of(Instance *inst) { return inst->model; }
long long steps_taken(const Instance *inst) { return inst->m.k; }
double start_time_of(const Instance *inst) { return inst->m.start_time; }

/* Discrete: the time of sample instant k + i, start + (k + i) Ts (no accumulated
 * rounding); continuous: now, t_base + (k - k_base) h, as components/model/plant.py keeps it. */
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

/* Time now: frac samples after instant k (RdobSlave.time); the time a refusal names. */
double time_now(const Instance *inst) {
#if MODEL_DISCRETE
    return time_at(inst, 0) + inst->m.frac * inst->m.v[VR_Ts];
#else
    return time_at(inst, 0);
#endif
}

/* --- what the front library asks of the front ------------------------------------ */

Head *head_of(Instance *inst) { return &inst->head; }
const fmi2CallbackFunctions *callbacks_of(const Instance *inst) { return &inst->cb; }
int machine_state(const Instance *inst) { return inst->m.state; }

/* NULL instances are refused without a message: there is no logger to write it to. */
fmi2Status no_instance(const char *function) {
    (void)function;
    return fmi2Error;
}

/* --- helpers of the FMI functions ------------------------------------------------ */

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
    m->t_me = start_time;
}

/* model_setup with the instance at rest (the Python slave's _remake_core). */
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

/* The value references of the outputs (found once: the table is constant), so that a
 * step checks its one to three outputs, not every variable. */
static size_t output_vrs(const size_t **vrs) {
    static size_t list[N_VARIABLES];
    static long count = -1;
    if (count < 0) {
        long found = 0;
        for (size_t vr = 0; vr < N_VARIABLES; vr++)
            if (VARIABLES[vr].causality == OUTPUT) list[found++] = vr;
        count = found;
    }
    *vrs = list;
    return (size_t)count;
}

/* The value references of the inputs, in table order (Machine.held's order);
 * a variable, not N_INPUTS, in the loops: Reference has none (i < 0 warns). */
static const size_t n_inputs = N_INPUTS;
static const size_t *input_vrs(void) {
    static size_t list[N_INPUTS > 0 ? N_INPUTS : 1];
    static int found = 0;
    if (!found) {
        size_t i = 0;
        for (size_t vr = 0; vr < N_VARIABLES; vr++)
            if (VARIABLES[vr].causality == INPUT) list[i++] = vr;
        found = 1;
    }
    return list;
}

/* Exchange the current inputs with those instant k took (Machine.held); twice
 * restores them. Between instants the outputs are instant k's, from its inputs,
 * and the step that leaves it commits instant k with them (RdobSlave._with_held). */
static void swap_held(Instance *inst) {
    const size_t *inputs = input_vrs();
    for (size_t i = 0; i < n_inputs; i++) {
        double current = inst->m.v[inputs[i]];
        inst->m.v[inputs[i]] = inst->m.held[i];
        inst->m.held[i] = current;
    }
}

/* model_outputs at the time now: from the held inputs between instants. */
static void outputs_now(Instance *inst) {
    if (inst->m.frac > 0.0) {
        swap_held(inst);
        model_outputs(inst);
        swap_held(inst);
    } else {
        model_outputs(inst);
    }
}

static void refresh_outputs(Instance *inst); /* model exchange section */

/* The values of a getter (FMI2_GETTERS) whose call checks passed. */
static fmi2Status get_values(Instance *inst, const fmi2ValueReference vr[], size_t nvr, VarType type, const char *call,
                             void *out) {
    if (nvr > 0 && inst->m.stale && !setup(inst)) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        if (!check_vr(inst, vr[i], type, call)) return fmi2Error;
        if (VARIABLES[vr[i]].causality >= OUTPUT && !inst->m.outputs_valid) {
            refresh_outputs(inst);
            inst->m.outputs_valid = 1;
        }
        double v = inst->m.v[vr[i]];
        if (type == REAL) ((fmi2Real *)out)[i] = v;
        else if (type == INTEGER) ((fmi2Integer *)out)[i] = (fmi2Integer)v;
        else ((fmi2Boolean *)out)[i] = v != 0.0 ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

/* One value of a setter (FMI2_SETTERS), set as it passes: earlier ones of a refused call stay set. */
static int set_value(Instance *inst, fmi2ValueReference vr, VarType type, double value, const char *call) {
    const Variable *var = settable(inst, vr, type, value, inst->m.state & MASK_SetFixed, call);
    if (!var) return 0;
    if (var->causality == LOCAL)
        return refuse(inst, "%s: '%s' is a continuous state or derivative, set the states with fmi2SetContinuousStates",
                      call, var->name);
    if (var->causality == PARAMETER) {
        inst->m.stale = 1;
    } else {
        if (!isfinite(value)) return refuse(inst, "input '%s' = %s is not finite", var->name, nonfinite_text(value));
        /* an input set to the same bits keeps the outputs, so does any input between
         * instants: the outputs are then the last instant's */
        if (!same_bits(inst->m.v[vr], value) && inst->m.frac == 0.0) inst->m.outputs_valid = 0;
    }
    inst->m.v[vr] = value;
    return 1;
}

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
    snprintf(probe.head.name, sizeof probe.head.name, "%s", instanceName ? instanceName : "?");
    probe.m.state = Instantiated;
    probe.m.start_time = 0.0;
    probe.m.h_last = NAN;
    set_start_values(&probe.m);
    if (!instanceName || !*instanceName) {
        refuse(&probe, "fmi2Instantiate: the instance name must not be empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        refuse(&probe, "fmi2Instantiate: fmuType %d is neither ModelExchange (0) nor CoSimulation (1)", (int)fmuType);
        return NULL;
    }
    probe.m.me = fmuType == fmi2ModelExchange;
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        refuse(&probe, "fmi2Instantiate: GUID '%s' is not this FMU's (%s %s)", fmuGUID ? fmuGUID : "(null)", MODEL_NAME,
               MODEL_GUID);
        return NULL;
    }
    Instance *inst = (Instance *)calloc(1, sizeof(Instance));
    ModelState *model = (ModelState *)calloc(1, model_state_size ? model_state_size : 1);
    ModelState *before_step = (ModelState *)calloc(1, model_state_size ? model_state_size : 1);
    if (!inst || !model || !before_step) {
        free(inst);
        free(model);
        free(before_step);
        refuse(&probe, "fmi2Instantiate: out of memory");
        return NULL;
    }
    *inst = probe;
    inst->model = model;
    inst->before_step = before_step;
    inst->head.logging_on = loggingOn != fmi2False;
    for (int j = 0; j < N_CATEGORIES; j++) inst->head.categories[j] = 1;
    rest(&inst->m, 0.0);
    inst->m.stale = 1;
    log_message(inst, LOG_ALL, "instantiated %s (native, %s, %s)", MODEL_NAME, MODEL_GUID,
                inst->m.me ? "model exchange" : "co-simulation");
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!inst) return;
    free(inst->model);
    free(inst->before_step);
    free(inst);
}

/* --- initialisation, termination, reset ---------------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined, (void)tolerance;
    ENTER(c, MASK_SetupExperiment, "SetupExperiment");
    if (!check_experiment(inst, startTime, stopTimeDefined, stopTime)) return fmi2Error;
    rest(&inst->m, startTime);
    inst->m.stale = 1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER(c, MASK_EnterInitializationMode, "EnterInitializationMode");
    if (!setup(inst)) return fmi2Error;
    inst->m.state = InitializationMode;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER(c, MASK_ExitInitializationMode, "ExitInitializationMode");
    if (inst->m.stale && !setup(inst)) return fmi2Error;
    inst->m.state = inst->m.me ? EventMode : StepComplete;
    log_message(inst, LOG_ALL, "initialised at t = %g s", time_now(inst));
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER(c, MASK_Terminate, "Terminate");
    inst->m.state = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER(c, MASK_Reset, "Reset");
    set_start_values(&inst->m);
    rest(&inst->m, 0.0);
    inst->m.stale = 1;
    inst->m.state = Instantiated;
    memset(inst->model, 0, model_state_size);
    return fmi2OK;
}

/* --- getting and setting values ------------------------------------------------------- */

/* The getters read the table, the setters write it (fmi2_front.h; String variables: none). */
#define READ(fname, type) return get_values(inst, vr, nvr, type, "fmi2" #fname, value)
#define STORED(fname) return fmi2OK
FMI2_GETTERS(READ)
FMI2_SETTERS(set_value, STORED)

/* --- FMU states: a copy of Machine and the model state, with a header ---------------- */

#define STATE_MAGIC 0x52444f42u /* "RDOB" */
#define STATE_VERSION 2u        /* 2: Machine has frac and held (steps between instants) */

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

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ENTER(c, MASK_FMUstate, "GetFMUstate");
    NEED_ARRAY(FMUstate, 1, "FMUstate");
    Snapshot *s = (Snapshot *)*FMUstate;
    if (!s && !(s = (Snapshot *)calloc(1, snapshot_size())))
        return refuse(inst, "fmi2GetFMUstate: out of memory"), fmi2Error;
    header_init(&s->header);
    s->m = inst->m;
    memcpy(s + 1, inst->model, model_state_size);
    *FMUstate = s;
    return fmi2OK;
}

static int valid_snapshot(Instance *inst, const Snapshot *s, const char *call) {
    StateHeader expect;
    header_init(&expect);
    if (!s) return refuse(inst, "fmi2%s: FMU state is NULL", call);
    if (s->header.magic != expect.magic || s->header.version != expect.version)
        return refuse(inst, "fmi2%s: not an rdob-cosim FMU state (version %u)", call, (unsigned)STATE_VERSION);
    if (s->header.size != expect.size || memcmp(s->header.guid, expect.guid, sizeof expect.guid))
        return refuse(inst, "fmi2%s: the FMU state is of another FMU (GUID %.38s, size %lu)", call, s->header.guid,
                      (unsigned long)s->header.size);
    return 1;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ENTER(c, MASK_FMUstate, "SetFMUstate");
    const Snapshot *s = (const Snapshot *)FMUstate;
    if (!valid_snapshot(inst, s, "SetFMUstate")) return fmi2Error;
    if (s->m.me != inst->m.me)
        return refuse(inst, "fmi2SetFMUstate: the FMU state is of a %s instance, this one runs %s",
                      s->m.me ? "model-exchange" : "co-simulation", inst->m.me ? "model exchange" : "co-simulation"),
               fmi2Error;
    inst->m = s->m;
    memcpy(inst->model, s + 1, model_state_size);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ENTER(c, MASK_FMUstate, "FreeFMUstate");
    if (FMUstate) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    ENTER(c, MASK_FMUstate, "SerializedFMUstateSize");
    NEED_ARRAY(size, 1, "size");
    if (!valid_snapshot(inst, (const Snapshot *)FMUstate, "SerializedFMUstateSize")) return fmi2Error;
    *size = snapshot_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    ENTER(c, MASK_FMUstate, "SerializeFMUstate");
    NEED_ARRAY(serializedState, size, "serializedState");
    if (!valid_snapshot(inst, (const Snapshot *)FMUstate, "SerializeFMUstate")) return fmi2Error;
    if (size < snapshot_size())
        return refuse(inst, "fmi2SerializeFMUstate: buffer of %lu bytes, the state needs %lu", (unsigned long)size,
                      (unsigned long)snapshot_size()),
               fmi2Error;
    memcpy(serializedState, FMUstate, snapshot_size());
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ENTER(c, MASK_FMUstate, "DeSerializeFMUstate");
    NEED_ARRAY(serializedState, 1, "serializedState");
    NEED_ARRAY(FMUstate, 1, "FMUstate");
    if (size != snapshot_size())
        return refuse(inst, "fmi2DeSerializeFMUstate: %lu bytes, a %s state has %lu", (unsigned long)size, MODEL_NAME,
                      (unsigned long)snapshot_size()),
               fmi2Error;
    Snapshot copy; /* header and machine only: check them before allocating */
    memcpy(&copy, serializedState, sizeof copy);
    if (!valid_snapshot(inst, &copy, "DeSerializeFMUstate")) return fmi2Error;
    Snapshot *s = (Snapshot *)calloc(1, snapshot_size());
    if (!s) return refuse(inst, "fmi2DeSerializeFMUstate: out of memory"), fmi2Error;
    memcpy(s, serializedState, snapshot_size());
    if (!(s->m.state & ANY_LIVE)) {
        free(s);
        return refuse(inst, "fmi2DeSerializeFMUstate: invalid machine state %d", copy.m.state), fmi2Error;
    }
    if (!(s->m.frac >= 0.0 && s->m.frac < 1.0 && (MODEL_ANY_STEP || s->m.frac == 0.0))) {
        free(s);
        return refuse(inst, "fmi2DeSerializeFMUstate: invalid time within the sample (%g samples)", copy.m.frac),
               fmi2Error;
    }
    *FMUstate = s;
    return fmi2OK;
}

/* --- stepping ------------------------------------------------------------------------ */

/* The sample instants a step of h [s] reaches from frac samples after instant k,
 * and the samples after the last of them at its end (components/model/validation.py
 * sample_instants: the same operations and the same rule). */
#if MODEL_DISCRETE
#define SAMPLE_TOL 1e-9 /* [samples] validation.SAMPLE_TOL */
static void sample_instants(double frac, double h, double Ts, double *n, double *frac_end) {
    double x = frac + h / Ts;
    *n = floor(x + SAMPLE_TOL);
    double rest = x - *n; /* exact (Sterbenz) */
    *frac_end = rest > SAMPLE_TOL ? rest : 0.0;
}
#endif

/* (n, frac_end) of a step of h from now (RdobSlave._instants); a whole-sample
 * block (Sum, Reference) refuses a step that does not end on an instant after at
 * least one sample. */
static int step_instants(Instance *inst, double h, long long *n, double *frac_end) {
#if MODEL_DISCRETE
    double Ts = inst->m.v[VR_Ts], r;
    sample_instants(inst->m.frac, h, Ts, &r, frac_end);
    if (!MODEL_ANY_STEP && (*frac_end != 0.0 || !(r >= 1.0)))
        return refuse(inst, "step size %g s is not a positive integer multiple of Ts = %g s", h, Ts);
    if (!(r <= 9.0e15)) return refuse(inst, "step size %g s is more than 9e15 samples of Ts = %g s", h, Ts);
    *n = (long long)r;
#else
    (void)inst, (void)h;
    *n = 1;
    *frac_end = 0.0;
#endif
    return 1;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(c, MASK_DoStep, "DoStep");
    Machine *m = &inst->m;
    double h = communicationStepSize;
    if (!check_step(inst, currentCommunicationPoint, h)) return fmi2Error;
    long long n = 1;
    double frac_end = 0.0;
    if (h == m->step_size && m->frac == 0.0) { /* the 10 kHz path */
        n = m->step_n;
        frac_end = m->step_frac;
    } else {
        if (!step_instants(inst, h, &n, &frac_end)) return fmi2Error;
        if (m->frac == 0.0) {
            m->step_size = h;
            m->step_n = n;
            m->step_frac = frac_end;
        }
    }
    /* A step whose state overflows (a finite input of 1e308 through a filter) is
     * refused and rolled back, so the instance stays usable: the outputs it would
     * give at the next point are checked, and the state restored if one is not finite. */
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
        if (!ok) return fmi2Error;
        m->k += 1;
        if (n > 1 && !model_step(inst, n - 1, h)) return fmi2Error;
        m->k += n - 1;
    } else if (n > 0) {
        if (!model_step(inst, n, h)) return fmi2Error;
        m->k += n;
    }
    /* a step that ends between instants contains instant k + n: it takes these inputs */
    if (frac_end > 0.0 && (n > 0 || m->frac == 0.0)) {
        const size_t *inputs = input_vrs();
        for (size_t i = 0; i < n_inputs; i++) m->held[i] = m->v[inputs[i]];
    }
    m->frac = frac_end;
#else
    double t_now = time_now(inst);
    if (!model_step(inst, n, h)) return fmi2Error;
    if (h != m->h_last) { /* a new step size: time continues from here */
        m->t_base = t_now;
        m->k_base = m->k;
        m->h_last = h;
    }
    m->k += 1;
#endif
    outputs_now(inst);
    const size_t *outputs;
    for (size_t o = 0, count = output_vrs(&outputs); o < count; o++) {
        size_t vr = outputs[o];
        if (!isfinite(m->v[vr])) {
            char inputs[256] = "";
            size_t used = 0;
            for (size_t i = 0; i < N_VARIABLES && used < sizeof inputs; i++)
                if (VARIABLES[i].causality == INPUT) /* a step leaves the inputs as they were */
                    used += (size_t)snprintf(inputs + used, sizeof inputs - used, "%s%s = %g", used ? ", " : "",
                                             VARIABLES[i].name, m->v[i]);
            double value = m->v[vr];
            m->k = k, m->k_base = k_base, m->t_base = t_base, m->h_last = h_last, m->frac = frac;
            memcpy(m->held, held, sizeof held);
            memcpy((char *)inst->model + from, (const char *)inst->before_step + from, changing);
            m->outputs_valid = 0; /* recomputed from the restored state when asked */
            return refuse(inst,
                          "the step with %s makes output '%s' not finite (%g); the state is kept as it was before the "
                          "step",
                          inputs, VARIABLES[vr].name, value),
                   fmi2Error;
        }
    }
    m->outputs_valid = 1;
    return fmi2OK;
}

/* === model exchange (FMI 2.0 chapter 3) ============================================
 * Kept apart from the co-simulation stepping above. The same discipline: each
 * call is checked against the state (MASK_* of fmi2_states.h), then its
 * arguments; a refusal logs one line and leaves the instance as it was. The
 * model's discrete state changes in fmi2NewDiscreteStates alone
 * (model_event_update); nothing here allocates. */

/* Outputs, and in ME the states and derivatives as variables, for get_values. */
static void refresh_outputs(Instance *inst) {
    if (!inst->m.me) {
        outputs_now(inst); /* co-simulation: from the held inputs between instants */
        return;
    }
    model_me_outputs(inst);
#if MODEL_N_STATES > 0
    model_me_get_states(inst, inst->m.v + VR_FIRST_STATE);
    model_me_derivatives(inst, inst->m.v + VR_FIRST_DERIVATIVE);
#endif
}

/* An array of n values where the model has `expected`: NULL or a wrong length is refused. */
static int check_length(Instance *inst, const void *p, size_t n, size_t expected, const char *call, const char *what) {
    if (n != expected)
        return refuse(inst, "fmi2%s: %lu %s asked for, %s has %lu", call, (unsigned long)n, what, MODEL_NAME,
                      (unsigned long)expected);
    if (n > 0 && !p) return refuse(inst, "fmi2%s: the array of %s is NULL", call, what);
    if (inst->m.stale && !setup(inst)) return 0; /* parameters set in initialisation mode */
    return 1;
}

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ENTER(c, MASK_EnterEventMode, "EnterEventMode");
    inst->m.state = EventMode;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    ENTER(c, MASK_NewDiscreteStates, "NewDiscreteStates");
    NEED_ARRAY(eventInfo, 1, "eventInfo");
    int changed = 0;
    model_event_update(inst, &changed);
    inst->m.outputs_valid = 0;
    double next = model_me_next_time_event(inst);
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = changed ? fmi2True : fmi2False;
    eventInfo->nextEventTimeDefined = isfinite(next) ? fmi2True : fmi2False;
    eventInfo->nextEventTime = isfinite(next) ? next : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ENTER(c, MASK_EnterContinuousTimeMode, "EnterContinuousTimeMode");
    inst->m.state = ContinuousTimeMode;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(c, MASK_CompletedIntegratorStep, "CompletedIntegratorStep");
    NEED_ARRAY(enterEventMode, 1, "enterEventMode");
    NEED_ARRAY(terminateSimulation, 1, "terminateSimulation");
    *enterEventMode = model_me_step_event(inst) ? fmi2True : fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ENTER(c, MASK_SetTime, "SetTime");
    if (!isfinite(time)) return refuse(inst, "fmi2SetTime: time %s is not finite", nonfinite_text(time)), fmi2Error;
    if (!same_bits(time, inst->m.t_me)) inst->m.outputs_valid = 0;
    inst->m.t_me = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    ENTER(c, MASK_SetContinuousStates, "SetContinuousStates");
    if (!check_length(inst, x, nx, MODEL_N_STATES, "SetContinuousStates", "states")) return fmi2Error;
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(x[i]))
            return refuse(inst, "fmi2SetContinuousStates: state %lu = %s is not finite", (unsigned long)i + 1,
                          nonfinite_text(x[i])),
                   fmi2Error;
    if (nx > 0) model_me_set_states(inst, x);
    inst->m.outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    ENTER(c, MASK_GetDerivatives, "GetDerivatives");
    if (!check_length(inst, derivatives, nx, MODEL_N_STATES, "GetDerivatives", "derivatives")) return fmi2Error;
    if (nx == 0) return fmi2OK;
    model_me_derivatives(inst, derivatives);
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(derivatives[i]))
            return refuse(inst, "fmi2GetDerivatives: derivative %lu is %s (states or inputs too large)",
                          (unsigned long)i + 1, nonfinite_text(derivatives[i])),
                   fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    ENTER(c, MASK_GetEventIndicators, "GetEventIndicators");
    if (!check_length(inst, eventIndicators, ni, MODEL_N_INDICATORS, "GetEventIndicators", "event indicators"))
        return fmi2Error;
    if (ni > 0) model_me_event_indicators(inst, eventIndicators);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ENTER(c, MASK_GetContinuousStates, "GetContinuousStates");
    if (!check_length(inst, x, nx, MODEL_N_STATES, "GetContinuousStates", "states")) return fmi2Error;
    if (nx > 0) model_me_get_states(inst, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    ENTER(c, MASK_GetNominals, "GetNominalsOfContinuousStates");
    if (nx != MODEL_N_STATES || (nx > 0 && !x_nominal))
        return refuse(inst, "fmi2GetNominalsOfContinuousStates: %lu nominals asked for, %s has %d states",
                      (unsigned long)nx, MODEL_NAME, MODEL_N_STATES),
               fmi2Error;
    for (size_t i = 0; i < nx; i++) x_nominal[i] = 1.0;
    return fmi2OK;
}
