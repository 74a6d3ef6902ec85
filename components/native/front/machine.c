/* The instance machine both FMI fronts drive: machine.h. */
#include "portable.h"

#include "machine.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* --- what model.h asks of the front ------------------------------------------------------------- */

double *vars(Instance *inst) { return core(inst)->m.v; }
ModelState *state_of(Instance *inst) { return core(inst)->model; }
long long steps_taken(const Instance *inst) { return core(inst)->m.k; }
double start_time_of(const Instance *inst) { return core(inst)->m.start_time; }
double sample_fraction(const Instance *inst) { return core(inst)->m.me ? 0.0 : core(inst)->m.frac; }
Head *head_of(Instance *inst) { return &core(inst)->head; }

/* Discrete: the time of sample instant k + i, start + (k + i) Ts (no accumulated rounding);
 * continuous: now, t_base + (k - k_base) h, as components/model/plant.py keeps it. */
double time_at(const Instance *inst, long long i) {
    const Machine *m = &core(inst)->m;
    if (m->me) return m->t_me;
#if MODEL_DISCRETE
    return m->start_time + (double)(m->k + i) * m->v[VR_Ts];
#else
    (void)i;
    return m->k == m->k_base ? m->t_base : m->t_base + (double)(m->k - m->k_base) * m->h_last;
#endif
}

/* Time now: in co-simulation frac samples after instant k (RdobSlave.time); the time a refusal
 * names. */
double time_now(const Instance *inst) {
#if MODEL_DISCRETE
    const Machine *m = &core(inst)->m;
    if (!m->me) return time_at(inst, 0) + m->frac * m->v[VR_Ts];
#endif
    return time_at(inst, 0);
}

/* --- the instance ------------------------------------------------------------------------------- */

static void set_start_values(Machine *m) {
    for (int i = 0; i < N_VARIABLES; i++) m->v[i] = VARIABLES[i].start;
}

void machine_rest(Instance *inst, double start_time) {
    Machine *m = &core(inst)->m;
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
    rest_extra(inst);
}

/* The Python slave's _remake_core. */
int machine_setup(Instance *inst) {
    Core *c = core(inst);
    machine_rest(inst, c->m.start_time);
    memset(c->model, 0, model_state_size);
    if (!model_setup(inst) || (c->m.me && !model_me_setup(inst))) {
        c->m.stale = 1;
        return 0;
    }
    c->m.stale = 0;
    return 1;
}

void probe_init(Instance *probe, const char *name) {
    Core *c = core(probe);
    snprintf(c->head.name, sizeof c->head.name, "%s", name ? name : "?");
    c->m.state = VERSION.state_instantiated;
    c->m.start_time = 0.0;
    c->m.h_last = NAN;
    set_start_values(&c->m);
}

Instance *instance_new(const Instance *probe, size_t instance_size, int logging_on, const char *call) {
    Instance *inst = (Instance *)calloc(1, instance_size);
    ModelState *model = (ModelState *)calloc(1, model_state_size ? model_state_size : 1);
    ModelState *before_step = (ModelState *)calloc(1, model_state_size ? model_state_size : 1);
    if (!inst || !model || !before_step) {
        free(inst);
        free(model);
        free(before_step);
        return refuse((Instance *)probe, "%s: out of memory", call), NULL;
    }
    memcpy(inst, probe, instance_size);
    Core *c = core(inst);
    c->model = model;
    c->before_step = before_step;
    c->head.logging_on = logging_on;
    for (int j = 0; j < N_CATEGORIES; j++) c->head.categories[j] = 1;
    return inst;
}

void instance_free(Instance *inst) {
    if (!inst) return;
    free(core(inst)->model);
    free(core(inst)->before_step);
    free(inst);
}

void machine_reset(Instance *inst) {
    Core *c = core(inst);
    set_start_values(&c->m);
    machine_rest(inst, 0.0);
    c->m.stale = 1;
    c->m.state = VERSION.state_instantiated;
    memset(c->model, 0, model_state_size);
}

