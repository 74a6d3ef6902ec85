/* FMI 2.0 co-simulation front for pythonfmu's runtime (rdob-cosim).
 *
 * pythonfmu 0.7.0 reports every Python exception as fmi2Fatal and a refused
 * doStep as fmi2Discard. Our FMUs refuse bad inputs, parameters and step
 * sizes on purpose (exception class `Refused`, or a message logged with
 * status error); this layer forwards every call to the runtime, shipped
 * beside it as pythonfmu-export.so, and reports such refusals as fmi2Error.
 * It also loads the runtime with RTLD_NOW, so a host without libpython gets
 * a readable message from fmi2Instantiate instead of a crash later (naming
 * the variables to set, since the FMU's recipient may not have rdob), and
 * answers calls on the NULL instance such a host may go on with (ecos does)
 * with fmi2Error instead of dereferencing it.
 *
 * In a host that is not itself Python (libpython preloaded, `rdob host-env`)
 * pythonfmu's runtime would start the interpreter and run Py_Finalize when it
 * is unloaded. Finalising an interpreter that imported scipy corrupts the
 * heap (scipy's _uarray module frees memory that the final garbage
 * collection still reads): an intermittent segfault at exit, after the
 * results are written. So this front starts the interpreter itself
 * (without signal handlers) before the runtime's first fmi2Instantiate; the
 * runtime then finds it running and never finalises it. It lives until the
 * process exits.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions outer;   /* the importer's callbacks */
    fmi2CallbackFunctions mine;    /* ours, handed to the runtime */
    int refused;
} Shim;

#define FUNCTIONS(X) X(GetTypesPlatform) X(GetVersion) X(SetDebugLogging) X(Instantiate) \
    X(FreeInstance) X(SetupExperiment) X(EnterInitializationMode) X(ExitInitializationMode) \
    X(Terminate) X(Reset) X(GetReal) X(GetInteger) X(GetBoolean) X(GetString) X(SetReal) \
    X(SetInteger) X(SetBoolean) X(SetString) X(GetFMUstate) X(SetFMUstate) X(FreeFMUstate) \
    X(SerializedFMUstateSize) X(SerializeFMUstate) X(DeSerializeFMUstate) \
    X(GetDirectionalDerivative) X(SetRealInputDerivatives) X(GetRealOutputDerivatives) \
    X(DoStep) X(CancelStep) X(GetStatus) X(GetRealStatus) X(GetIntegerStatus) \
    X(GetBooleanStatus) X(GetStringStatus)

static struct {
#define FIELD(name) fmi2##name##TYPE *name;
    FUNCTIONS(FIELD)
#undef FIELD
} R;
static void *runtime = NULL;
static void (*finalize_runtime)(void) = NULL;
static char load_error[2048] = "";
static void start_python(void);

/* pythonfmu 0.7.0's runtime keeps its interpreter state in a namespace-scope
 * std::shared_ptr and resets it again from a destructor function
 * (finalizePythonInterpreter, run by _dl_fini). Its C++ libraries make it
 * unloadable (it stays mapped after dlclose), so at exit the C++ static
 * destructors destroy that shared_ptr first and _dl_fini then resets the
 * destroyed one: a reference count decremented in freed memory, which
 * corrupts the heap ("corrupted double-linked list" in libgfortran's fini,
 * about 1 exit in 60 under load). Resetting it ourselves while it is alive
 * -- when this front is unloaded, and from an atexit handler registered
 * after the runtime was loaded, so that it runs before the runtime's static
 * destructors -- leaves both later resets a no-op on an empty pointer. */
static void release_runtime_state(void) {
    if (finalize_runtime) finalize_runtime();
}

static int load_runtime(void) {
    if (runtime) return 1;
    Dl_info self;
    char path[4096];
    if (!dladdr((void *)&load_runtime, &self) || !self.dli_fname) {
        snprintf(load_error, sizeof load_error, "cannot locate the FMU's own binary");
        return 0;
    }
    snprintf(path, sizeof path, "%s", self.dli_fname);
    char *slash = strrchr(path, '/');
    snprintf(slash ? slash + 1 : path, sizeof path - (slash ? (size_t)(slash + 1 - path) : 0),
             "pythonfmu-export.so");
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        snprintf(load_error, sizeof load_error,
                 "this FMU runs Python code and needs libpython loaded in the host process: set "
                 "LD_PRELOAD=<path to libpython3.x.so of a Python with numpy and scipy>, "
                 "PYTHONHOME=<that Python's prefix>, PYTHONPATH=<its site-packages> "
                 "(rdob host-env prints them). %s", dlerror());
        return 0;
    }
