/* What the C test hosts share whatever the FMI version: the job file, loading the FMU's binary (dlopen on Linux,
 * LoadLibrary on Windows), the status checks and the hexadecimal printing. Used by fmi2_host.c and fmi3_host.c, the
 * FMI 3.0 host, which includes it and alloc_count.h the same way and adds its FMI calls and keys.
 *
 * JOBFILE is plain text, one "key value..." per line:
 *
 *     library   path of the FMU's binary (.so / .dll), rest of the line
 *     resources the resources URI (FMI 3.0: the resources folder's path) passed to the instantiate function, rest of
 *               the line
 *     guid      the GUID (FMI 3.0: instantiation token) of modelDescription.xml, rest of the line
 *     interface cs (default) or me: co-simulation, or model exchange integrated by the host
 *     steps N   number of communication steps (default 1000)
 *     step H    communication step size [s] (default 1e-4); t_k = k * H
 *     repeat R  load, run, free and unload R times in one process (default 1)
 *     strict S  1: every status must be OK (default); 0: a warning is accepted too
 *     logging L loggingOn of the instantiate function (default 0)
 *     null M    what to do when the instantiate function returns NULL: "stop" (exit 0 after saying so) or
 *               "continue" (call a few functions on the NULL instance and print their status, as ecos does);
 *               "fail" (default): exit 10
 *     inputs VR...   value references of the Real inputs set every step (may be empty)
 *     outputs VR...  value references of the Real outputs read every step
 *     integers VR... value references of the Integer outputs read every step (may be empty)
 *     parameter VR V one line a Real parameter: VR set to V after instantiation, before initialisation mode
 *     switch VR B    one line a Boolean parameter (B 0 or 1), set with the Real ones
 *     u V...    one line per step k = 0, 1, ...: the input values; after the last line the last values are held
 *               (one "u" line = constant inputs)
 *     snapshot K   take the FMU state at t_K, run to the end, restore it and run t_K ... again (0: no snapshot)
 *     prefix P  the FMI functions' names begin with P (FMI2_FUNCTION_PREFIX / FMI3_FUNCTION_PREFIX: several FMUs
 *               linked into one library), rest of the line; default none
 *
 * Model exchange only:
 *
 *     states N      number of continuous states (numberOfContinuousStates)
 *     indicators N  number of event indicators (numberOfEventIndicators)
 *     substeps S    integrator steps per communication step (default 4)
 *     interpolate I 0 (default): input row k is held over [t_k, t_k+1) and set in event mode at t_k; 1: the inputs
 *                   are linear between the rows, set at every evaluation (continuous inputs only)
 *
 * A host may read keys of its own: it defines HOST_JOB_KEY(key, rest) before including this file, true for a key
 * it took. Any other key fails the job.
 */
#ifndef RDOB_HOST_COMMON_H
#define RDOB_HOST_COMMON_H

#ifdef _WIN32
#define __USE_MINGW_ANSI_STDIO 1
#include <windows.h>
#else
#include <dlfcn.h>
#endif
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAXV 64

#ifndef HOST_JOB_KEY
#define HOST_JOB_KEY(key, rest) 0 /* no keys of the host's own */
#endif

/* --- the job ---------------------------------------------------------------------------------- */

static char library[4096], resources[4096], guid[512], null_mode[32] = "fail", interface_type[8] = "cs";
static char function_prefix[64] = "";
static long steps = 1000, repeat = 1, snapshot_at = 0, substeps = 4;
static double h = 1e-4;
static int strict = 1, logging = 0, interpolate = 0, me = 0; /* me: interface me */
static unsigned vin[MAXV], vout[MAXV], vint[MAXV], vpar[MAXV];
static double par[MAXV]; /* [the parameter's unit] */
static unsigned vswitch[MAXV];
static int switches[MAXV];
static size_t nswitch = 0;
static size_t nin = 0, nout = 0, nint = 0, npar = 0, nx = 0, nz = 0, nrows = 0;
static double *rows = NULL; /* nrows x nin */

static void rest_of_line(char *dst, size_t size, const char *src) {
    while (*src == ' ') src++;
    snprintf(dst, size, "%s", src);
    size_t n = strlen(dst);
    while (n && (dst[n - 1] == '\n' || dst[n - 1] == '\r')) dst[--n] = 0;
}

