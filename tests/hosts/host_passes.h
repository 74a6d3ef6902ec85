/* What the C test hosts run whatever the FMI version, on calls each host defines for its version: a pass of the
 * job with its allocations counted, model exchange integrated by the host (RK4, events located by bisection) and
 * the event iteration. fmi2_host.c and fmi3_host.c include it after host_common.h and alloc_count.h, having
 * declared
 *
 *     typedef ... Instance;   the FMI version's instance (fmi2Component, fmi3Instance)
 *
 * and the X-macro lists of its FMI functions COMMON, STATES (loaded for a snapshot), CO_SIMULATION and
 * MODEL_EXCHANGE, each function f a pointer of type fTYPE; and they define the functions declared below. Each is
 * one FMI call of the real-time loop (RT: its allocations counted) at step k; it returns 1 when the status passed
 * and 0 after printing the FAIL line.
 *
 * Model exchange: the host integrates the states with the classical Runge-Kutta method (RK4), S steps per
 * communication step, each ended early at the FMU's next time event. After every RK4 step the event indicators
 * are compared with those at its start: an indicator that left its strict sign (a zero is no sign, the FMUs'
 * rule) is located by bisection of the RK4 step's length to the last bit, the host steps to the far side of the
 * root and enters event mode there. The completed-integrator-step call follows every accepted step; event mode
 * updates the discrete states until no update is needed. Held inputs (interpolate 0) change at t_k in event mode,
 * with the time event of t_k if there is one. Every t_k, after its events, prints
 *
 *     me P R K  t  reals...  integers...  states...  derivatives...  indicators...
 *
 * every Real as %a (all its bits), the Integers as %d; P is the pass: 0 the run, 1 the rest of it again after
 * setting the FMU state taken at t_K (snapshot K), 2 the same after deserialising its serialisation into a fresh
 * instance.
 */
#ifndef RDOB_HOST_PASSES_H
#define RDOB_HOST_PASSES_H

/* The host's side of a run at a communication point; a snapshot keeps it beside the FMU state. */
typedef struct {
    double t;          /* [s] time reached */
    double next_event; /* [s] the FMU's next time event, if has_next */
    int has_next;
} Clock;

/* The FMI functions of the job's interface (and of FMU states for a snapshot) from the library, or 0. */
static int load_functions(Library lib) {
    COMMON(LOAD_FUNCTION)
    if (snapshot_at) {
        STATES(LOAD_FUNCTION)
    }
    if (me) {
        MODEL_EXCHANGE(LOAD_FUNCTION)
    } else {
        CO_SIMULATION(LOAD_FUNCTION)
    }
    return 1;
}

/* The job's library and its functions: 0, or the exit code of what failed (4: no library, 3: a function). */
static int load_fmu(Library *lib) {
    if (!(*lib = load(library))) {
        printf("FAIL cannot load %s: %s\n", library, load_error());
        return 4;
    }
    return load_functions(*lib) ? 0 : 3;
}

/* The FMU state taken at t_K: its serialisation, the host's clock, and the allocations and frees of taking and of
 * deserialising it (the control). */
static void *serialized = NULL;
static size_t serialized_size = 0;
static Clock saved_clock;
static AllocCount control = {0, 0};

/* Room for serialized_size bytes of the serialisation. */
static void *serialization(void) { return serialized = realloc(serialized, serialized_size); }

/* --- what the host defines ---------------------------------------------------------------------- */

static int fmu_set_time(Instance c, long k, double t);          /* t [s] */
static int fmu_set_inputs(Instance c, long k, const double *u); /* the nin inputs vin */
static int fmu_set_states(Instance c, long k, const double *x); /* nx states */
static int fmu_get_states(Instance c, long k, double *x);
static int fmu_derivatives(Instance c, long k, double *dx); /* nx state derivatives */
static int fmu_indicators(Instance c, long k, double *z);   /* nz event indicators */
static int fmu_reals(Instance c, long k, double *y);        /* the nout Real outputs vout */
static int fmu_integers(Instance c, long k, int *n);        /* the nint Integer outputs vint */
static int fmu_completed_step(Instance c, long k, int *enter_event_mode);
static int fmu_enter_event_mode(Instance c, long k);
/* One discrete-state update in event mode: another one needed (again), termination asked for, the next time
 * event [s] if has_next. */
static int fmu_update(Instance c, long k, int *again, int *terminate, int *has_next, double *next);
static int fmu_enter_continuous_time_mode(Instance c, long k);
/* The FMU state and its serialisation at t_k, and the clock, kept for the passes 1 and 2. */
static int take_snapshot(Instance c, const Clock *clock, long k);