#define LOAD(name) R.name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name); \
    if (!R.name) { snprintf(load_error, sizeof load_error, "runtime lacks fmi2" #name); return 0; }
    FUNCTIONS(LOAD)
#undef LOAD
    runtime = lib;
    finalize_runtime = (void (*)(void))dlsym(lib, "finalizePythonInterpreter");
    atexit(release_runtime_state);
    start_python();
    return 1;
}

/* Start the interpreter unless the host already runs one (see the top). */
static void start_python(void) {
    int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    void (*initialize)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "Py_InitializeEx");
    void *(*release_gil)(void) = (void *(*)(void))dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    if (!is_initialized || !initialize || !release_gil || is_initialized()) return;
    initialize(0);     /* 0: leave the host's signal handlers (Ctrl-C) alone */
    release_gil();     /* as the runtime does: its calls take the GIL per call */
}

/* A call on the NULL instance that a failed fmi2Instantiate returned. */
static fmi2Status no_instance(const char *function) {
    static int told = 0;
    if (!told++)
        fprintf(stderr, "FMU: %s called on the NULL instance of a failed fmi2Instantiate; this and every "
                "further call return fmi2Error, outputs are not computed%s%s\n", function,
                load_error[0] ? ". Cause: " : "", load_error);
    return fmi2Error;
}

/* fmpy and most importers unload an FMU's binary when its instance is freed;
 * take the runtime with it, or every instance leaves a copy mapped. */
__attribute__((destructor)) static void unload_runtime(void) {
    release_runtime_state();
    finalize_runtime = NULL;
    if (runtime) dlclose(runtime);
    runtime = NULL;
}

static void shim_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Shim *s = (Shim *)env;
    char text[8192];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    if (status == fmi2Error || strstr(text, "Refused(") || strstr(text, "InputError(")) {
        s->refused = 1;
        if (status == fmi2Fatal) status = fmi2Error;
    }
    if (s->outer.logger) s->outer.logger(s->outer.componentEnvironment, name, status, category, "%s", text);
}

static fmi2Status settle(Shim *s, fmi2Status status) {
    if (s->refused && (status == fmi2Fatal || status == fmi2Discard)) return fmi2Error;
    return status;
}

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                          fmi2String resources, const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn) {
    if (!load_runtime()) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Fatal, "logStatusFatal",
                              "%s", load_error);
        else
            fprintf(stderr, "%s: %s\n", instanceName ? instanceName : "FMU", load_error);
        return NULL;
    }
    Shim *s = (Shim *)calloc(1, sizeof(Shim));
    if (!s) return NULL;
    s->outer = *functions;
    s->mine = *functions;
    s->mine.logger = shim_logger;
    s->mine.componentEnvironment = s;
    s->inner = R.Instantiate(instanceName, fmuType, guid, resources, &s->mine, visible, loggingOn);
    if (!s->inner) { free(s); return NULL; }
    return s;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c) {
    Shim *s = (Shim *)c;
    if (!s || !runtime) return;
    R.FreeInstance(s->inner);
    free(s);
}

#define WRAP(name, params, args) \
    FMI2_Export fmi2Status fmi2##name params { \
        Shim *s = (Shim *)c; if (!s) return no_instance("fmi2" #name); \
        s->refused = 0; return settle(s, R.name args); }

WRAP(SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]), (s->inner, on, n, cat))
WRAP(SetupExperiment, (fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1),
     (s->inner, td, tol, t0, sd, t1))
WRAP(EnterInitializationMode, (fmi2Component c), (s->inner))
WRAP(ExitInitializationMode, (fmi2Component c), (s->inner))
WRAP(Terminate, (fmi2Component c), (s->inner))
WRAP(Reset, (fmi2Component c), (s->inner))
WRAP(GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (s->inner, vr, n, v))
WRAP(GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (s->inner, vr, n, v))
WRAP(GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (s->inner, vr, n, v))
WRAP(GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (s->inner, vr, n, v))
WRAP(SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (s->inner, vr, n, v))
WRAP(SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
     (s->inner, vr, n, v))
WRAP(SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
     (s->inner, vr, n, v))
WRAP(SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
     (s->inner, vr, n, v))
WRAP(GetFMUstate, (fmi2Component c, fmi2FMUstate *st), (s->inner, st))
WRAP(SetFMUstate, (fmi2Component c, fmi2FMUstate st), (s->inner, st))
WRAP(FreeFMUstate, (fmi2Component c, fmi2FMUstate *st), (s->inner, st))
WRAP(SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate st, size_t *n), (s->inner, st, n))
WRAP(SerializeFMUstate, (fmi2Component c, fmi2FMUstate st, fmi2Byte b[], size_t n), (s->inner, st, b, n))
WRAP(DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *st), (s->inner, b, n, st))
WRAP(GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
     const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]), (s->inner, u, nu, z, nz, dv, dz))
WRAP(SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
     const fmi2Real v[]), (s->inner, vr, n, o, v))
WRAP(GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
     fmi2Real v[]), (s->inner, vr, n, o, v))
WRAP(DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean keep), (s->inner, t, h, keep))
WRAP(CancelStep, (fmi2Component c), (s->inner))
WRAP(GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (s->inner, k, v))
WRAP(GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (s->inner, k, v))
WRAP(GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (s->inner, k, v))
WRAP(GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (s->inner, k, v))
WRAP(GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (s->inner, k, v))
