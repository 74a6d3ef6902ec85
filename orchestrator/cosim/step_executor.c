/* The compiled step executor of rdob-cosim: runs a master's StepPlan
 * (orchestrator/cosim/plan.py) for a range of communication points.
 *
 * Python plans (orchestrator/cosim/executor.py turns a StepPlan into the tables
 * below); this loop only executes, in the Python loop's order and with its
 * arithmetic (total = 0.0; total += sign * input, in term order; t = k * h;
 * compiled with -ffp-contract=off), so that both give the same bits. It
 * calls the FMUs' fmi2 functions through their addresses, keeps the
 * signals in one flat double array, writes each sample's signals into a
 * row of the caller's buffer and checks for a runaway. It returns to
 * Python at the end of the range (a chunk: Python then commits rows and
 * reports progress), at a runaway, or at an FMI call that fails.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef int (*GetRealFn)(void *, const unsigned *, size_t, double *);
typedef int (*GetIntegerFn)(void *, const unsigned *, size_t, int *);
typedef int (*SetRealFn)(void *, const unsigned *, size_t, const double *);
typedef int (*DoStepFn)(void *, double, double, int);

enum { SET_REAL, GET_REAL, GET_INTEGER, JUNCTION, HELD_JUNCTION };
enum { DONE, DIVERGED, EXCHANGE_FAILED, DO_STEP_FAILED };
enum { SKIP_CALLS = 1, SKIP_RECORD = 2 }; /* benchmark only: what one step costs without them */

#define FMI2_WARNING 1

/* One stage: an Exchange (fmi2SetReal/GetReal/GetInteger of one instance) or a Junction. */
typedef struct {
    int kind;
    int n;          /* exchange: (index, slot) pairs; junction: terms */
    void *function; /* exchange: the FMU's fmi2 function */
    void *component;
    const unsigned *vrs;
    size_t count;
    void *values;       /* exchange: the c_double / c_int array of the call */
    const int *index;   /* exchange: index in values of each pair */
    const int *slot;    /* exchange: signal slot of each pair; junction: input slot of each term */
    const double *sign; /* junction: sign of each term */
    int n_out;
    const int *out; /* junction: output slots */
    double *last;   /* held junction: the inputs as of the previous step, by slot */
} Stage;

typedef struct {
    int n_stages;
    const Stage *stages;
    int n_steps;
    void *const *do_step; /* fmi2DoStep of each instance */
    void *const *component;
    int n_sig;
    double *sig;
    int n_volts;
    const int *volts; /* slots declared in V */
    double bound;
    double h;
    long long n; /* communication points of the whole run */
    int flags;
    const double *limit; /* by slot: bound for a volt slot, infinity for the others (rdob_execute's test) */
} Plan;

static int exchange(const Stage *s, double *sig, int flags) {
    int status = 0;
    if (s->kind == SET_REAL) {
        double *v = (double *)s->values;
        for (int i = 0; i < s->n; i++) v[s->index[i]] = sig[s->slot[i]];
        if (!(flags & SKIP_CALLS)) status = ((SetRealFn)s->function)(s->component, s->vrs, s->count, v);
    } else if (s->kind == GET_REAL) {
        double *v = (double *)s->values;
        if (!(flags & SKIP_CALLS)) status = ((GetRealFn)s->function)(s->component, s->vrs, s->count, v);
        if (status <= FMI2_WARNING)
            for (int i = 0; i < s->n; i++) sig[s->slot[i]] = v[s->index[i]];
    } else {
        int *v = (int *)s->values;
        if (!(flags & SKIP_CALLS)) status = ((GetIntegerFn)s->function)(s->component, s->vrs, s->count, v);
        if (status <= FMI2_WARNING)
            for (int i = 0; i < s->n; i++) sig[s->slot[i]] = (double)v[s->index[i]];
    }
    return status;
}

static void junction(const Stage *s, double *sig) {
    const double *source = s->kind == HELD_JUNCTION ? s->last : sig;
    double total = 0.0;
    for (int i = 0; i < s->n; i++) total += s->sign[i] * source[s->slot[i]];
    if (s->kind == HELD_JUNCTION)
        for (int i = 0; i < s->n; i++) s->last[s->slot[i]] = sig[s->slot[i]];
    for (int i = 0; i < s->n_out; i++) sig[s->out[i]] = total;
}

/* plan.Runaway's condition: a non-finite signal, or a volt slot outside (-bound, bound). */
static int runaway(const Plan *p) {
    for (int i = 0; i < p->n_sig; i++)
        if (!isfinite(p->sig[i])) return 1;
    for (int i = 0; i < p->n_volts; i++) {
        double v = p->sig[p->volts[i]];
        if (!(-p->bound < v && v < p->bound)) return 1;
    }
    return 0;
}

/* Communication points k0 .. k1-1. Returns the rows written to ``rows`` (n_sig
 * doubles each); *code says why it returned (DONE, or the sample of the last
 * row DIVERGED, or a call failed: *which = the Stage or the doStep's index). */
long long rdob_execute(const Plan *p, long long k0, long long k1, double *rows, int *code, int *which) {
    const int flags = p->flags, n_sig = p->n_sig, n_stages = p->n_stages, n_steps = p->n_steps;
    const Stage *const stages = p->stages;
    double *const sig = p->sig;
    const double h = p->h, *const limit = p->limit;
    for (long long k = k0; k < k1; k++) {
        double t = (double)k * h;
        for (int j = 0; j < n_stages; j++) {
            const Stage *s = &stages[j];
            if (s->kind >= JUNCTION) {
                junction(s, sig);
            } else if (exchange(s, sig, flags) > FMI2_WARNING) {
                *code = EXCHANGE_FAILED;
                *which = j;
                return k - k0;
            }
        }
        /* the row's copy and runaway()'s test in one pass: |x| < limit[i] fails for a NaN, for an
         * infinite x and for a volt slot at or beyond the bound (-bound < x < bound is |x| < bound) */
        double *row = rows + (k - k0) * n_sig;
        int outside = 0;
        if (flags & SKIP_RECORD) row = sig;
        for (int i = 0; i < n_sig; i++) {
            double x = sig[i];
            row[i] = x;
            outside |= !(fabs(x) < limit[i]);
        }
        if (outside) {
            *code = DIVERGED;
            return k - k0 + 1;
        }
        if (k + 1 < p->n && !(flags & SKIP_CALLS))
            for (int j = 0; j < n_steps; j++)
                if (((DoStepFn)p->do_step[j])(p->component[j], t, h, 1) > FMI2_WARNING) {
                    *code = DO_STEP_FAILED;
                    *which = j;
                    return k - k0 + 1;
                }
    }
    *code = DONE;
    return k1 - k0;
}

/* No-op FMI functions, for the benchmark's call-overhead measurement. */
int rdob_noop_get_real(void *c, const unsigned *vr, size_t n, double *v) {
    (void)c, (void)vr, (void)n, (void)v;
    return 0;
}
int rdob_noop_get_integer(void *c, const unsigned *vr, size_t n, int *v) {
    (void)c, (void)vr, (void)n, (void)v;
    return 0;
}
int rdob_noop_set_real(void *c, const unsigned *vr, size_t n, const double *v) {
    (void)c, (void)vr, (void)n, (void)v;
    return 0;
}
int rdob_noop_do_step(void *c, double t, double h, int b) {
    (void)c, (void)t, (void)h, (void)b;
    return 0;
}