/* The definition of one of them that is a single FMI call at step k: `call` through RT. */
#define FMU_CALL(name, parameters, call) \
    static int name parameters {         \
        RT(call, k);                     \
        return 1;                        \
    }

/* --- a pass ------------------------------------------------------------------------------------- */

/* The steps from .. steps - 1 of pass `pass` of repetition r. */
typedef int (*Run)(Instance c, Clock *clock, long r, long from, int pass);

static char count_prefix[16] = ""; /* before the pass in "alloc PREFIXP A F" */

static void print_count(const char *what, AllocCount n) {
    if (ALLOC_COUNTED) printf("alloc %s%s %ld %ld\n", count_prefix, what, n.allocations, n.frees);
    else printf("alloc unavailable\n");
}

/* A pass, its allocations counted and printed. */
static int counted_pass(Run run, Instance c, Clock *clock, long r, long from, int pass) {
    alloc_count_reset();
    if (!run(c, clock, r, from, pass)) return 0;
    char what[16];
    snprintf(what, sizeof what, "%d", pass);
    print_count(what, alloc_counted);
    return 1;
}

/* The passes 1 and 2 from the snapshot (the host's: the FMI version's state calls). */
static int restored_passes(Run run, Instance c, long r);

/* Pass 0 of repetition r, and the passes 1 and 2 after a snapshot: 0, or the exit code of what failed. */
static int passes(Run run, Instance c, Clock *clock, long r) {
    if (!counted_pass(run, c, clock, r, 0, 0)) return 9;
    return snapshot_at && !restored_passes(run, c, r) ? 13 : 0;
}

/* --- events ------------------------------------------------------------------------------------- */

/* In event mode: the discrete states updated until no update is needed; the FMU's next time event. */
static int discrete_updates(Instance c, Clock *clock, long k) {
    int again = 0, terminate = 0, iterations = 0;
    do {
        if (!fmu_update(c, k, &again, &terminate, &clock->has_next, &clock->next_event)) return 0;
        if (terminate) {
            printf("FAIL the FMU asked to terminate at t = %.17g s\n", clock->t);
            return 0;
        }
        if (++iterations > 100) {
            printf("FAIL event iteration at t = %.17g s does not end\n", clock->t);
            return 0;
        }
    } while (again);
    return 1;
}

/* Event mode (entered unless the FMU is in it already), then continuous-time mode. */
static int event_iteration(Instance c, Clock *clock, long k, int enter) {
    if (enter && !fmu_enter_event_mode(c, k)) return 0;
    return discrete_updates(c, clock, k) && fmu_enter_continuous_time_mode(c, k);
}

/* --- model exchange ----------------------------------------------------------------------------- */

/* The inputs at time t of step k: row k, or (interpolate) linear from row k to row k + 1. */
static int me_inputs(Instance c, long k, double t) {
    if (!nin) return 1;
    double u[MAXV];
    const double *u0 = input_row(k), *u1 = input_row(k + 1);
    double s = (t - (double)k * h) / h;
    for (size_t i = 0; i < nin; i++) u[i] = interpolate ? u0[i] + s * (u1[i] - u0[i]) : u0[i];
    return fmu_set_inputs(c, k, u);
}

/* The FMU at time t with states x (and the inputs of t if they are interpolated). */
static int me_at(Instance c, long k, double t, const double *x) {
    if (!fmu_set_time(c, k, t)) return 0;
    if (nx && !fmu_set_states(c, k, x)) return 0;
    return !interpolate || me_inputs(c, k, t);
}

static int derivatives_at(Instance c, long k, double t, const double *x, double *dx) {
    return me_at(c, k, t, x) && (!nx || fmu_derivatives(c, k, dx));
}

static int indicators_at(Instance c, long k, double t, const double *x, double *z) {
    return me_at(c, k, t, x) && (!nz || fmu_indicators(c, k, z));
}

/* One classical Runge-Kutta step of dt [s] from (t, x) to x_end. */
static int rk4(Instance c, long k, double t, const double *x, double dt, double *x_end) {
    double k1[MAXV], k2[MAXV], k3[MAXV], k4[MAXV], xs[MAXV];
    if (!derivatives_at(c, k, t, x, k1)) return 0;
    for (size_t i = 0; i < nx; i++) xs[i] = x[i] + 0.5 * dt * k1[i];
    if (!derivatives_at(c, k, t + 0.5 * dt, xs, k2)) return 0;
    for (size_t i = 0; i < nx; i++) xs[i] = x[i] + 0.5 * dt * k2[i];
    if (!derivatives_at(c, k, t + 0.5 * dt, xs, k3)) return 0;
    for (size_t i = 0; i < nx; i++) xs[i] = x[i] + dt * k3[i];
    if (!derivatives_at(c, k, t + dt, xs, k4)) return 0;
    for (size_t i = 0; i < nx; i++) x_end[i] = x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    return 1;
}