static size_t numbers(const char *s, double *out, size_t max) {
    size_t n = 0;
    char *end;
    for (;;) {
        double v = strtod(s, &end);
        if (end == s || n == max) return n;
        out[n++] = v;
        s = end;
    }
}

/* A list of value references ("inputs", "outputs", "integers"). */
static size_t references(const char *rest, unsigned *dst) {
    double tmp[MAXV];
    size_t n = numbers(rest, tmp, MAXV);
    for (size_t i = 0; i < n; i++) dst[i] = (unsigned)tmp[i];
    return n;
}

static int read_job(const char *path) {
    FILE *f = fopen(path, "r");
    if (!f) {
        printf("FAIL cannot open %s\n", path);
        return 0;
    }
    static char line[1 << 16];
    size_t cap = 0;
    double tmp[MAXV];
    while (fgets(line, sizeof line, f)) {
        char key[32] = "";
        int at = 0;
        if (sscanf(line, "%31s%n", key, &at) != 1) continue;
        const char *rest = line + at;
        if (!strcmp(key, "library")) rest_of_line(library, sizeof library, rest);
        else if (!strcmp(key, "resources")) rest_of_line(resources, sizeof resources, rest);
        else if (!strcmp(key, "guid")) rest_of_line(guid, sizeof guid, rest);
        else if (!strcmp(key, "prefix")) rest_of_line(function_prefix, sizeof function_prefix, rest);
        else if (!strcmp(key, "interface")) sscanf(rest, "%7s", interface_type);
        else if (!strcmp(key, "steps")) steps = strtol(rest, NULL, 10);
        else if (!strcmp(key, "step")) h = strtod(rest, NULL);
        else if (!strcmp(key, "repeat")) repeat = strtol(rest, NULL, 10);
        else if (!strcmp(key, "strict")) strict = (int)strtol(rest, NULL, 10);
        else if (!strcmp(key, "logging")) logging = (int)strtol(rest, NULL, 10);
        else if (!strcmp(key, "null")) sscanf(rest, "%31s", null_mode);
        else if (!strcmp(key, "snapshot")) snapshot_at = strtol(rest, NULL, 10);
        else if (!strcmp(key, "states")) nx = (size_t)strtol(rest, NULL, 10);
        else if (!strcmp(key, "indicators")) nz = (size_t)strtol(rest, NULL, 10);
        else if (!strcmp(key, "substeps")) substeps = strtol(rest, NULL, 10);
        else if (!strcmp(key, "interpolate")) interpolate = (int)strtol(rest, NULL, 10);
        else if (!strcmp(key, "inputs")) nin = references(rest, vin);
        else if (!strcmp(key, "outputs")) nout = references(rest, vout);
        else if (!strcmp(key, "integers")) nint = references(rest, vint);
        else if (!strcmp(key, "parameter")) {
            if (npar == MAXV || numbers(rest, tmp, 2) != 2) {
                printf("FAIL parameter line %zu: not \"parameter VR VALUE\" or more than %d\n", npar + 1, MAXV);
                return 0;
            }
            vpar[npar] = (unsigned)tmp[0], par[npar++] = tmp[1];
        } else if (!strcmp(key, "switch")) {
            if (nswitch == MAXV || numbers(rest, tmp, 2) != 2) {
                printf("FAIL switch line %zu: not \"switch VR 0|1\" or more than %d\n", nswitch + 1, MAXV);
                return 0;
            }
            vswitch[nswitch] = (unsigned)tmp[0], switches[nswitch++] = tmp[1] != 0.0;
        } else if (!strcmp(key, "u")) {
            if (numbers(rest, tmp, MAXV) != nin) {
                printf("FAIL u row %zu: not %zu values\n", nrows, nin);
                return 0;
            }
            if (nrows == cap) {
                cap = cap ? 2 * cap : 1024;
                rows = (double *)realloc(rows, cap * (nin ? nin : 1) * sizeof(double));
            }
            memcpy(rows + nrows * nin, tmp, nin * sizeof(double));
            nrows++;
        } else if (!HOST_JOB_KEY(key, rest)) {
            printf("FAIL unknown job key %s\n", key);
            return 0;
        }
    }
    fclose(f);
    if (!library[0] || !guid[0]) {
        printf("FAIL job needs library and guid\n");
        return 0;
    }
    if (nin && !nrows) {
        printf("FAIL inputs without u rows\n");
        return 0;
    }
    if (strcmp(interface_type, "cs") && strcmp(interface_type, "me")) {
        printf("FAIL interface %s is neither cs nor me\n", interface_type);
        return 0;
    }
    me = !strcmp(interface_type, "me");
    if (nx > MAXV || nz > MAXV || substeps < 1 || snapshot_at < 0 || snapshot_at >= steps) {
        printf("FAIL states/indicators above %d, substeps < 1 or snapshot not in [0, steps)\n", MAXV);
        return 0;
    }
    return 1;
}

