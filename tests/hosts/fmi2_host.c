/* A minimal FMI 2.0 host in C, for the tests of FMUs in hosts that are not Python (tests/test_hosts.py,
 * tests/test_native_hosts.py, tests/test_c_host_me.py). One source for Linux (dlopen) and Windows (LoadLibrary;
 * cross-compiled with mingw-w64 and run under wine).
 *
 *     fmi2_host JOBFILE
 *
 * The job file: host_common.h. Co-simulation (interface cs), every step k: fmi2SetReal(inputs, u_k),
 * fmi2GetReal(outputs) printed as "y R K v1 v2 ..." with %.17g (R: the repetition), fmi2DoStep(t_k, H).
 *
 * Model exchange (interface me): host_passes.h's integrator (RK4, events located by bisection) on the FMI 2.0
 * calls, fmi2NewDiscreteStates in event mode; every t_k prints its "me P R K ..." row. Co-simulation prints the
 * passes 1 and 2 (after fmi2SetFMUstate of the state taken at t_K, snapshot K, and after
 * fmi2DeSerializeFMUstate of its serialisation into a fresh instance) as "y1 ..." and "y2 ...".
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
    X(fmi2SetBoolean)              \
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

typedef fmi2Component Instance;
#include "host_passes.h"

/* --- the calls of host_passes.h --------------------------------------------------------------- */

FMU_CALL(fmu_set_time, (Instance c, long k, double t), fmi2SetTime(c, t))
FMU_CALL(fmu_set_inputs, (Instance c, long k, const double *u), fmi2SetReal(c, vin, nin, u))
FMU_CALL(fmu_set_states, (Instance c, long k, const double *x), fmi2SetContinuousStates(c, x, nx))
FMU_CALL(fmu_get_states, (Instance c, long k, double *x), fmi2GetContinuousStates(c, x, nx))
FMU_CALL(fmu_derivatives, (Instance c, long k, double *dx), fmi2GetDerivatives(c, dx, nx))
FMU_CALL(fmu_indicators, (Instance c, long k, double *z), fmi2GetEventIndicators(c, z, nz))
FMU_CALL(fmu_reals, (Instance c, long k, double *v), fmi2GetReal(c, vout, nout, v))
FMU_CALL(fmu_integers, (Instance c, long k, int *n), fmi2GetInteger(c, vint, nint, n))
FMU_CALL(fmu_enter_event_mode, (Instance c, long k), fmi2EnterEventMode(c))
FMU_CALL(fmu_enter_continuous_time_mode, (Instance c, long k), fmi2EnterContinuousTimeMode(c))

static int fmu_completed_step(fmi2Component c, long k, int *enter_event_mode) {
    fmi2Boolean enter = fmi2False, terminate = fmi2False;
    RT(fmi2CompletedIntegratorStep(c, fmi2True, &enter, &terminate), k);
    *enter_event_mode = enter != fmi2False;
    return 1;
}

static int fmu_update(fmi2Component c, long k, int *again, int *terminate, int *has_next, double *next) {
    fmi2EventInfo info;
    RT(fmi2NewDiscreteStates(c, &info), k);
    *again = info.newDiscreteStatesNeeded != fmi2False, *terminate = info.terminateSimulation != fmi2False;
    *has_next = info.nextEventTimeDefined != fmi2False, *next = info.nextEventTime;
    return 1;
}

/* --- what a pass continues from ---------------------------------------------------------------- */

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
static fmi2FMUstate saved = NULL;

/* GetFMUstate and its serialisation at t_K: the allocations of GetFMUstate into a NULL state are the control,
 * not the pass's. */
static int take_snapshot(fmi2Component c, const Clock *clock, long k) {
    control.allocations = control.frees = 0, saved_clock = *clock;
    return ok(COUNTED_APART(control, fmi2GetFMUstate(c, &saved)), "fmi2GetFMUstate(c, &saved)", k) &&
           ok(fmi2SerializedFMUstateSize(c, saved, &serialized_size), "fmi2SerializedFMUstateSize", k) &&
           ok(fmi2SerializeFMUstate(c, saved, (fmi2Byte *)serialization(), serialized_size), "fmi2SerializeFMUstate",
              k);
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

/* --- one lifecycle ------------------------------------------------------------------------------ */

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
    Library lib;
    int failed = load_fmu(&lib);
    if (failed) return failed;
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
    fmi2Boolean switch_values[MAXV];
    for (size_t i = 0; i < nswitch; i++) switch_values[i] = switches[i] ? fmi2True : fmi2False;
    if (nswitch) CHECK(fmi2SetBoolean(c, vswitch, nswitch, switch_values), -1, 5)
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), -1, 5)
    CHECK(fmi2EnterInitializationMode(c), -1, 6)
    if (me && nin) CHECK(fmi2SetReal(c, vin, nin, input_row(0)), -1, 6)
    CHECK(fmi2ExitInitializationMode(c), -1, 6)
    if (me && !event_iteration(c, &clock, -1, 0)) return 6; /* initialisation leaves an ME FMU in event mode */
    if ((failed = passes(run, c, &clock, r))) return failed;
    CHECK(fmi2Terminate(c), steps, 12)
    fmi2FreeInstance(c);
    unload(lib);
    return 0;
}

int main(int argc, char **argv) {
    if (!job_of(argc, argv, "fmi2_host")) return 2;
    return repetitions(lifecycle);
}