int exit_initialization(Instance *inst, int running) {
    Core *c = core(inst);
    if (c->m.stale && !machine_setup(inst)) return 0;
    c->m.state = running;
    log_message(inst, LOG_ALL, "initialised at t = %g s", time_now(inst));
    return 1;
}

/* --- held inputs and outputs -------------------------------------------------------------------- */

/* The value references of one causality (INPUT: Machine.held's order), in table order: constant
 * tables of variables.h, so that a step checks its one to three outputs, not every variable, and
 * nothing is initialised at run time (two threads may instantiate at once). */
static size_t vrs_of(Causality causality, const size_t **vrs) {
    static const size_t inputs[] = INPUT_VRS, outputs[] = OUTPUT_VRS;
    *vrs = causality == INPUT ? inputs : outputs;
    return causality == INPUT ? N_INPUT_VRS : N_OUTPUT_VRS;
}

/* Exchange the current inputs with those instant k took (Machine.held); twice restores them.
 * Between instants the outputs are instant k's, from its inputs, and the step that leaves it
 * commits instant k with them (RdobSlave._with_held). */
static void swap_held(Machine *m) {
    const size_t *inputs;
    for (size_t i = 0, n = vrs_of(INPUT, &inputs); i < n; i++) {
        double current = m->v[inputs[i]];
        m->v[inputs[i]] = m->held[i];
        m->held[i] = current;
    }
}

/* Co-simulation: model_outputs at the time now, from the held inputs between instants. */
static void outputs_now(Instance *inst) {
    Machine *m = &core(inst)->m;
    if (m->frac > 0.0) {
        swap_held(m);
        model_outputs(inst);
        swap_held(m);
    } else {
        model_outputs(inst);
    }
}

/* Outputs, and in ME the states, derivatives and (FMI 3.0, where they are variables) the event
 * indicators. */
void refresh_outputs(Instance *inst) {
    if (!core(inst)->m.me) {
        outputs_now(inst);
        return;
    }
    model_me_outputs(inst);
#if MODEL_N_STATES > 0
    model_me_get_states(inst, core(inst)->m.v + VR_FIRST_STATE);
    model_me_derivatives(inst, core(inst)->m.v + VR_FIRST_DERIVATIVE);
#endif
#if defined(VR_FIRST_INDICATOR) && MODEL_N_INDICATORS > 0
    model_me_event_indicators(inst, core(inst)->m.v + VR_FIRST_INDICATOR);
#endif
}

/* --- values ------------------------------------------------------------------------------------- */

#ifdef VR_time
#define IS_TIME(vr) ((vr) == VR_time)
#else
#define IS_TIME(vr) 0
#endif
#define ACCESS(vr, name, type, causality, start)                                                                     \
    (unsigned char)(((causality) == INPUT ? 1u << (type) : 0u) | (IS_TIME(vr) ? 0u : (1u << (type)) << READ_SHIFT) | \
                    ((causality) >= OUTPUT ? NEEDS_OUTPUTS : 0u)),
const unsigned char VARIABLE_ACCESS[N_VARIABLES] = {MODEL_VARIABLES(ACCESS)};
#undef ACCESS

int read_values_checked(Instance *inst, const unsigned vr[], size_t nvr, VarType type, const char *call, void *out) {
    Machine *m = &core(inst)->m;
    if (nvr > 0 && m->stale && !machine_setup(inst)) return 0;
    for (size_t i = 0; i < nvr; i++) {
        if (!check_vr(inst, vr[i], type, call)) return 0;
        if (VARIABLES[vr[i]].causality >= OUTPUT && !m->outputs_valid) {
            refresh_outputs(inst);
            m->outputs_valid = 1;
        }
#ifdef VR_time
        double v = vr[i] == VR_time ? time_now(inst) : m->v[vr[i]];
#else
        double v = m->v[vr[i]];
#endif
        if (type == REAL) ((double *)out)[i] = v;
        else if (type == INTEGER) ((int32_t *)out)[i] = (int32_t)v;
        else if (VERSION.boolean_size == 1) ((unsigned char *)out)[i] = v != 0.0;
        else ((int *)out)[i] = v != 0.0;
    }
    return 1;
}