/* Input row k (the last row after the last). */
static const double *input_row(long k) { return rows + ((size_t)k < nrows ? (size_t)k : nrows - 1) * nin; }

/* --- the FMU's binary --------------------------------------------------------------------------- */

#ifdef _WIN32
typedef HMODULE Library;
static Library load(const char *path) { return LoadLibraryA(path); }
static void *symbol(Library lib, const char *name) { return (void *)GetProcAddress(lib, name); }
static void unload(Library lib) { FreeLibrary(lib); }
static const char *load_error(void) {
    static char text[64];
    snprintf(text, sizeof text, "LoadLibrary error %lu", (unsigned long)GetLastError());
    return text;
}
#else
typedef void *Library;
static Library load(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *symbol(Library lib, const char *name) { return dlsym(lib, name); }
static void unload(Library lib) { dlclose(lib); }
static const char *load_error(void) { return dlerror(); }
#endif

/* The FMI function `name` of the library: its name after the job's prefix. */
static void *fmi_function(Library lib, const char *name) {
    char full[256];
    snprintf(full, sizeof full, "%s%s", function_prefix, name);
    return symbol(lib, full);
}

/* Load `f` (a pointer of the FMI headers' type fTYPE, declared by the host) from the library, or return 0. */
#define LOAD_FUNCTION(f)                           \
    if (!(f = (f##TYPE *)fmi_function(lib, #f))) { \
        printf("FAIL missing " #f "\n");           \
        return 0;                                  \
    }

/* --- statuses and printing ---------------------------------------------------------------------- */

/* OK is 0 and Warning 1 in FMI 2.0 and 3.0 alike. */
static int ok(int status, const char *call, long k) {
    if (status == 0 || (!strict && status == 1)) return 1;
    printf("FAIL %s returned status %d at step %ld\n", call, status, k);
    return 0;
}

#define CHECK(call, k, code) \
    if (!ok(call, #call, k)) return code;

/* A call of the real-time loop: its allocations counted (alloc_count.h, included first), a failing status ends
 * the run (return 0). */
#define RT(call, k)                                 \
    do {                                            \
        if (!ok(COUNTED(call), #call, k)) return 0; \
    } while (0)

/* Values as " %a" (every bit, for comparisons bit for bit). */
static void print_hex(const double *v, size_t n) {
    for (size_t i = 0; i < n; i++) printf(" %a", v[i]);
}

/* The outputs y_0 ... y_n-1 of step k are finite: 1, or 0 after saying which is not (`prefix` before it). */
static int finite_outputs(const double *y, size_t n, long k, const char *prefix) {
    for (size_t i = 0; i < n; i++)
        if (!isfinite(y[i])) {
            printf("%sFAIL output %zu not finite at step %ld\n", prefix, i, k);
            return 0;
        }
    return 1;
}

/* --- the run ------------------------------------------------------------------------------------ */

/* The job of the command line `host JOBFILE` read: 1, or 0 after saying what is wrong. */
static int job_of(int argc, char **argv, const char *host) {
    if (argc == 2) return read_job(argv[1]);
    fprintf(stderr, "usage: %s JOBFILE\n", host);
    return 0;
}

/* Every repetition r of the job: lifecycle(r) is 0 to go on, -1 to stop successfully, else the exit code; "done"
 * after the last. */
static int repetitions(int (*lifecycle)(long r)) {
    for (long r = 0; r < repeat; r++) {
        int code = lifecycle(r);
        if (code == -1) return 0;
        if (code) return code;
    }
    printf("done\n");
    fflush(stdout);
    return 0;
}

#endif
