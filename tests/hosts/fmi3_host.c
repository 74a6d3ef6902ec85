/* A minimal FMI 3.0 host in C, for tests/test_c_host_fmi3.py: fmi2_host.c's job file (host_common.h), allocation
 * counter (alloc_count.h) and passes (host_passes.h) on the FMI 3.0 calls. One source for Linux (dlopen) and
 * Windows (LoadLibrary; cross-compiled with mingw-w64 and run under wine).
 *
 *     fmi3_host JOBFILE
 *
 * The job keys of host_common.h, and two of its own:
 *
 *     modes M...      co-simulation: the ways of stepping, each a lifecycle of its own in this order (default plain):
 *                     plain  eventModeUsed false: the FMU handles its events inside fmi3DoStep;
 *                     early  eventModeUsed and earlyReturnAllowed: fmi3DoStep may stop before the communication
 *                            point at an event, which the host handles in event mode, and steps on from
 *                            lastSuccessfulTime until it reaches the communication point;
 *                     end    eventModeUsed without early return: the events of a step are handled at its end
 *     booleans VR...  co-simulation: value references of the Boolean variables read every step (may be empty)
 *
 * Co-simulation (interface cs), every communication point t_k = k H (H the job's step [s]):
 * fmi3SetFloat64(inputs, u_k), the outputs read (fmi3GetFloat64; fmi3GetInt32 of "integers", fmi3GetBoolean of
 * "booleans") and printed as
 *
 *     cs MODE P R K  t  reals...  integers...  booleans...
 *
 * every Float64 (t too) as %a, all its bits, the others as %d; then fmi3DoStep from t_k until t_k+1 is reached.
 * Every event the host handles prints
 *
 *     event MODE P R K  t  E
 *
 * t [s] the time of the event (lastSuccessfulTime, as %a), E 1 after an early return, 0 when the step reached
 * t_k+1 and asked for event handling (eventHandlingNeeded). Event mode: fmi3EnterEventMode, then
 * fmi3UpdateDiscreteStates until discreteStatesNeedUpdate is false, then fmi3EnterStepMode. The inputs are set at
 * the communication points only: an event inside a step holds them.
 *
 * Model exchange (interface me): host_passes.h's integrator (RK4, events located by bisection) on the FMI 3.0
 * calls, fmi3UpdateDiscreteStates in event mode; every t_k prints its "me P R K ..." row, as fmi2_host.c does.
 *
 * P is the pass: 0 the run, 1 the rest of it again after fmi3SetFMUState of the state taken at t_K (snapshot K:
 * fmi3GetFMUState and its serialisation), 2 the same after fmi3DeserializeFMUState of the serialisation into a
 * fresh instance; R the repetition.
 *
 * Allocations (alloc_count.h): each pass prints "alloc MODE/P A F" (model exchange: "alloc P A F"), the
 * allocations and frees inside the calls of the real-time loop (fmi3DoStep, fmi3GetFloat64, fmi3SetFloat64,
 * fmi3GetInt32, fmi3GetBoolean, fmi3EnterEventMode, fmi3UpdateDiscreteStates, fmi3EnterStepMode; fmi3SetTime,
 * fmi3SetContinuousStates, fmi3GetContinuousStateDerivatives, fmi3GetEventIndicators,
 * fmi3CompletedIntegratorStep, fmi3EnterContinuousTimeMode, fmi3GetContinuousStates); a snapshot prints
 * "alloc MODE/control A F" of fmi3GetFMUState and fmi3DeserializeFMUState, which allocate a state and so show
 * that the counter counts. "alloc unavailable" where the counter is not (Windows).
 *
 * Exit code 0 only if every status passed and every output is finite; otherwise the failing call is printed
 * ("FAIL ...") and the exit code is non-zero.
 */
#define _GNU_SOURCE
#include "alloc_count.h"

static int host_job_key(const char *key, const char *rest);
#define HOST_JOB_KEY host_job_key
#include "host_common.h"

#include "fmi3FunctionTypes.h"

/* --- the job's own keys ------------------------------------------------------------------------- */

typedef enum { PLAIN, EARLY, END } Mode;
static const char *const MODE_NAMES[] = {"plain", "early", "end"};

static Mode modes[8] = {PLAIN};
static size_t nmodes = 1, nbool = 0;
static int modes_given = 0;
static unsigned vbool[MAXV];

