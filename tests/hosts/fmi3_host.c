/* A minimal FMI 3.0 co-simulation host in C, for tests/test_c_host_fmi3.py: fmi2_host.c's job file
 * (host_common.h) and allocation counter (alloc_count.h) under the FMI 3.0 calls. One source for Linux (dlopen)
 * and Windows (LoadLibrary; cross-compiled with mingw-w64 and run under wine).
 *
 *     fmi3_host JOBFILE
 *
 * Co-simulation only (interface cs). The job keys of host_common.h, and two of its own:
 *
 *     modes M...      the ways of running the job, each a lifecycle of its own in this order (default plain):
 *                     plain  eventModeUsed false: the FMU handles its events inside fmi3DoStep;
 *                     early  eventModeUsed and earlyReturnAllowed: fmi3DoStep may stop before the communication
 *                            point at an event, which the host handles in event mode, and steps on from
 *                            lastSuccessfulTime until it reaches the communication point;
 *                     end    eventModeUsed without early return: the events of a step are handled at its end
 *     booleans VR...  value references of the Boolean variables read every step (may be empty)
 *
 * Every communication point t_k = k H (H the job's step [s]): fmi3SetFloat64(inputs, u_k), the outputs read
 * (fmi3GetFloat64; fmi3GetInt32 of "integers", fmi3GetBoolean of "booleans") and printed as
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
 * P is the pass: 0 the run, 1 the rest of it again after fmi3SetFMUState of the state taken at t_K (snapshot K:
 * fmi3GetFMUState and its serialisation), 2 the same after fmi3DeserializeFMUState of the serialisation into a
 * fresh instance; R the repetition.
 *
 * Allocations (alloc_count.h): each pass prints "alloc MODE/P A F", the allocations and frees inside the calls of
 * the real-time loop (fmi3DoStep, fmi3GetFloat64, fmi3SetFloat64, fmi3GetInt32, fmi3GetBoolean,
 * fmi3EnterEventMode, fmi3UpdateDiscreteStates, fmi3EnterStepMode); a snapshot prints "alloc MODE/control A F" of
 * fmi3GetFMUState and fmi3DeserializeFMUState, which allocate a state and so show that the counter counts.
 * "alloc unavailable" where the counter is not (Windows).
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
static unsigned vbool[MAXV];

static int host_job_key(const char *key, const char *rest) {
    if (!strcmp(key, "booleans")) {
        nbool = references(rest, vbool);
        return 1;
    }
    if (strcmp(key, "modes")) return 0;
    char word[16];
    int used = 0;
    nmodes = 0;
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

#define FUNCTIONS(X)               \
    X(fmi3InstantiateCoSimulation) \
    X(fmi3FreeInstance)            \
    X(fmi3EnterInitializationMode) \
    X(fmi3ExitInitializationMode)  \
    X(fmi3SetFloat64)              \
    X(fmi3GetFloat64)              \
    X(fmi3GetInt32)                \
    X(fmi3GetBoolean)              \
    X(fmi3DoStep)                  \
    X(fmi3EnterEventMode)          \
    X(fmi3UpdateDiscreteStates)    \
    X(fmi3EnterStepMode)           \
    X(fmi3Terminate)
#define STATES(X)                 \
    X(fmi3GetFMUState)            \
    X(fmi3SetFMUState)            \
    X(fmi3FreeFMUState)           \
    X(fmi3SerializedFMUStateSize) \
    X(fmi3SerializeFMUState)      \
    X(fmi3DeserializeFMUState)

#define DECLARE(f) static f##TYPE *f = NULL;
FUNCTIONS(DECLARE)
STATES(DECLARE)

static int load_functions(Library lib) {
    FUNCTIONS(LOAD_FUNCTION)
    if (snapshot_at) {
        STATES(LOAD_FUNCTION)
    }
    return 1;
}

static Mode mode = PLAIN;   /* of the lifecycle running */
static long repetition = 0; /* R */

