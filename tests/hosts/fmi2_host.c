/* A minimal FMI 2.0 host in C, for the tests of FMUs in hosts that are not Python (tests/test_hosts.py,
 * tests/test_native_hosts.py, tests/test_c_host_me.py). One source for Linux (dlopen) and Windows (LoadLibrary;
 * cross-compiled with mingw-w64 and run under wine).
 *
 *     fmi2_host JOBFILE
 *
 * The job file: host_common.h. Co-simulation (interface cs), every step k: fmi2SetReal(inputs, u_k),
 * fmi2GetReal(outputs) printed as "y R K v1 v2 ..." with %.17g (R: the repetition), fmi2DoStep(t_k, H).
 *
 * Model exchange (interface me): the host integrates the states with the classical Runge-Kutta method (RK4), S
 * steps per communication step, each ended early at the FMU's next time event. After every RK4 step the event
 * indicators are compared with those at its start: an indicator that left its strict sign (a zero is no sign, the
 * FMUs' rule) is located by bisection of the RK4 step's length to the last bit, the host steps to the far side of
 * the root and enters event mode there. fmi2CompletedIntegratorStep follows every accepted step; event mode runs
 * fmi2NewDiscreteStates until no new discrete states are needed. Held inputs (interpolate 0) change at t_k in
 * event mode, with the time event of t_k if there is one. Every t_k, after its events, prints
 *
 *     me P R K  t  reals...  integers...  states...  derivatives...  indicators...
 *
 * every Real as %a (all its bits), the Integers as %d; P is the pass: 0 the run, 1 the rest of it again after
 * fmi2SetFMUstate of the state taken at t_K (snapshot K), 2 the same after fmi2DeSerializeFMUstate of its
 * serialisation into a fresh instance. Co-simulation prints the passes 1 and 2 as "y1 ..." and "y2 ...".
 *
 * Allocations (alloc_count.h): each pass prints "alloc P A F", the allocations and frees inside the calls a
 * real-time loop makes (get/set values, fmi2DoStep; fmi2SetTime, fmi2SetContinuousStates, fmi2GetDerivatives,
 * fmi2GetEventIndicators, fmi2CompletedIntegratorStep, fmi2EnterEventMode, fmi2NewDiscreteStates,
 * fmi2EnterContinuousTimeMode, fmi2GetContinuousStates); a snapshot prints "alloc control A F" of
 * fmi2GetFMUstate and fmi2DeSerializeFMUstate, which allocate a state and so show that the counter counts.
 * "alloc unavailable" where the counter is not (Windows).
 *
 * Exit code 0 only if every status passed and every output is finite; otherwise the failing call is printed
 * ("FAIL ...") and the exit code is non-zero.
 */
#define _GNU_SOURCE
#include "alloc_count.h"
#include "host_common.h"

#include <math.h>
#include <stdarg.h>

#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    int counting = alloc_count_set(0); /* the environment's printing is not the FMU's */
    va_list args;
    (void)env, (void)name;
    va_start(args, message);
    printf("LOG [%d] %s: ", (int)status, category ? category : "");
    vprintf(message ? message : "", args);
    printf("\n");
    va_end(args);
    fflush(stdout);
    alloc_count_set(counting);
}

/* --- the FMI functions ------------------------------------------------------------------------ */

#define COMMON(X)                  \
    X(fmi2Instantiate)             \
    X(fmi2FreeInstance)            \
    X(fmi2SetupExperiment)         \
    X(fmi2EnterInitializationMode) \
    X(fmi2ExitInitializationMode)  \
    X(fmi2SetReal)                 \
    X(fmi2GetReal)                 \
    X(fmi2Terminate)
#define STATES(X)                 \
    X(fmi2GetFMUstate)            \
    X(fmi2SetFMUstate)            \
    X(fmi2FreeFMUstate)           \
    X(fmi2SerializedFMUstateSize) \
    X(fmi2SerializeFMUstate)      \
    X(fmi2DeSerializeFMUstate)
#define CO_SIMULATION(X) X(fmi2DoStep)
#define MODEL_EXCHANGE(X)          \
    X(fmi2GetInteger)              \
    X(fmi2SetTime)                 \
    X(fmi2SetContinuousStates)     \
    X(fmi2GetContinuousStates)     \
    X(fmi2GetDerivatives)          \
    X(fmi2GetEventIndicators)      \
    X(fmi2CompletedIntegratorStep) \
    X(fmi2EnterEventMode)          \
    X(fmi2NewDiscreteStates)       \
    X(fmi2EnterContinuousTimeMode)