int set_value_checked(Instance *inst, unsigned vr, VarType type, double value, const char *call) {
    Machine *m = &core(inst)->m;
    const Variable *var = settable(inst, vr, type, value, m->state & VERSION.states_parameters, call);
    if (!var) return 0;
#ifdef VR_time
    if (vr == VR_time) return refuse(inst, "%s: 'time' is the independent variable, it cannot be set", call);
#endif
    if (var->causality == LOCAL)
        return refuse(inst, "%s: '%s' is a continuous state or derivative, set the states with %sSetContinuousStates",
                      call, var->name, VERSION.prefix);
    if (var->causality == PARAMETER) {
        m->stale = 1;
    } else {
        if (!isfinite(value)) return refuse(inst, "input '%s' = %s is not finite", var->name, nonfinite_text(value));
        /* an input set to the same bits keeps the outputs, so does any input between instants
         * of a co-simulation: the outputs are then the last instant's */
        if (!same_bits(m->v[vr], value) && (m->me || m->frac == 0.0)) m->outputs_valid = 0;
    }
    m->v[vr] = value;
    return 1;
}

/* --- co-simulation steps ------------------------------------------------------------------------ */

void sample_instants(double frac, double h, double Ts, double *n, double *frac_end) {
    double x = frac + h / Ts;
    *n = floor(x + SAMPLE_TOL);
    double rest = x - *n; /* exact (Sterbenz) */
    *frac_end = rest > SAMPLE_TOL ? rest : 0.0;
}

int step_instants(Instance *inst, double h, int none_allowed, long long *n, double *frac_end) {
    Machine *m = &core(inst)->m;
    if (h == m->step_size && m->frac == 0.0) { /* the 10 kHz path */
        *n = m->step_n;
        *frac_end = m->step_frac;
        return 1;
    }
#if MODEL_DISCRETE
    double Ts = m->v[VR_Ts], r;
    sample_instants(m->frac, h, Ts, &r, frac_end);
    /* a step that ends where it began within SAMPLE_TOL (OMSimulator's last step of ~5e-18 s) is none */
    int none = none_allowed && r == 0.0 && *frac_end == 0.0 && m->frac == 0.0;
    if (!MODEL_ANY_STEP && !none && (*frac_end != 0.0 || !(r >= 1.0)))
        return refuse(inst, "step size %g s is not a positive integer multiple of Ts = %g s", h, Ts);
    if (!(r <= 9.0e15)) return refuse(inst, "step size %g s is more than 9e15 samples of Ts = %g s", h, Ts);
    *n = (long long)r;
#else
    (void)none_allowed;
    *n = 1;
    *frac_end = 0.0;
#endif
    if (m->frac == 0.0) {
        m->step_size = h;
        m->step_n = *n;
        m->step_frac = *frac_end;
    }
    return 1;
}