static int host_job_key(const char *key, const char *rest) {
    if (!strcmp(key, "booleans")) {
        nbool = references(rest, vbool);
        return 1;
    }
    if (strcmp(key, "modes")) return 0;
    char word[16];
    int used = 0;
    nmodes = 0, modes_given = 1;
    while (sscanf(rest, "%15s%n", word, &used) == 1) {
        size_t m = 0;
        while (m < 3 && strcmp(word, MODE_NAMES[m])) m++;
        if (m == 3 || nmodes == sizeof modes / sizeof modes[0]) {
            printf("FAIL modes: '%s' is not plain, early or end, or more than %d modes\n", word,
                   (int)(sizeof modes / sizeof modes[0]));
            exit(2);
        }
        modes[nmodes++] = (Mode)m;
        rest += used;
    }
    return 1;
}

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    int counting = alloc_count_set(0); /* the environment's printing is not the FMU's */
    (void)env;
    printf("LOG [%d] %s: %s\n", (int)status, category ? category : "", message ? message : "");
    fflush(stdout);
    alloc_count_set(counting);
}

/* --- the FMI functions ------------------------------------------------------------------------ */

#define COMMON(X)                  \
    X(fmi3FreeInstance)            \
    X(fmi3EnterInitializationMode) \
    X(fmi3ExitInitializationMode)  \
    X(fmi3SetFloat64)              \
    X(fmi3SetBoolean)              \
    X(fmi3GetFloat64)              \
    X(fmi3GetInt32)                \
    X(fmi3EnterEventMode)          \
    X(fmi3UpdateDiscreteStates)    \
    X(fmi3Terminate)
#define STATES(X)                 \
    X(fmi3GetFMUState)            \
    X(fmi3SetFMUState)            \
    X(fmi3FreeFMUState)           \
    X(fmi3SerializedFMUStateSize) \
    X(fmi3SerializeFMUState)      \
    X(fmi3DeserializeFMUState)
#define CO_SIMULATION(X)           \
    X(fmi3InstantiateCoSimulation) \
    X(fmi3GetBoolean)              \
    X(fmi3DoStep)                  \
    X(fmi3EnterStepMode)
#define MODEL_EXCHANGE(X)                \
    X(fmi3InstantiateModelExchange)      \
    X(fmi3SetTime)                       \
    X(fmi3SetContinuousStates)           \
    X(fmi3GetContinuousStates)           \
    X(fmi3GetContinuousStateDerivatives) \
    X(fmi3GetEventIndicators)            \
    X(fmi3CompletedIntegratorStep)       \
    X(fmi3EnterContinuousTimeMode)

#define DECLARE(f) static f##TYPE *f = NULL;
COMMON(DECLARE)
STATES(DECLARE)
CO_SIMULATION(DECLARE)
MODEL_EXCHANGE(DECLARE)

typedef fmi3Instance Instance;
#include "host_passes.h"

static Mode mode = PLAIN; /* co-simulation: of the lifecycle running */

/* --- the calls of host_passes.h --------------------------------------------------------------- */

FMU_CALL(fmu_set_time, (Instance c, long k, double t), fmi3SetTime(c, t))
FMU_CALL(fmu_set_inputs, (Instance c, long k, const double *u), fmi3SetFloat64(c, vin, nin, u, nin))
FMU_CALL(fmu_set_states, (Instance c, long k, const double *x), fmi3SetContinuousStates(c, x, nx))
FMU_CALL(fmu_get_states, (Instance c, long k, double *x), fmi3GetContinuousStates(c, x, nx))
FMU_CALL(fmu_derivatives, (Instance c, long k, double *dx), fmi3GetContinuousStateDerivatives(c, dx, nx))
FMU_CALL(fmu_indicators, (Instance c, long k, double *z), fmi3GetEventIndicators(c, z, nz))
FMU_CALL(fmu_reals, (Instance c, long k, double *y), fmi3GetFloat64(c, vout, nout, y, nout))
FMU_CALL(fmu_integers, (Instance c, long k, int *n), fmi3GetInt32(c, vint, nint, (fmi3Int32 *)n, nint))
FMU_CALL(fmu_enter_event_mode, (Instance c, long k), fmi3EnterEventMode(c))
FMU_CALL(fmu_enter_continuous_time_mode, (Instance c, long k), fmi3EnterContinuousTimeMode(c))

static int fmu_completed_step(fmi3Instance c, long k, int *enter_event_mode) {
    fmi3Boolean enter = fmi3False, terminate = fmi3False;
    RT(fmi3CompletedIntegratorStep(c, fmi3True, &enter, &terminate), k);
    *enter_event_mode = enter;
    return 1;
}