/* --- one communication step --------------------------------------------------------------------- */

/* Event mode at time t [s] of step k: discrete states updated until none needs an update, back to step mode. */
static int event_mode(fmi3Instance c, long k, int enter) {
    if (enter) RT(fmi3EnterEventMode(c), k);
    fmi3Boolean again = fmi3True, terminate = fmi3False, nominals, values, defined;
    fmi3Float64 next;
    for (int iterations = 0; again; iterations++) {
        if (iterations == 100) {
            printf("FAIL event iteration at step %ld does not end\n", k);
            return 0;
        }
        RT(fmi3UpdateDiscreteStates(c, &again, &terminate, &nominals, &values, &defined, &next), k);
        if (terminate) {
            printf("FAIL the FMU asked to terminate in event mode at step %ld\n", k);
            return 0;
        }
    }
    RT(fmi3EnterStepMode(c), k);
    return 1;
}

/* From t_k to t_k+1 in pass `pass`: fmi3DoStep until the FMU reaches t_k+1, each event it reports handled. */
static int step(fmi3Instance c, long k, int pass) {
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
        if (mode != PLAIN && (event || early)) {
            printf("event %s %d %ld %ld %a %d\n", MODE_NAMES[mode], pass, repetition, k, early ? last : end,
                   early ? 1 : 0);
            if (!event_mode(c, k, 1)) return 0;
        }
        if (!early) return 1;
        t = last;
    }
}

/* --- the passes ----------------------------------------------------------------------------------- */

static fmi3FMUState saved = NULL;
static fmi3Byte *serialized = NULL;
static size_t serialized_size = 0;
static AllocCount control = {0, 0};

/* fmi3GetFMUState and its serialisation at t_K: the allocations of the state copy are the control, not the
 * pass's. */
static int take_snapshot(fmi3Instance c, long k) {
    control.allocations = control.frees = 0;
    if (!ok(COUNTED_APART(control, fmi3GetFMUState(c, &saved)), "fmi3GetFMUState", k)) return 0;
    if (!ok(fmi3SerializedFMUStateSize(c, saved, &serialized_size), "fmi3SerializedFMUStateSize", k)) return 0;
    serialized = (fmi3Byte *)realloc(serialized, serialized_size);
    return ok(fmi3SerializeFMUState(c, saved, serialized, serialized_size), "fmi3SerializeFMUState", k);
}

/* The row of t_k: the inputs set, the outputs read and printed. */
static int communication_point(fmi3Instance c, long k, int pass) {
    fmi3Float64 y[MAXV];
    fmi3Int32 n[MAXV];
    fmi3Boolean b[MAXV];
    if (nin) RT(fmi3SetFloat64(c, vin, nin, input_row(k), nin), k);
    RT(fmi3GetFloat64(c, vout, nout, y, nout), k);
    if (nint) RT(fmi3GetInt32(c, vint, nint, n, nint), k);
    if (nbool) RT(fmi3GetBoolean(c, vbool, nbool, b, nbool), k);
    printf("cs %s %d %ld %ld %a", MODE_NAMES[mode], pass, repetition, k, (double)k * h);
    print_hex(y, nout);
    for (size_t i = 0; i < nint; i++) printf(" %d", (int)n[i]);
    for (size_t i = 0; i < nbool; i++) printf(" %d", b[i] ? 1 : 0);
    printf("\n");
    return finite_outputs(y, nout, k, "");
}

static void print_count(const char *what, AllocCount count) {
    if (ALLOC_COUNTED) printf("alloc %s/%s %ld %ld\n", MODE_NAMES[mode], what, count.allocations, count.frees);
    else printf("alloc unavailable\n");
}