int advance_step(Instance *inst, long long n, double frac_end, double h) {
    Core *c = core(inst);
    Machine *m = &c->m;
    /* A step whose state overflows (a finite input of 1e308 through a filter) is refused and
     * rolled back, so the instance stays usable: the outputs it would give at the next point
     * are checked, and the state restored if one is not finite. */
    long long k = m->k, k_base = m->k_base;
    double t_base = m->t_base, h_last = m->h_last, frac = m->frac, held[N_INPUTS > 0 ? N_INPUTS : 1];
    memcpy(held, m->held, sizeof held);
    size_t from = model_mutable_offset, changing = model_state_size - from;
    memcpy((char *)c->before_step + from, (const char *)c->model + from, changing);
#if MODEL_DISCRETE
    if (m->frac > 0.0 && n > 0) { /* instant k took its inputs in an earlier step */
        swap_held(m);
        int ok = model_step(inst, 1, h);
        swap_held(m);
        if (!ok) return 0;
        m->k += 1;
        if (n > 1 && !model_step(inst, n - 1, h)) return 0;
        m->k += n - 1;
    } else if (n > 0) {
        if (!model_step(inst, n, h)) return 0;
        m->k += n;
    }
    /* a step that ends between instants contains instant k + n: it takes these inputs */
    if (frac_end > 0.0 && (n > 0 || m->frac == 0.0)) {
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
            if (VARIABLES[i].causality == INPUT) /* a step leaves the inputs as they were */
                used += (size_t)snprintf(inputs + used, sizeof inputs - used, "%s%s = %g", used ? ", " : "",
                                         VARIABLES[i].name, m->v[i]);
        double value = m->v[vr];
        m->k = k, m->k_base = k_base, m->t_base = t_base, m->h_last = h_last, m->frac = frac;
        memcpy(m->held, held, sizeof held);
        memcpy((char *)c->model + from, (const char *)c->before_step + from, changing);
        m->outputs_valid = 0; /* recomputed from the restored state when asked */
        return refuse(inst,
                      "the step with %s makes output '%s' not finite (%g); the state is kept as it was before the step",
                      inputs, VARIABLES[vr].name, value);
    }
    m->outputs_valid = 1;
    return 1;
}

/* --- FMU states --------------------------------------------------------------------------------- */

typedef struct {
    uint32_t magic, version;
    uint64_t size; /* of the whole serialised state */
    char guid[40]; /* MODEL_GUID: a state only fits the FMU it came from */
} StateHeader;

typedef struct {
    StateHeader header;
    Machine m;
    /* followed by VERSION.extra_size bytes of the front's, then model_state_size bytes */
} Snapshot;

size_t snapshot_size(void) { return sizeof(Snapshot) + VERSION.extra_size + model_state_size; }

static char *extra_of(Snapshot *s) { return (char *)(s + 1); }
static char *model_of(Snapshot *s) { return extra_of(s) + VERSION.extra_size; }

static void header_init(StateHeader *h) {
    memset(h, 0, sizeof *h);
    h->magic = VERSION.state_magic;
    h->version = VERSION.state_version;
    h->size = (uint64_t)snapshot_size();
    snprintf(h->guid, sizeof h->guid, "%s", MODEL_GUID);
}

int snapshot_take(Instance *inst, void **state, const char *call) {
    if (!check_array(inst, state, 1, VERSION.state_arg)) return 0;
    Core *c = core(inst);
    Snapshot *s = (Snapshot *)*state;
    if (!s && !(s = (Snapshot *)calloc(1, snapshot_size())))
        return refuse(inst, "%s%s: out of memory", VERSION.prefix, call);
    header_init(&s->header);
    s->m = c->m;
    if (VERSION.extra_size) memcpy(extra_of(s), c->extra, VERSION.extra_size);
    memcpy(model_of(s), c->model, model_state_size);
    *state = s;
    return 1;
}

int snapshot_valid(Instance *inst, const void *state, const char *call) {
    const Snapshot *s = (const Snapshot *)state;
    StateHeader expect;
    header_init(&expect);
    if (!s) return refuse(inst, "%s%s: FMU state is NULL", VERSION.prefix, call);
    if (s->header.magic != expect.magic || s->header.version != expect.version)
        return refuse(inst, "%s%s: not an rdob-cosim %s (version %u)", VERSION.prefix, call, VERSION.state_kind,
                      (unsigned)VERSION.state_version);
    if (s->header.size != expect.size || memcmp(s->header.guid, expect.guid, sizeof expect.guid))
        return refuse(inst, "%s%s: the FMU state is of another FMU (%s %.38s, size %lu)", VERSION.prefix, call,
                      VERSION.token_name, s->header.guid, (unsigned long)s->header.size);
    return 1;
}

const Machine *snapshot_machine(const void *state) { return &((const Snapshot *)state)->m; }
const void *snapshot_extra(const void *state) { return extra_of((Snapshot *)state); }