static int fmu_update(fmi3Instance c, long k, int *again, int *terminate, int *has_next, double *next) {
    fmi3Boolean update = fmi3False, stop = fmi3False, nominals, values, defined = fmi3False;
    RT(fmi3UpdateDiscreteStates(c, &update, &stop, &nominals, &values, &defined, next), k);
    *again = update, *terminate = stop, *has_next = defined;
    return 1;
}

/* --- the FMU states ------------------------------------------------------------------------------- */

static fmi3FMUState saved = NULL;

/* fmi3GetFMUState and its serialisation at t_K: the allocations of the state copy are the control, not the
 * pass's. */
static int take_snapshot(fmi3Instance c, const Clock *clock, long k) {
    control.allocations = control.frees = 0, saved_clock = *clock;
    return ok(COUNTED_APART(control, fmi3GetFMUState(c, &saved)), "fmi3GetFMUState", k) &&
           ok(fmi3SerializedFMUStateSize(c, saved, &serialized_size), "fmi3SerializedFMUStateSize", k) &&
           ok(fmi3SerializeFMUState(c, saved, (fmi3Byte *)serialization(), serialized_size), "fmi3SerializeFMUState",
              k);
}

/* --- co-simulation ------------------------------------------------------------------------------ */

/* Event mode at clock->t [s] in step k (entered unless the FMU is in it already), back to step mode. */
static int event_mode(fmi3Instance c, Clock *clock, long k, int enter) {
    if (enter && !fmu_enter_event_mode(c, k)) return 0;
    if (!discrete_updates(c, clock, k)) return 0;
    RT(fmi3EnterStepMode(c), k);
    return 1;
}

/* From t_k to t_k+1 in pass `pass` of repetition r: fmi3DoStep until the FMU reaches t_k+1, each event it
 * reports handled. */
static int step(fmi3Instance c, Clock *clock, long r, long k, int pass) {
    double t = (double)k * h, end = (double)(k + 1) * h;
    for (long returns = 0;; returns++) {
        fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
        fmi3Float64 last = t;
        if (returns == 1000000) {
            printf("FAIL fmi3DoStep returned early a million times in step %ld\n", k);
            return 0;
        }
        RT(fmi3DoStep(c, t, end - t, fmi3False, &event, &terminate, &early, &last), k);
        if (terminate) {
            printf("FAIL the FMU asked to terminate at t = %a s\n", last);
            return 0;
        }
        if (early && (mode != EARLY || !(last > t && last < end))) {
            printf("FAIL early return to t = %a s in step %ld from %a s to %a s (mode %s)\n", last, k, t, end,
                   MODE_NAMES[mode]);
            return 0;
        }
        clock->t = early ? last : end;
        if (mode != PLAIN && (event || early)) {
            printf("event %s %d %ld %ld %a %d\n", MODE_NAMES[mode], pass, r, k, clock->t, early ? 1 : 0);
            if (!event_mode(c, clock, k, 1)) return 0;
        }
        if (!early) return 1;
        t = last;
    }
}

/* The row of t_k: the inputs set, the outputs read and printed. */
static int communication_point(fmi3Instance c, long r, long k, int pass) {
    fmi3Float64 y[MAXV];
    int n[MAXV];
    fmi3Boolean b[MAXV];
    if (nin) RT(fmi3SetFloat64(c, vin, nin, input_row(k), nin), k);
    if (!fmu_reals(c, k, y) || (nint && !fmu_integers(c, k, n))) return 0;
    if (nbool) RT(fmi3GetBoolean(c, vbool, nbool, b, nbool), k);
    printf("cs %s %d %ld %ld %a", MODE_NAMES[mode], pass, r, k, (double)k * h);
    print_hex(y, nout);
    for (size_t i = 0; i < nint; i++) printf(" %d", n[i]);
    for (size_t i = 0; i < nbool; i++) printf(" %d", b[i] ? 1 : 0);
    printf("\n");
    return finite_outputs(y, nout, k, "");
}

/* Steps from .. steps - 1 of pass `pass` (pass 0 takes the snapshot at its step). */
static int run_cs(fmi3Instance c, Clock *clock, long r, long from, int pass) {
    for (long k = from; k < steps; k++) {
        clock->t = (double)k * h;
        if (pass == 0 && snapshot_at && k == snapshot_at && !take_snapshot(c, clock, k)) return 0;
        if (!communication_point(c, r, k, pass) || !step(c, clock, r, k, pass)) return 0;
    }
    return 1;
}

/* --- one lifecycle ------------------------------------------------------------------------------ */

