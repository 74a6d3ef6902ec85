/* The compiled Model Exchange loop of rdob-cosim: orchestrator/cosim/me_master.py's
 * MeSimulation (the grid loop, the intervals between events, the fixed-order DOP853,
 * the root finding and the event iteration) over the FMUs' fmi2 ME functions.
 *
 * Python initialises the FMUs and plans (orchestrator/cosim/me_executor.py builds the
 * tables, the tableau comes from orchestrator/cosim/dop853_tableau.py); this loop
 * repeats me_master's operations one for one, in their order and with their
 * rounding, so both give the same bits: every stage sum is added term by term
 * in the order of the stages with zero coefficients skipped (me_master._combination),
 * np.maximum propagates NaN, Python's min/max keep their first argument on a tie
 * or a NaN, the error norm's sums are exactly rounded (fsum, a port of CPython's
 * math.fsum) and no product is fused into a sum (the pragmas below and the build's
 * -ffp-contract=off). No BLAS, and no libm but the correctly rounded sqrt,
 * nextafter, rint and fabs.
 *
 * It returns to Python at the end of a range of communication points (a chunk),
 * at a runaway, or at a failure: a failed FMI call (the instance, the function,
 * its status and the instance's message count before the call, so Python words
 * the error as me_master does), an FMU asking to terminate, an event iteration
 * without a fixed point, a step size below 10 ulp, or an overflow inside fsum.
 */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

#include "step_executor.c"

#include <setjmp.h>
#include <stdlib.h>

typedef struct {
    int new_discrete_states_needed, terminate_simulation, nominals_changed, values_changed;
    int next_event_time_defined;
    double next_event_time;
} EventInfo; /* fmi2EventInfo */

typedef int (*SetTimeFn)(void *, double);
typedef int (*SetStatesFn)(void *, const double *, size_t);
typedef int (*GetArrayFn)(void *, double *, size_t);
typedef int (*ModeFn)(void *);
typedef int (*NewDiscreteStatesFn)(void *, EventInfo *);
typedef int (*CompletedFn)(void *, int, int *, int *);
typedef int (*GetStateFn)(void *, void **);
typedef int (*SetStateFn)(void *, void *);

/* The fmi2 functions of an instance, in me_executor.py's FUNCTIONS order. */
enum {
    SET_TIME,
    SET_STATES,
    GET_DERIVATIVES,
    GET_INDICATORS,
    GET_STATES,
    ENTER_EVENT_MODE,
    NEW_DISCRETE_STATES,
    ENTER_CONTINUOUS_TIME_MODE,
    COMPLETED_INTEGRATOR_STEP,
    GET_FMU_STATE,
    SET_FMU_STATE,
    FREE_FMU_STATE,
    N_FUNCTIONS
};
/* Return codes beyond step_executor.c's DONE and DIVERGED. */
enum { STAGE_FAILED = 2, FMI_FAILED, TERMINATE, UNSETTLED, STEP_TOO_SMALL, FSUM_OVERFLOW, OUT_OF_MEMORY };

#define ROOT_TOL 1e-14
#define SAME_TIME 1e-9
#define MAX_PASSES 50
#define SAFETY 0.9
#define MIN_FACTOR 0.2
#define MAX_FACTOR 10.0
#define STAGES 12
#define STAGES_EXTENDED 16
#define DENSE_ROWS 4
#define FSUM_PARTIALS 128 /* nonoverlapping partials of doubles: at most ~40 */

typedef struct {
    void *component;
    void *f[N_FUNCTIONS];
    int nx, nz;
    const volatile long long *logged; /* the instance's message count (MeInstance._log) */
} MeFmu;

typedef struct {
    Plan plan; /* the connections (stages), the signals, the runaway bound, the step, n */
    int n_inputs;
    const Stage *inputs; /* every input set: the event iteration's passes */
    int n_fmus;
    const MeFmu *fmus;
    int nx, nz;
    double rtol, atol;
    const double *A, *B, *C, *E3, *E5, *D; /* 16x16, 12, 16, 13, 13, 4x16 */
    /* the state carried from chunk to chunk (MeSimulation's time, x, next_event, _h, events) */
    double time, next_event, h_last;
    long long events;
    double *x;
    /* a failure: which instance, function and status; the message count before the call; the time */
    int fmu, function, status;
    long long before;
    double t;
} MePlan;

