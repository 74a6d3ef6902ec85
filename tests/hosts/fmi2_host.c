/* A minimal FMI 2.0 co-simulation host in C, for the tests of FMUs in hosts that are not Python
 * (tests/test_hosts.py, tests/test_native_hosts.py). One source for Linux (dlopen) and Windows
 * (LoadLibrary; cross-compiled with mingw-w64 and run under wine).
 *
 *     fmi2_host JOBFILE
 *
 * JOBFILE is plain text, one "key value..." per line:
 *
 *     library   path of the FMU's binary (.so / .dll), rest of the line
 *     resources the resources URI passed to fmi2Instantiate, rest of the line
 *     guid      the GUID of modelDescription.xml, rest of the line
 *     steps N   number of fmi2DoStep calls (default 1000)
 *     step H    communication step size (default 1e-4); t_k = k * H
 *     repeat R  load, run, free and unload R times in one process (default 1)
 *     strict S  1: every status must be fmi2OK (default); 0: fmi2Warning is accepted too
 *     logging L loggingOn of fmi2Instantiate (default 0)
 *     null M    what to do when fmi2Instantiate returns NULL: "stop" (exit 0 after saying so) or
 *               "continue" (call a few functions on the NULL instance and print their status, as
 *               ecos does); "fail" (default): exit 10
 *     inputs VR...   value references of the Real inputs set before every step (may be empty)
 *     outputs VR...  value references of the Real outputs read every step
 *     u V...    one line per step k = 0, 1, ...: the input values; after the last line the last
 *               values are held (one "u" line = constant inputs)
 *
 * Every step k: fmi2SetReal(inputs, u_k), fmi2GetReal(outputs) printed as "y R K v1 v2 ..." with
 * %.17g, fmi2DoStep(t_k, H). Exit code 0 only if every status passed and every output is finite;
 * otherwise the failing call is printed ("FAIL ...") and the exit code is non-zero.
 */
#ifdef _WIN32
#define __USE_MINGW_ANSI_STDIO 1
#include <windows.h>
#else
#include <dlfcn.h>
#endif
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#define MAXV 64

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list args;
    (void)env, (void)name;
    va_start(args, message);
    printf("LOG [%d] %s: ", (int)status, category ? category : "");
    vprintf(message ? message : "", args);
    printf("\n");
    va_end(args);
    fflush(stdout);
}

static char library[4096], resources[4096], guid[512], null_mode[32] = "fail";
static long steps = 1000, repeat = 1;
static double h = 1e-4;
static int strict = 1, logging = 0;
static fmi2ValueReference vin[MAXV], vout[MAXV];
static size_t nin = 0, nout = 0, nrows = 0;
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
        else if (!strcmp(key, "steps")) steps = strtol(rest, NULL, 10);
        else if (!strcmp(key, "step")) h = strtod(rest, NULL);
        else if (!strcmp(key, "repeat")) repeat = strtol(rest, NULL, 10);
        else if (!strcmp(key, "strict")) strict = (int)strtol(rest, NULL, 10);
        else if (!strcmp(key, "logging")) logging = (int)strtol(rest, NULL, 10);
        else if (!strcmp(key, "null")) sscanf(rest, "%31s", null_mode);
        else if (!strcmp(key, "inputs") || !strcmp(key, "outputs")) {
            size_t n = numbers(rest, tmp, MAXV);
            fmi2ValueReference *dst = key[0] == 'i' ? vin : vout;
            for (size_t i = 0; i < n; i++) dst[i] = (fmi2ValueReference)tmp[i];
            *(key[0] == 'i' ? &nin : &nout) = n;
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
        } else {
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
    return 1;
}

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

#define GET(f)                               \
    f##TYPE *f = (f##TYPE *)symbol(lib, #f); \
    if (!f) {                                \
        printf("FAIL missing " #f "\n");     \
        return 3;                            \
    }

static int ok(fmi2Status status, const char *call, long k) {
    if (status == fmi2OK || (!strict && status == fmi2Warning)) return 1;
    printf("FAIL %s returned status %d at step %ld\n", call, (int)status, k);
    return 0;
}

#define CHECK(call, k, code) \
    if (!ok(call, #call, k)) return code;

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: fmi2_host JOBFILE\n");
        return 2;
    }
    if (!read_job(argv[1])) return 2;
    for (long r = 0; r < repeat; r++) {
        Library lib = load(library);
        if (!lib) {
            printf("FAIL cannot load %s: %s\n", library, load_error());
            return 4;
        }
        GET(fmi2Instantiate);
        GET(fmi2FreeInstance);
        GET(fmi2SetupExperiment);
        GET(fmi2EnterInitializationMode);
        GET(fmi2ExitInitializationMode);
        GET(fmi2SetReal);
        GET(fmi2GetReal);
        GET(fmi2DoStep);
        GET(fmi2Terminate);
        fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
        fmi2Component c =
            fmi2Instantiate("host", fmi2CoSimulation, guid, resources, &cb, fmi2False, logging ? fmi2True : fmi2False);
        fmi2Real y[MAXV] = {0};
        if (!c) {
            printf("fmi2Instantiate returned NULL\n");
            if (!strcmp(null_mode, "fail")) return 10;
            if (!strcmp(null_mode, "continue")) {
                fmi2Real u = nrows ? rows[0] : 0.0;
                printf("fmi2SetupExperiment -> %d\n", (int)fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0));
                printf("fmi2SetReal -> %d\n", (int)fmi2SetReal(c, vin, nin ? 1 : 0, &u));
                printf("fmi2GetReal -> %d\n", (int)fmi2GetReal(c, vout, nout ? 1 : 0, y));
                printf("fmi2DoStep -> %d\n", (int)fmi2DoStep(c, 0.0, h, fmi2True));
                fmi2FreeInstance(c);
            }
            unload(lib);
            return 0;
        }
        CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), -1, 5)
        CHECK(fmi2EnterInitializationMode(c), -1, 6)
        CHECK(fmi2ExitInitializationMode(c), -1, 6)
        for (long k = 0; k < steps; k++) {
            if (nin) {
                size_t row = (size_t)k < nrows ? (size_t)k : nrows - 1;
                CHECK(fmi2SetReal(c, vin, nin, rows + row * nin), k, 7)
            }
            CHECK(fmi2GetReal(c, vout, nout, y), k, 8)
            printf("y %ld %ld", r, k);
            for (size_t i = 0; i < nout; i++) {
                printf(" %.17g", y[i]);
                if (!isfinite(y[i])) {
                    printf("\nFAIL output %zu not finite at step %ld\n", i, k);
                    return 11;
                }
            }
            printf("\n");
            CHECK(fmi2DoStep(c, (double)k * h, h, fmi2True), k, 9)
        }
        CHECK(fmi2Terminate(c), steps, 12)
        fmi2FreeInstance(c);
        unload(lib);
    }
    printf("done\n");
    fflush(stdout);
    return 0;
}