static fmi3Instance instantiate(void) {
    fmi3Boolean log = logging ? fmi3True : fmi3False;
    if (me) return fmi3InstantiateModelExchange("host", guid, resources, fmi3False, log, NULL, logger);
    return fmi3InstantiateCoSimulation("host", guid, resources, fmi3False, log, mode != PLAIN, mode == EARLY, NULL, 0,
                                       NULL, logger, NULL);
}

/* The passes 1 and 2 from the snapshot: fmi3SetFMUState on `c`, fmi3DeserializeFMUState into a fresh instance. */
static int restored_passes(Run run, fmi3Instance c, long r) {
    Clock clock = saved_clock;
    if (!ok(fmi3SetFMUState(c, saved), "fmi3SetFMUState", snapshot_at)) return 0;
    if (!counted_pass(run, c, &clock, r, snapshot_at, 1)) return 0;
    fmi3Instance fresh = instantiate();
    fmi3FMUState state = NULL;
    if (!fresh) {
        printf("FAIL the fresh instance: %s returned NULL\n",
               me ? "fmi3InstantiateModelExchange" : "fmi3InstantiateCoSimulation");
        return 0;
    }
    if (!ok(COUNTED_APART(control,
                          fmi3DeserializeFMUState(fresh, (const fmi3Byte *)serialized, serialized_size, &state)),
            "fmi3DeserializeFMUState", snapshot_at))
        return 0;
    print_count("control", control);
    clock = saved_clock;
    if (!ok(fmi3SetFMUState(fresh, state), "fmi3SetFMUState", snapshot_at) ||
        !ok(fmi3FreeFMUState(fresh, &state), "fmi3FreeFMUState", snapshot_at) ||
        !counted_pass(run, fresh, &clock, r, snapshot_at, 2) || !ok(fmi3Terminate(fresh), "fmi3Terminate", steps))
        return 0;
    fmi3FreeInstance(fresh);
    return ok(fmi3FreeFMUState(c, &saved), "fmi3FreeFMUState", steps);
}

/* Load, instantiate, initialise, run (and restore), free, unload in repetition r and the lifecycle's mode: 0, or
 * the exit code of what failed. */
static int lifecycle(long r) {
    Library lib;
    int failed = load_fmu(&lib);
    if (failed) return failed;
    fmi3Instance c = instantiate();
    if (!c) {
        printf("%s returned NULL\n", me ? "fmi3InstantiateModelExchange" : "fmi3InstantiateCoSimulation");
        if (!strcmp(null_mode, "fail")) return 10;
        unload(lib);
        return -1; /* stop, successfully */
    }
    Clock clock = {0.0, 0.0, 0};
    Run run = me ? run_me : run_cs;
    snprintf(count_prefix, sizeof count_prefix, "%s%s", me ? "" : MODE_NAMES[mode], me ? "" : "/");
    if (npar) CHECK(fmi3SetFloat64(c, vpar, npar, par, npar), -1, 5)
    fmi3Boolean switch_values[MAXV];
    for (size_t i = 0; i < nswitch; i++) switch_values[i] = switches[i] ? fmi3True : fmi3False;
    if (nswitch) CHECK(fmi3SetBoolean(c, vswitch, nswitch, switch_values, nswitch), -1, 5)
    CHECK(fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), -1, 6)
    if (me && nin) CHECK(fmi3SetFloat64(c, vin, nin, input_row(0), nin), -1, 6)
    CHECK(fmi3ExitInitializationMode(c), -1, 6)
    /* initialisation ends in event mode in model exchange, and in co-simulation with event mode */
    if (me ? !event_iteration(c, &clock, -1, 0) : mode != PLAIN && !event_mode(c, &clock, -1, 0)) return 6;
    if ((failed = passes(run, c, &clock, r))) return failed;
    CHECK(fmi3Terminate(c), steps, 12)
    fmi3FreeInstance(c);
    unload(lib);
    return 0;
}

/* Repetition r: a lifecycle in each co-simulation mode of the job, or one of model exchange. */
static int modes_of_repetition(long r) {
    for (size_t m = 0; m < (me ? 1 : nmodes); m++) {
        mode = modes[m];
        int code = lifecycle(r);
        if (code) return code;
    }
    return 0;
}

int main(int argc, char **argv) {
    if (!job_of(argc, argv, "fmi3_host")) return 2;
    if ((me && (modes_given || nbool)) || !strcmp(null_mode, "continue")) {
        printf("FAIL %s: modes and booleans are co-simulation keys, and this host stops at a NULL instance\n",
               me && (modes_given || nbool) ? "interface me with modes or booleans" : "null continue");
        return 2;
    }
    return repetitions(modes_of_repetition);
}