#define DECLARE(f) static f##TYPE *f = NULL;
COMMON(DECLARE)
STATES(DECLARE)
CO_SIMULATION(DECLARE)
MODEL_EXCHANGE(DECLARE)

static int me = 0; /* interface me */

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

/* --- what a pass continues from ---------------------------------------------------------------- */

/* The host's side of a run at a communication point; a snapshot keeps it beside the FMU state. */
typedef struct {
    double t;          /* [s] time reached */
    double next_event; /* [s] the FMU's next time event, if has_next */
    int has_next;
} Clock;

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
static fmi2FMUstate saved = NULL;
static fmi2Byte *serialized = NULL;
static size_t serialized_size = 0;
static Clock saved_clock;
static AllocCount control = {0, 0};

/* GetFMUstate and its serialisation at t_K: the allocations of GetFMUstate into a NULL state are the control,
 * not the pass's. */
static int take_snapshot(fmi2Component c, const Clock *clock, long k) {
    control.allocations = control.frees = 0;
    if (!ok(COUNTED_APART(control, fmi2GetFMUstate(c, &saved)), "fmi2GetFMUstate(c, &saved)", k)) return 0;
    if (!ok(fmi2SerializedFMUstateSize(c, saved, &serialized_size), "fmi2SerializedFMUstateSize", k)) return 0;
    serialized = (fmi2Byte *)realloc(serialized, serialized_size);
    if (!ok(fmi2SerializeFMUstate(c, saved, serialized, serialized_size), "fmi2SerializeFMUstate", k)) return 0;
    saved_clock = *clock;
    return 1;
}

/* --- co-simulation ------------------------------------------------------------------------------ */

static int print_outputs(const char *tag, long r, long k, const fmi2Real *y) {
    printf("%s %ld %ld", tag, r, k);
    for (size_t i = 0; i < nout; i++) printf(" %.17g", y[i]);
    printf("\n");
    return finite_outputs(y, nout, k, "");
}

/* Steps from .. steps - 1 of pass `pass` (pass 0 takes the snapshot at its step). */
static int run_cs(fmi2Component c, Clock *clock, long r, long from, int pass) {
    static const char *tags[] = {"y", "y1", "y2"};
    fmi2Real y[MAXV] = {0};
    for (long k = from; k < steps; k++) {
        if (pass == 0 && snapshot_at && k == snapshot_at && !take_snapshot(c, clock, k)) return 0;
        if (nin) RT(fmi2SetReal(c, vin, nin, input_row(k)), k);
        RT(fmi2GetReal(c, vout, nout, y), k);
        if (!print_outputs(tags[pass], r, k, y)) return 0;
        RT(fmi2DoStep(c, (double)k * h, h, fmi2True), k);
    }
    return 1;
}

/* --- model exchange ----------------------------------------------------------------------------- */

/* The inputs at time t of step k: row k, or (interpolate) linear from row k to row k + 1. */
static int me_inputs(fmi2Component c, long k, double t) {
    if (!nin) return 1;
    double u[MAXV];
    const double *u0 = input_row(k), *u1 = input_row(k + 1);
    double s = (t - (double)k * h) / h;
    for (size_t i = 0; i < nin; i++) u[i] = interpolate ? u0[i] + s * (u1[i] - u0[i]) : u0[i];
    RT(fmi2SetReal(c, vin, nin, u), k);
    return 1;
}

/* The FMU at time t with states x (and the inputs of t if they are interpolated). */
static int me_at(fmi2Component c, long k, double t, const double *x) {
    RT(fmi2SetTime(c, t), k);
    if (nx) RT(fmi2SetContinuousStates(c, x, nx), k);
    return !interpolate || me_inputs(c, k, t);
}

static int derivatives_at(fmi2Component c, long k, double t, const double *x, double *dx) {
    if (!me_at(c, k, t, x)) return 0;
    if (nx) RT(fmi2GetDerivatives(c, dx, nx), k);
    return 1;
}

static int indicators_at(fmi2Component c, long k, double t, const double *x, double *z) {
    if (!me_at(c, k, t, x)) return 0;
    if (nz) RT(fmi2GetEventIndicators(c, z, nz), k);
    return 1;
}