/* DOP853's state (me_master.Dop853) and the work arrays of one run. */
typedef struct {
    MePlan *p;
    jmp_buf fail;
    int code;
    double t, t_bound, h_abs, h, t_old, step_size;
    int running, failed;
    double *y, *y_new, *y_old, *f, *K, *arg, *sum, *scale, *F, *dense, *z_old, *z_new, *sig_before;
    EventInfo *infos;
    void **saved;
    void *block;
} Run;

static void fail(Run *r, int code) {
    r->code = code;
    longjmp(r->fail, 1);
}

static void fmi_failed(Run *r, int i, int function, int status, long long before) {
    r->p->fmu = i, r->p->function = function, r->p->status = status, r->p->before = before;
    fail(r, FMI_FAILED);
}

/* One checked fmi2 call of instance i (me_master: Instance.call, FMICallException above fmi2Warning). */
#define CALL(r, i, function, expression)                                          \
    do {                                                                          \
        long long before_ = *(r)->p->fmus[i].logged;                              \
        int status_ = (expression);                                               \
        if (status_ > FMI2_WARNING) fmi_failed(r, i, function, status_, before_); \
    } while (0)

#define FN(type, fmu, function) ((type)(fmu)->f[function])

/* Python's min(a, b) and max(a, b): a unless b is strictly smaller (larger). */
static double py_min(double a, double b) { return b < a ? b : a; }
static double py_max(double a, double b) { return b > a ? b : a; }
/* np.maximum: NaN if either is NaN. */
static double np_maximum(double a, double b) {
    if (a != a || b != b) return a != a ? a : b;
    return a >= b ? a : b;
}

static void stages(Run *r, const Stage *s, int n, int base) {
    for (int j = 0; j < n; j++) {
        if (s[j].kind >= JUNCTION) {
            junction(&s[j], r->p->plan.sig);
        } else if (exchange(&s[j], r->p->plan.sig, 0) > FMI2_WARNING) {
            r->p->fmu = base + j;
            fail(r, STAGE_FAILED);
        }
    }
}

/* me_master.MeSimulation._at: time and states into every FMU, then the connections. */
static void at(Run *r, double t, const double *x) {
    MePlan *p = r->p;
    int offset = 0;
    for (int i = 0; i < p->n_fmus; i++) {
        const MeFmu *m = &p->fmus[i];
        CALL(r, i, SET_TIME, FN(SetTimeFn, m, SET_TIME)(m->component, t));
        if (m->nx) CALL(r, i, SET_STATES, FN(SetStatesFn, m, SET_STATES)(m->component, x + offset, (size_t)m->nx));
        offset += m->nx;
    }
    stages(r, p->plan.stages, p->plan.n_stages, 0);
}

static void get_all(Run *r, int function, double *into, int by_states) {
    MePlan *p = r->p;
    int offset = 0;
    for (int i = 0; i < p->n_fmus; i++) {
        const MeFmu *m = &p->fmus[i];
        int n = by_states ? m->nx : m->nz;
        if (n) CALL(r, i, function, FN(GetArrayFn, m, function)(m->component, into + offset, (size_t)n));
        offset += n;
    }
}

static void rhs(Run *r, double t, const double *x, double *dx) {
    at(r, t, x);
    get_all(r, GET_DERIVATIVES, dx, 1);
}

static void indicators(Run *r, double t, const double *x, double *z) {
    at(r, t, x);
    get_all(r, GET_INDICATORS, z, 0);
}

/* me_master._combination: sum_j c_j K_j over the first n stages, term by term, zeros skipped. */
static void combination(const Run *r, const double *c, int n, const double *K, double *out) {
    int nx = r->p->nx, first = 1;
    for (int j = 0; j < n; j++) {
        if (c[j] == 0.0) continue;
        const double *k = K + (size_t)j * nx;
        if (first)
            for (int i = 0; i < nx; i++) out[i] = c[j] * k[i];
        else
            for (int i = 0; i < nx; i++) out[i] += c[j] * k[i];
        first = 0;
    }
    if (first)
        for (int i = 0; i < nx; i++) out[i] = 0.0;
}