/* An indicator left its strict sign (me_host.py's _crossed). */
static int crossed(const double *z0, const double *z1) {
    for (size_t i = 0; i < nz; i++)
        if ((z0[i] > 0.0 && z1[i] <= 0.0) || (z0[i] < 0.0 && z1[i] >= 0.0)) return 1;
    return 0;
}

/* At t_k: held inputs change in event mode, which also runs a time event due at t_k. */
static int grid_events(Instance c, Clock *clock, long k) {
    int inputs_change = nin && !interpolate;
    if (!inputs_change && !(clock->has_next && clock->next_event <= clock->t)) return 1;
    if (!fmu_enter_event_mode(c, k)) return 0;
    if (inputs_change && !me_inputs(c, k, clock->t)) return 0;
    return event_iteration(c, clock, k, 0);
}

/* From t_k to t_k+1: RK4 steps, state events located, time events before t_k+1 (one at t_k+1 is the next
 * grid point's). */
static int me_step(Instance c, Clock *clock, long k) {
    double t_end = (double)(k + 1) * h, dt_nominal = h / (double)substeps;
    double x[MAXV], x1[MAXV], z0[MAXV], z1[MAXV];
    while (clock->t < t_end) {
        double t = clock->t, stop = t_end;
        int time_event = clock->has_next && clock->next_event < t_end;
        if (time_event && clock->next_event < stop) stop = clock->next_event;
        if (nx && !fmu_get_states(c, k, x)) return 0;
        if (!indicators_at(c, k, t, x, z0)) return 0;
        double dt = stop - t, t1 = stop;
        if (dt > dt_nominal * (1.0 + 1e-9)) dt = dt_nominal, t1 = t + dt;
        if (!rk4(c, k, t, x, dt, x1) || !indicators_at(c, k, t1, x1, z1)) return 0;
        int state_event = crossed(z0, z1);
        if (state_event) { /* the root to the last bit of the step's length; the far side of it */
            double lo = 0.0, hi = dt;
            for (;;) {
                double mid = 0.5 * (lo + hi);
                if (mid <= lo || mid >= hi) break;
                if (!rk4(c, k, t, x, mid, x1) || !indicators_at(c, k, t + mid, x1, z1)) return 0;
                if (crossed(z0, z1)) hi = mid;
                else lo = mid;
            }
            t1 = t + hi;
            if (!rk4(c, k, t, x, hi, x1)) return 0;
        }
        if (!me_at(c, k, t1, x1)) return 0;
        int enter = 0;
        if (!fmu_completed_step(c, k, &enter)) return 0;
        clock->t = t1;
        if (state_event || enter || (time_event && clock->next_event <= t1))
            if (!event_iteration(c, clock, k, 1)) return 0;
    }
    return 1;
}

/* Grid points from .. steps - 1 of pass `pass`: events at t_k (those at t_from are behind a pass that starts
 * there), the row, the step to t_k+1. */
static int run_me(Instance c, Clock *clock, long r, long from, int pass) {
    double v[MAXV];
    int n[MAXV];
    for (long k = from; k < steps; k++) {
        clock->t = (double)k * h;
        if (k > from && !grid_events(c, clock, k)) return 0;
        if (pass == 0 && snapshot_at && k == snapshot_at && !take_snapshot(c, clock, k)) return 0;
        printf("me %d %ld %ld %a", pass, r, k, clock->t);
        if (!fmu_reals(c, k, v)) return 0;
        print_hex(v, nout);
        if (!finite_outputs(v, nout, k, "\n")) return 0;
        if (nint && !fmu_integers(c, k, n)) return 0;
        for (size_t i = 0; i < nint; i++) printf(" %d", n[i]);
        if (nx && !fmu_get_states(c, k, v)) return 0;
        print_hex(v, nx);
        if (nx && !fmu_derivatives(c, k, v)) return 0;
        print_hex(v, nx);
        if (nz && !fmu_indicators(c, k, v)) return 0;
        print_hex(v, nz);
        printf("\n");
        if (!me_step(c, clock, k)) return 0;
    }
    return 1;
}

#endif