/* One classical Runge-Kutta step of dt [s] from (t, x) to x_end. */
static int rk4(fmi2Component c, long k, double t, const double *x, double dt, double *x_end) {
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

/* Event mode (entered unless the FMU is in it already): new discrete states until none are needed. */
static int event_iteration(fmi2Component c, Clock *clock, long k, int enter) {
    if (enter) RT(fmi2EnterEventMode(c), k);
    fmi2EventInfo info;
    int iterations = 0;
    do {
        RT(fmi2NewDiscreteStates(c, &info), k);
        if (info.terminateSimulation) {
            printf("FAIL the FMU asked to terminate at t = %.17g s\n", clock->t);
            return 0;
        }
        if (++iterations > 100) {
            printf("FAIL event iteration at t = %.17g s does not end\n", clock->t);
            return 0;
        }
    } while (info.newDiscreteStatesNeeded);
    clock->has_next = info.nextEventTimeDefined != fmi2False;
    clock->next_event = info.nextEventTime;
    RT(fmi2EnterContinuousTimeMode(c), k);
    return 1;
}

/* At t_k: held inputs change in event mode, which also runs a time event due at t_k. */
static int grid_events(fmi2Component c, Clock *clock, long k) {
    int inputs_change = nin && !interpolate;
    if (!inputs_change && !(clock->has_next && clock->next_event <= clock->t)) return 1;
    RT(fmi2EnterEventMode(c), k);
    if (inputs_change && !me_inputs(c, k, clock->t)) return 0;
    return event_iteration(c, clock, k, 0);
}

/* From t_k to t_k+1: RK4 steps, state events located, time events before t_k+1 (one at t_k+1 is the next
 * grid point's). */
static int me_step(fmi2Component c, Clock *clock, long k) {
    double t_end = (double)(k + 1) * h, dt_nominal = h / (double)substeps;
    double x[MAXV], x1[MAXV], z0[MAXV], z1[MAXV];
    while (clock->t < t_end) {
        double t = clock->t, stop = t_end;
        int time_event = clock->has_next && clock->next_event < t_end;
        if (time_event && clock->next_event < stop) stop = clock->next_event;
        if (nx) RT(fmi2GetContinuousStates(c, x, nx), k);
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
        fmi2Boolean enter = fmi2False, terminate = fmi2False;
        RT(fmi2CompletedIntegratorStep(c, fmi2True, &enter, &terminate), k);
        clock->t = t1;
        if (state_event || enter || (time_event && clock->next_event <= t1))
            if (!event_iteration(c, clock, k, 1)) return 0;
    }
    return 1;
}

/* Grid points from .. steps - 1 of pass `pass`: events at t_k (those at t_from are behind a pass that starts
 * there), the row, the step to t_k+1. */
static int run_me(fmi2Component c, Clock *clock, long r, long from, int pass) {
    double v[MAXV];
    fmi2Integer n[MAXV];
    for (long k = from; k < steps; k++) {
        clock->t = (double)k * h;
        if (k > from && !grid_events(c, clock, k)) return 0;
        if (pass == 0 && snapshot_at && k == snapshot_at && !take_snapshot(c, clock, k)) return 0;
        printf("me %d %ld %ld %a", pass, r, k, clock->t);
        RT(fmi2GetReal(c, vout, nout, v), k);
        print_hex(v, nout);
        if (!finite_outputs(v, nout, k, "\n")) return 0;
        if (nint) RT(fmi2GetInteger(c, vint, nint, n), k);
        for (size_t i = 0; i < nint; i++) printf(" %d", (int)n[i]);
        if (nx) RT(fmi2GetContinuousStates(c, v, nx), k);
        print_hex(v, nx);
        if (nx) RT(fmi2GetDerivatives(c, v, nx), k);
        print_hex(v, nx);
        if (nz) RT(fmi2GetEventIndicators(c, v, nz), k);
        print_hex(v, nz);
        printf("\n");
        if (!me_step(c, clock, k)) return 0;
    }
    return 1;
}

/* --- one lifecycle ------------------------------------------------------------------------------ */

typedef int (*Run)(fmi2Component c, Clock *clock, long r, long from, int pass);

static void print_count(const char *what, AllocCount n) {
    if (ALLOC_COUNTED) printf("alloc %s %ld %ld\n", what, n.allocations, n.frees);
    else printf("alloc unavailable\n");
}

/* A pass, its allocations counted and printed. */
static int counted_pass(Run run, fmi2Component c, Clock *clock, long r, long from, int pass) {
    alloc_count_reset();
    if (!run(c, clock, r, from, pass)) return 0;
    char what[16];
    snprintf(what, sizeof what, "%d", pass);
    print_count(what, alloc_counted);
    return 1;
}

static fmi2Component instantiate(void) {
    return fmi2Instantiate("host", me ? fmi2ModelExchange : fmi2CoSimulation, guid, resources, &callbacks, fmi2False,
                           logging ? fmi2True : fmi2False);
}

/* The passes 1 and 2 from the snapshot: fmi2SetFMUstate on `c`, fmi2DeSerializeFMUstate into a fresh instance. */
static int restored_passes(Run run, fmi2Component c, long r) {
    Clock clock = saved_clock;
    if (!ok(fmi2SetFMUstate(c, saved), "fmi2SetFMUstate", snapshot_at)) return 0;
    if (!counted_pass(run, c, &clock, r, snapshot_at, 1)) return 0;
    fmi2Component fresh = instantiate();
    if (!fresh) {
        printf("FAIL fmi2Instantiate of the fresh instance returned NULL\n");
        return 0;
    }
    fmi2FMUstate state = NULL;
    if (!ok(COUNTED_APART(control, fmi2DeSerializeFMUstate(fresh, serialized, serialized_size, &state)),
            "fmi2DeSerializeFMUstate(fresh, serialized, serialized_size, &state)", snapshot_at))
        return 0;
    print_count("control", control);
    if (!ok(fmi2SetFMUstate(fresh, state), "fmi2SetFMUstate", snapshot_at)) return 0;
    if (!ok(fmi2FreeFMUstate(fresh, &state), "fmi2FreeFMUstate", snapshot_at)) return 0;
    clock = saved_clock;
    if (!counted_pass(run, fresh, &clock, r, snapshot_at, 2)) return 0;
    if (!ok(fmi2Terminate(fresh), "fmi2Terminate", steps)) return 0;
    fmi2FreeInstance(fresh);
    return ok(fmi2FreeFMUstate(c, &saved), "fmi2FreeFMUstate", steps);
}

/* What ecos does with a NULL instance: a few calls on it, their statuses printed. */
static void null_instance_calls(void) {
    fmi2Real u = nrows ? rows[0] : 0.0, y = 0.0;
    printf("fmi2SetupExperiment -> %d\n", (int)fmi2SetupExperiment(NULL, fmi2False, 0, 0, fmi2False, 0));
    printf("fmi2SetReal -> %d\n", (int)fmi2SetReal(NULL, vin, nin ? 1 : 0, &u));
    printf("fmi2GetReal -> %d\n", (int)fmi2GetReal(NULL, vout, nout ? 1 : 0, &y));
    if (fmi2DoStep) printf("fmi2DoStep -> %d\n", (int)fmi2DoStep(NULL, 0.0, h, fmi2True));
    fmi2FreeInstance(NULL);
}

/* Load, instantiate, initialise, run (and restore), free, unload: 0, or the exit code of what failed. */
static int lifecycle(long r) {
    Library lib = load(library);
    if (!lib) {
        printf("FAIL cannot load %s: %s\n", library, load_error());
        return 4;
    }
    if (!load_functions(lib)) return 3;
    fmi2Component c = instantiate();
    if (!c) {
        printf("fmi2Instantiate returned NULL\n");
        if (!strcmp(null_mode, "fail")) return 10;
        if (!strcmp(null_mode, "continue")) null_instance_calls();
        unload(lib);
        return -1; /* stop, successfully */
    }
    Clock clock = {0.0, 0.0, 0};
    Run run = me ? run_me : run_cs;
    if (npar) CHECK(fmi2SetReal(c, vpar, npar, par), -1, 5)
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), -1, 5)
    CHECK(fmi2EnterInitializationMode(c), -1, 6)
    if (me && nin) CHECK(fmi2SetReal(c, vin, nin, input_row(0)), -1, 6)
    CHECK(fmi2ExitInitializationMode(c), -1, 6)
    if (me && !event_iteration(c, &clock, -1, 0)) return 6; /* initialisation leaves an ME FMU in event mode */
    if (!counted_pass(run, c, &clock, r, 0, 0)) return 9;
    if (snapshot_at && !restored_passes(run, c, r)) return 13;
    CHECK(fmi2Terminate(c), steps, 12)
    fmi2FreeInstance(c);
    unload(lib);
    return 0;
}

int main(int argc, char **argv) {
    if (!job_of(argc, argv, "fmi2_host")) return 2;
    me = !strcmp(interface_type, "me");
    return repetitions(lifecycle);
}