/* Python's math.fsum of the squares of v (CPython's msum: exactly rounded). */
static double fsum_squares(Run *r, const double *v, int count) {
    double partials[FSUM_PARTIALS], special_sum = 0.0, inf_sum = 0.0, hi, yr, lo = 0.0;
    int n = 0;
    for (int k = 0; k < count; k++) {
        double x = v[k] * v[k], xsave = x;
        int i = 0;
        for (int j = 0; j < n; j++) {
            double y = partials[j];
            if (fabs(x) < fabs(y)) {
                double t = x;
                x = y, y = t;
            }
            hi = x + y;
            yr = hi - x;
            lo = y - yr;
            if (lo != 0.0) partials[i++] = lo;
            x = hi;
        }
        n = i;
        if (x != 0.0) {
            if (!isfinite(x)) {
                if (isfinite(xsave)) fail(r, FSUM_OVERFLOW);
                if (isinf(xsave)) inf_sum += xsave;
                special_sum += xsave;
                n = 0;
            } else {
                partials[n++] = x;
            }
        }
    }
    if (special_sum != 0.0) return special_sum; /* squares: never -inf + inf */
    hi = 0.0;
    if (n > 0) {
        hi = partials[--n];
        while (n > 0) {
            double x = hi, y = partials[--n];
            hi = x + y;
            yr = hi - x;
            lo = y - yr;
            if (lo != 0.0) break;
        }
        if (n > 0 && ((lo < 0.0 && partials[n - 1] < 0.0) || (lo > 0.0 && partials[n - 1] > 0.0))) {
            double y = lo * 2.0, x = hi + y;
            yr = x - hi;
            if (y == yr) hi = x;
        }
    }
    return hi;
}

static double eighth_root(double v) { return sqrt(sqrt(sqrt(v))); }

/* Dop853._error_norm over the 13 stages in K (the last: the end point's derivative). */
static double error_norm(Run *r, double h) {
    int nx = r->p->nx;
    combination(r, r->p->E5, STAGES + 1, r->K, r->sum);
    for (int i = 0; i < nx; i++) r->sum[i] = r->sum[i] / r->scale[i];
    double e5 = fsum_squares(r, r->sum, nx);
    combination(r, r->p->E3, STAGES + 1, r->K, r->sum);
    for (int i = 0; i < nx; i++) r->sum[i] = r->sum[i] / r->scale[i];
    double e3 = fsum_squares(r, r->sum, nx);
    if (e5 == 0.0 && e3 == 0.0) return 0.0;
    return fabs(h) * e5 / sqrt((e5 + 0.01 * e3) * (double)nx);
}

/* Dop853.__init__ from (t0, y0 = the MePlan's x) towards t_bound. */
static void dop853_start(Run *r, double t0, double t_bound, double first_step) {
    int nx = r->p->nx;
    r->t = t0, r->t_bound = t_bound, r->h_abs = first_step;
    memcpy(r->y, r->p->x, sizeof(double) * (size_t)nx);
    rhs(r, r->t, r->y, r->f);
    r->running = r->t < r->t_bound, r->failed = 0;
}

/* Dop853.step: one accepted step (failed if the step size fell below 10 ulp of t). */
static void dop853_step(Run *r) {
    const MePlan *p = r->p;
    int nx = p->nx;
    double t = r->t, min_step = 10.0 * (nextafter(t, INFINITY) - t);
    double h_abs = py_max(r->h_abs, min_step), h, t_new;
    int rejected = 0;
    double *K = r->K, *k12 = K + (size_t)STAGES * nx;
    for (;;) {
        if (h_abs < min_step) {
            r->running = 0, r->failed = 1;
            return;
        }
        t_new = py_min(t + h_abs, r->t_bound);
        h = h_abs = t_new - t;
        memcpy(K, r->f, sizeof(double) * (size_t)nx);
        for (int s = 1; s < STAGES; s++) {
            combination(r, p->A + s * STAGES_EXTENDED, s, K, r->sum);
            for (int i = 0; i < nx; i++) r->arg[i] = r->y[i] + r->sum[i] * h;
            rhs(r, t + p->C[s] * h, r->arg, K + (size_t)s * nx);
        }
        combination(r, p->B, STAGES, K, r->sum);
        for (int i = 0; i < nx; i++) r->y_new[i] = r->y[i] + h * r->sum[i];
        rhs(r, t_new, r->y_new, k12);
        for (int i = 0; i < nx; i++) r->scale[i] = p->atol + np_maximum(fabs(r->y[i]), fabs(r->y_new[i])) * p->rtol;
        double error = error_norm(r, h);
        if (error < 1.0) {
            double factor = error == 0.0 ? MAX_FACTOR : py_min(MAX_FACTOR, SAFETY / eighth_root(error));
            h_abs *= rejected ? py_min(1.0, factor) : factor;
            break;
        }
        h_abs *= py_max(MIN_FACTOR, SAFETY / eighth_root(error));
        rejected = 1;
    }
    double *old = r->y_old;
    r->t_old = t, r->y_old = r->y, r->h = h;
    r->t = t_new, r->y = r->y_new, r->y_new = old;
    memcpy(r->f, k12, sizeof(double) * (size_t)nx);
    r->h_abs = h_abs, r->step_size = h;
    if (t_new >= r->t_bound) r->running = 0;
}