/* Steps from .. steps - 1 of pass `pass` (pass 0 takes the snapshot at its step), the allocations counted. */
static int run_pass(fmi3Instance c, long from, int pass) {
    alloc_count_reset();
    for (long k = from; k < steps; k++) {
        if (pass == 0 && snapshot_at && k == snapshot_at && !take_snapshot(c, k)) return 0;
        if (!communication_point(c, k, pass) || !step(c, k, pass)) return 0;
    }
    char what[8];
    snprintf(what, sizeof what, "%d", pass);
    print_count(what, alloc_counted);
    return 1;
}

static fmi3Instance instantiate(void) {
    return fmi3InstantiateCoSimulation("host", guid, resources, fmi3False, logging ? fmi3True : fmi3False,
                                       mode != PLAIN, mode == EARLY, NULL, 0, NULL, logger, NULL);
}

/* The passes 1 and 2 from the snapshot: fmi3SetFMUState on `c`, fmi3DeserializeFMUState into a fresh instance. */
static int restored_passes(fmi3Instance c) {
    if (!ok(fmi3SetFMUState(c, saved), "fmi3SetFMUState", snapshot_at) || !run_pass(c, snapshot_at, 1)) return 0;
    fmi3Instance fresh = instantiate();
    if (!fresh) {
        printf("FAIL fmi3InstantiateCoSimulation of the fresh instance returned NULL\n");
        return 0;
    }
    fmi3FMUState state = NULL;
    if (!ok(COUNTED_APART(control, fmi3DeserializeFMUState(fresh, serialized, serialized_size, &state)),
            "fmi3DeserializeFMUState", snapshot_at))
        return 0;
    print_count("control", control);
    if (!ok(fmi3SetFMUState(fresh, state), "fmi3SetFMUState", snapshot_at) ||
        !ok(fmi3FreeFMUState(fresh, &state), "fmi3FreeFMUState", snapshot_at) || !run_pass(fresh, snapshot_at, 2) ||
        !ok(fmi3Terminate(fresh), "fmi3Terminate", steps))
        return 0;
    fmi3FreeInstance(fresh);
    return ok(fmi3FreeFMUState(c, &saved), "fmi3FreeFMUState", steps);
}

/* Load, instantiate, initialise, run (and restore), free, unload in the lifecycle's mode: 0, or the exit code of
 * what failed. */
static int lifecycle(void) {
    Library lib = load(library);
    if (!lib) {
        printf("FAIL cannot load %s: %s\n", library, load_error());
        return 4;
    }
    if (!load_functions(lib)) return 3;
    fmi3Instance c = instantiate();
    if (!c) {
        printf("fmi3InstantiateCoSimulation returned NULL\n");
        if (!strcmp(null_mode, "fail")) return 10;
        unload(lib);
        return -1; /* stop, successfully */
    }
    if (npar) CHECK(fmi3SetFloat64(c, vpar, npar, par, npar), -1, 5)
    CHECK(fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), -1, 6)
    CHECK(fmi3ExitInitializationMode(c), -1, 6)
    if (mode != PLAIN && !event_mode(c, -1, 0)) return 6; /* with event mode, initialisation ends in it */
    if (!run_pass(c, 0, 0)) return 9;
    if (snapshot_at && !restored_passes(c)) return 13;
    CHECK(fmi3Terminate(c), steps, 12)
    fmi3FreeInstance(c);
    unload(lib);
    return 0;
}

/* Repetition r: a lifecycle in each mode of the job. */
static int modes_of_repetition(long r) {
    repetition = r;
    for (size_t m = 0; m < nmodes; m++) {
        mode = modes[m];
        int code = lifecycle();
        if (code) return code;
    }
    return 0;
}

int main(int argc, char **argv) {
    if (!job_of(argc, argv, "fmi3_host")) return 2;
    if (strcmp(interface_type, "cs") || !strcmp(null_mode, "continue")) {
        printf("FAIL interface %s, null %s: this host runs co-simulation (cs) only, and stops at a NULL instance\n",
               interface_type, null_mode);
        return 2;
    }
    return repetitions(modes_of_repetition);
}