int snapshot_set(Instance *inst, const void *state, const char *call) {
    if (!snapshot_valid(inst, state, call) || !state_fits(inst, snapshot_machine(state), snapshot_extra(state)))
        return 0;
    Core *c = core(inst);
    Snapshot *s = (Snapshot *)state;
    c->m = s->m;
    if (VERSION.extra_size) memcpy(c->extra, extra_of(s), VERSION.extra_size);
    memcpy(c->model, model_of(s), model_state_size);
    return 1;
}

int snapshot_measure(Instance *inst, const void *state, size_t *size, const char *call) {
    if (!check_array(inst, size, 1, "size") || !snapshot_valid(inst, state, call)) return 0;
    *size = snapshot_size();
    return 1;
}

int snapshot_free(void **state) {
    if (state) {
        free(*state);
        *state = NULL;
    }
    return 1;
}

int snapshot_serialize(Instance *inst, const void *state, void *bytes, size_t size, const char *call) {
    if (!check_array(inst, bytes, size, "serializedState") || !snapshot_valid(inst, state, call)) return 0;
    if (size < snapshot_size())
        return refuse(inst, "%s%s: buffer of %lu bytes, the state needs %lu", VERSION.prefix, call, (unsigned long)size,
                      (unsigned long)snapshot_size());
    memcpy(bytes, state, snapshot_size());
    return 1;
}

int snapshot_read(Instance *inst, const void *bytes, size_t size, void **state, const char *call) {
    if (!check_array(inst, bytes, 1, "serializedState") || !check_array(inst, state, 1, VERSION.state_arg)) return 0;
    if (size != snapshot_size())
        return refuse(inst, "%s%s: %lu bytes, a %s state has %lu", VERSION.prefix, call, (unsigned long)size,
                      MODEL_NAME, (unsigned long)snapshot_size());
    Snapshot copy; /* header and machine only: check them before allocating */
    memcpy(&copy, bytes, sizeof copy);
    if (!snapshot_valid(inst, &copy, call)) return 0;
    if (!(copy.m.state & VERSION.states_live))
        return refuse(inst, "%s%s: invalid machine state %d", VERSION.prefix, call, copy.m.state);
    if (!(copy.m.frac >= 0.0 && copy.m.frac < 1.0 && (MODEL_ANY_STEP || copy.m.frac == 0.0)))
        return refuse(inst, "%s%s: invalid time within the sample (%g samples)", VERSION.prefix, call, copy.m.frac);
    Snapshot *s = (Snapshot *)calloc(1, snapshot_size());
    if (!s) return refuse(inst, "%s%s: out of memory", VERSION.prefix, call);
    memcpy(s, bytes, snapshot_size());
    *state = s;
    return 1;
}

/* --- model exchange ----------------------------------------------------------------------------- */

/* An array of n values where the model has `expected`: NULL or a wrong length is refused; then
 * the model is set up if a parameter changed (in initialisation mode). */
static int check_length(Instance *inst, const void *p, size_t n, size_t expected, const char *call, const char *what) {
    if (n != expected)
        return refuse(inst, "%s%s: %lu %s asked for, %s has %lu", VERSION.prefix, call, (unsigned long)n, what,
                      MODEL_NAME, (unsigned long)expected);
    if (n > 0 && !p) return refuse(inst, "%s%s: the array of %s is NULL", VERSION.prefix, call, what);
    if (core(inst)->m.stale && !machine_setup(inst)) return 0;
    return 1;
}

int me_set_time(Instance *inst, double time, const char *call) {
    Machine *m = &core(inst)->m;
    if (!isfinite(time)) return refuse(inst, "%s%s: time %s is not finite", VERSION.prefix, call, nonfinite_text(time));
    if (!same_bits(time, m->t_me)) m->outputs_valid = 0;
    m->t_me = time;
    return 1;
}