/* Dop853.dense_output: the three extra stages and the interpolant's seven rows F. */
static void dop853_dense(Run *r) {
    const MePlan *p = r->p;
    int nx = p->nx;
    double h = r->h, *K = r->K, *F = r->F;
    for (int s = STAGES + 1; s < STAGES_EXTENDED; s++) {
        combination(r, p->A + s * STAGES_EXTENDED, s, K, r->sum);
        for (int i = 0; i < nx; i++) r->arg[i] = r->y_old[i] + r->sum[i] * h;
        rhs(r, r->t_old + p->C[s] * h, r->arg, K + (size_t)s * nx);
    }
    for (int i = 0; i < nx; i++) {
        double delta = r->y[i] - r->y_old[i];
        F[i] = delta;
        F[nx + i] = h * K[i] - delta;
        F[2 * nx + i] = 2.0 * delta - h * (r->f[i] + K[i]);
    }
    for (int d = 0; d < DENSE_ROWS; d++) {
        double *row = F + (size_t)(3 + d) * nx;
        combination(r, p->D + d * STAGES_EXTENDED, STAGES_EXTENDED, K, row);
        for (int i = 0; i < nx; i++) row[i] = h * row[i];
    }
}

/* The interpolant at t into r->dense (Dop853.dense_output's ``at``). */
static void dense_at(Run *r, double t) {
    int nx = r->p->nx;
    double x = (t - r->t_old) / r->h;
    for (int i = 0; i < nx; i++) {
        double y = 0.0;
        for (int k = 0; k < 3 + DENSE_ROWS; k++)
            y = (y + r->F[(size_t)(3 + DENSE_ROWS - 1 - k) * nx + i]) * (k % 2 == 0 ? x : 1.0 - x);
        r->dense[i] = y + r->y_old[i];
    }
}

/* me_master._crossed: some indicator left its strict sign. */
static int crossed(int nz, const double *z_old, const double *z_new) {
    for (int i = 0; i < nz; i++)
        if ((z_old[i] > 0.0 && z_new[i] <= 0.0) || (z_old[i] < 0.0 && z_new[i] >= 0.0)) return 1;
    return 0;
}

/* me_master._completed: fmi2CompletedIntegratorStep on every FMU; 1 if one asks for an event. */
static int completed(Run *r) {
    int any = 0;
    for (int i = 0; i < r->p->n_fmus; i++) {
        const MeFmu *m = &r->p->fmus[i];
        int enter = 0, terminate = 0;
        CALL(r, i, COMPLETED_INTEGRATOR_STEP,
             FN(CompletedFn, m, COMPLETED_INTEGRATOR_STEP)(m->component, 1, &enter, &terminate));
        any |= enter != 0;
    }
    return any;
}

/* me_master._root: bisection on the dense output, the first time found past the earliest sign change. */
static double root(Run *r, double a, double b) {
    while (b - a > ROOT_TOL) {
        double m = 0.5 * (a + b);
        dense_at(r, m);
        indicators(r, m, r->dense, r->z_new);
        if (crossed(r->p->nz, r->z_old, r->z_new)) b = m;
        else a = m;
    }
    return b;
}

/* me_master._interval: DOP853 from p->time towards target; p->x becomes the states where it
 * stopped; returns that time, and *event: 1 past a root or at a step event asked by an FMU. */
static double interval(Run *r, double target, int *event) {
    MePlan *p = r->p;
    int nx = p->nx;
    double t0 = p->time;
    if (!nx) {
        at(r, target, p->x);
        *event = completed(r);
        return target;
    }
    dop853_start(r, t0, target, py_min(p->h_last, target - t0));
    indicators(r, t0, p->x, r->z_old);
    while (r->running) {
        dop853_step(r);
        if (r->failed) {
            p->t = r->t;
            fail(r, STEP_TOO_SMALL);
        }
        if (r->running) p->h_last = py_max(r->step_size, 1e-15);
        indicators(r, r->t, r->y, r->z_new);
        if (crossed(p->nz, r->z_old, r->z_new)) {
            dop853_dense(r);
            double t_root = root(r, r->t_old, r->t);
            dense_at(r, t_root);
            memcpy(p->x, r->dense, sizeof(double) * (size_t)nx);
            *event = 1;
            return t_root;
        }
        if (completed(r)) {
            memcpy(p->x, r->y, sizeof(double) * (size_t)nx);
            *event = 1;
            return r->t;
        }
        double *swap = r->z_old;
        r->z_old = r->z_new, r->z_new = swap;
    }
    memcpy(p->x, r->y, sizeof(double) * (size_t)nx);
    *event = 0;
    return r->t;
}

static int same(const double *a, const double *b, int n) {
    for (int i = 0; i < n; i++)
        if (!(a[i] == b[i] || (a[i] != a[i] && b[i] != b[i]))) return 0;
    return 1;
}

/* me_master._new_discrete_states: one pass of the event iteration. */
static void new_discrete_states(Run *r) {
    MePlan *p = r->p;
    stages(r, p->inputs, p->n_inputs, p->plan.n_stages);
    for (int i = 0; i < p->n_fmus; i++) {
        const MeFmu *m = &p->fmus[i];
        CALL(r, i, NEW_DISCRETE_STATES, FN(NewDiscreteStatesFn, m, NEW_DISCRETE_STATES)(m->component, &r->infos[i]));
    }
    for (int i = 0; i < p->n_fmus; i++)
        if (r->infos[i].terminate_simulation) {
            p->fmu = i;
            fail(r, TERMINATE);
        }
    stages(r, p->plan.stages, p->plan.n_stages, 0);
}

static void free_states(Run *r) {
    for (int i = 0; i < r->p->n_fmus; i++)
        if (r->saved[i]) {
            const MeFmu *m = &r->p->fmus[i];
            FN(GetStateFn, m, FREE_FMU_STATE)(m->component, &r->saved[i]);
            r->saved[i] = NULL;
        }
}

/* me_master._event_iteration: restore-and-repeat passes to a fixed point of the connections. */
static void event_iteration(Run *r) {
    MePlan *p = r->p;
    int n_sig = p->plan.n_sig, settled = 0;
    for (int i = 0; i < p->n_fmus; i++) {
        const MeFmu *m = &p->fmus[i];
        CALL(r, i, GET_FMU_STATE, FN(GetStateFn, m, GET_FMU_STATE)(m->component, &r->saved[i]));
    }
    for (int pass = 0; pass < MAX_PASSES && !settled; pass++) {
        memcpy(r->sig_before, p->plan.sig, sizeof(double) * (size_t)n_sig);
        for (int i = 0; i < p->n_fmus; i++) {
            const MeFmu *m = &p->fmus[i];
            CALL(r, i, SET_FMU_STATE, FN(SetStateFn, m, SET_FMU_STATE)(m->component, r->saved[i]));
        }
        new_discrete_states(r);
        settled = same(p->plan.sig, r->sig_before, n_sig);
    }
    free_states(r);
    if (!settled) {
        p->t = p->time;
        fail(r, UNSETTLED);
    }
    for (;;) {
        int again = 0;
        for (int i = 0; i < p->n_fmus; i++) again |= r->infos[i].new_discrete_states_needed != 0;
        if (!again) break;
        new_discrete_states(r);
    }
    double next = INFINITY;
    int found = 0;
    for (int i = 0; i < p->n_fmus; i++)
        if (r->infos[i].next_event_time_defined) {
            double v = r->infos[i].next_event_time;
            next = found ? py_min(next, v) : v;
            found = 1;
        }
    p->next_event = next;
}