int me_array(Instance *inst, MeArray what, double x[], size_t n, const char *call) {
    static const char *const names[] = {"states", "states", "derivatives", "event indicators", "nominals"};
    if (!check_length(inst, x, n, what == ME_INDICATORS ? MODEL_N_INDICATORS : MODEL_N_STATES, call, names[what]))
        return 0;
    switch (what) {
    case ME_NOMINALS: /* of the parameters as set: those of the model description at their defaults */
        if (n > 0) model_me_nominals(inst, x);
        return 1;
    case ME_SET_STATES:
        for (size_t i = 0; i < n; i++)
            if (!isfinite(x[i]))
                return refuse(inst, "%s%s: state %lu = %s is not finite", VERSION.prefix, call, (unsigned long)i + 1,
                              nonfinite_text(x[i]));
        if (n > 0) model_me_set_states(inst, x);
        core(inst)->m.outputs_valid = 0;
        return 1;
    case ME_GET_STATES:
        if (n > 0) model_me_get_states(inst, x);
        return 1;
    case ME_INDICATORS:
        if (n > 0) model_me_event_indicators(inst, x);
        return 1;
    default: /* the derivatives: not finite is refused */
        if (n > 0) model_me_derivatives(inst, x);
        for (size_t i = 0; i < n; i++)
            if (!isfinite(x[i]))
                return refuse(inst, "%s%s: derivative %lu is %s (states or inputs too large)", VERSION.prefix, call,
                              (unsigned long)i + 1, nonfinite_text(x[i]));
        return 1;
    }
}

/* A derivative of a continuous state, or a Real output: what a directional derivative is of. */
static int is_unknown(unsigned vr) {
    if (vr >= VR_FIRST_DERIVATIVE && vr < VR_FIRST_DERIVATIVE + MODEL_N_STATES) return 1;
    return vr < N_VARIABLES && VARIABLES[vr].causality == OUTPUT && VARIABLES[vr].type == REAL;
}

/* A continuous state or an input: what a directional derivative is taken along. */
static int is_known(unsigned vr) {
    if (vr >= VR_FIRST_STATE && vr < VR_FIRST_STATE + MODEL_N_STATES) return 1;
    return vr < N_VARIABLES && VARIABLES[vr].causality == INPUT;
}

int me_directional(Instance *inst, const unsigned unknowns[], size_t n_unknowns, const unsigned knowns[],
                   size_t n_knowns, const double seed[], double sensitivity[], const char *call) {
    double s[N_VARIABLES], d[N_VARIABLES]; /* seeds and sensitivities by value reference */
    if (!core(inst)->m.me)
        return refuse(inst,
                      "%s%s: directional derivatives are those of model exchange, this instance runs co-simulation",
                      VERSION.prefix, call);
    if (!check_array(inst, unknowns, n_unknowns, "unknowns") || !check_array(inst, knowns, n_knowns, "knowns") ||
        !check_array(inst, seed, n_knowns, "seed") || !check_array(inst, sensitivity, n_unknowns, "sensitivity"))
        return 0;
    for (size_t i = 0; i < n_unknowns; i++)
        if (!is_unknown(unknowns[i]))
            return refuse(inst, "%s%s: value reference %u is not a state derivative or a Real output of %s",
                          VERSION.prefix, call, unknowns[i], MODEL_NAME);
    memset(s, 0, sizeof s);
    for (size_t i = 0; i < n_knowns; i++) {
        if (!is_known(knowns[i]))
            return refuse(inst, "%s%s: value reference %u is not a continuous state or an input of %s", VERSION.prefix,
                          call, knowns[i], MODEL_NAME);
        if (!isfinite(seed[i]))
            return refuse(inst, "%s%s: seed %lu = %s is not finite", VERSION.prefix, call, (unsigned long)i + 1,
                          nonfinite_text(seed[i]));
        s[knowns[i]] += seed[i];
    }
    if (core(inst)->m.stale && !machine_setup(inst)) return 0;
    memset(d, 0, sizeof d);
    model_me_directional(inst, s, d);
    for (size_t j = 0; j < n_unknowns; j++) sensitivity[j] = d[unknowns[j]];
    return 1;
}