static void each_mode(Run *r, int function) {
    for (int i = 0; i < r->p->n_fmus; i++) {
        const MeFmu *m = &r->p->fmus[i];
        CALL(r, i, function, FN(ModeFn, m, function)(m->component));
    }
}

/* me_master._event: event mode, the iteration, continuous-time mode; p->x the states after. */
static void event(Run *r, double t) {
    MePlan *p = r->p;
    p->time = t;
    at(r, t, p->x);
    each_mode(r, ENTER_EVENT_MODE);
    p->events++;
    event_iteration(r);
    each_mode(r, ENTER_CONTINUOUS_TIME_MODE);
    get_all(r, GET_STATES, p->x, 1);
}

/* MeSimulation._communicate: the events due at grid time t, else the connections at t. */
static void communicate(Run *r, double t) {
    MePlan *p = r->p;
    if (fabs(p->next_event - t) <= SAME_TIME * p->plan.h && t > 0.0) event(r, t);
    else if (t > 0.0) at(r, t, p->x);
}

/* MeSimulation._advance: from grid time t to the next, intervals between events. */
static void advance(Run *r, double t) {
    MePlan *p = r->p;
    double step = p->plan.h, end = (rint(t / step) + 1.0) * step;
    while (p->time < end) {
        double target = p->next_event < end - SAME_TIME * step ? p->next_event : end;
        int stopped_by_event;
        double t_stop = interval(r, target, &stopped_by_event);
        if (t_stop < end) {
            event(r, t_stop);
        } else {
            p->time = end;
            if (stopped_by_event && fabs(p->next_event - end) > SAME_TIME * step) p->next_event = end;
        }
    }
}

static int allocate(Run *r) {
    const MePlan *p = r->p;
    size_t nx = (size_t)p->nx, nz = (size_t)p->nz;
    size_t doubles = nx * (9 + STAGES_EXTENDED + 3 + DENSE_ROWS) + 2 * nz + (size_t)p->plan.n_sig + 1;
    size_t bytes = doubles * sizeof(double) + (size_t)p->n_fmus * (sizeof(EventInfo) + sizeof(void *));
    r->block = calloc(1, bytes);
    if (!r->block) return 0;
    double *w = (double *)r->block;
    r->y = w, w += nx;
    r->y_new = w, w += nx;
    r->y_old = w, w += nx;
    r->f = w, w += nx;
    r->arg = w, w += nx;
    r->sum = w, w += nx;
    r->scale = w, w += nx;
    r->dense = w, w += nx;
    w += nx; /* spare: keeps the count above in step with the arrays */
    r->K = w, w += nx * STAGES_EXTENDED;
    r->F = w, w += nx * (3 + DENSE_ROWS);
    r->z_old = w, w += nz;
    r->z_new = w, w += nz;
    r->sig_before = w, w += (size_t)p->plan.n_sig + 1;
    r->infos = (EventInfo *)w;
    r->saved = (void **)(r->infos + p->n_fmus);
    return 1;
}

/* Communication points k0 .. k1-1 (as step_executor.c's rdob_execute): returns the rows
 * written to ``rows``; *code says why it returned (DONE, DIVERGED at the last row, or a
 * failure, its details in the MePlan; the rows before it are written, as the Python loop
 * commits them). */
long long rdob_me_execute(MePlan *p, long long k0, long long k1, double *rows, int *code) {
    Run *r = calloc(1, sizeof(Run));
    volatile long long written = 0;
    if (!r || (r->p = p, !allocate(r))) {
        free(r);
        *code = OUT_OF_MEMORY;
        return 0;
    }
    if (setjmp(r->fail)) {
        free_states(r);
        *code = r->code;
    } else {
        *code = DONE;
        for (long long k = k0; k < k1; k++) {
            double t = (double)k * p->plan.h;
            communicate(r, t);
            memcpy(rows + (k - k0) * p->plan.n_sig, p->plan.sig, sizeof(double) * (size_t)p->plan.n_sig);
            written = k - k0 + 1;
            if (runaway(&p->plan)) {
                *code = DIVERGED;
                break;
            }
            if (k + 1 < p->plan.n) advance(r, t);
        }
    }
    free(r->block);
    free(r);
    return written;
}
