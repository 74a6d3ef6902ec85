/* The front library: what every FMI front of rdob-cosim shares, whatever its FMI version. A front
 * (fmi2_glue.c for the native FMUs, components/fmi/fmi2_shim.c before pythonfmu's runtime) owns its
 * struct Instance and its state machine; this library owns the variable table, the log categories
 * and the checks that refuse a call with one line naming the variable, the value and the time.
 *
 * Version-neutral on purpose: nothing here names an fmi2 type, so an FMI 3.0 front links the
 * same fmi_front.c and brings its own version part beside it. FMI 2.0's part, shared by both
 * FMI 2.0 fronts, is fmi2_front.h/.c (the logger callback, the call checks, the stubs).
 *
 * variables.h, generated per model (components/packaging/native_build.py), gives MODEL_NAME,
 * N_VARIABLES and MODEL_VARIABLES, the table this library compiles. */
#ifndef RDOB_FMI_FRONT_H
#define RDOB_FMI_FRONT_H

#include <stdarg.h>
#include <stddef.h>

#include "variables.h"

typedef struct Instance Instance; /* the front's */

/* --- the variable table ------------------------------------------------------------------------ */

typedef enum { REAL, INTEGER, BOOLEAN } VarType;
typedef enum { PARAMETER, INPUT, OUTPUT, LOCAL } Causality; /* LOCAL: ME states, derivatives */
typedef struct {
    const char *name;
    VarType type;
    Causality causality;
    double start;
} Variable;

/* Indexed by value reference (native_build.py checks that they are 0 .. N_VARIABLES - 1). */
extern const Variable VARIABLES[N_VARIABLES];

/* The types' names in the front's FMI version, for messages; from the version part. */
extern const char *const TYPE_NAMES[];

/* --- statuses and log categories ------------------------------------------------------------- */

/* The statuses this library reports; FMI 2.0 and 3.0 number them alike. */
enum { STATUS_OK = 0, STATUS_ERROR = 3 };

enum { LOG_WARNING, LOG_DISCARD, LOG_ERROR, LOG_FATAL, LOG_ALL, LOG_EVENTS, N_CATEGORIES };
extern const char *const CATEGORIES[N_CATEGORIES];

/* The index of a log category name, or -1 for a name this FMU does not know. */
int category_index(const char *name);

/* The instance's name and which messages its importer asked for: a member of every front's
 * instance, found by head_of. */
typedef struct {
    char name[256];
    int logging_on;
    int categories[N_CATEGORIES];
} Head;

/* --- provided by the front ---------------------------------------------------------------------- */

Head *head_of(Instance *inst);

/* The instance's time [s], for a refusal's message. */
double time_now(const Instance *inst);

/* --- provided by the FMI version's part -------------------------------------------------------- */

/* Hand one finished line to the importer's logger (status as STATUS_*, category a name). */
void emit(Instance *inst, int status, const char *category, const char *text);

/* --- provided by this library ------------------------------------------------------------------- */

#if defined(__GNUC__)
#define PRINTF_LIKE(format_index) __attribute__((format(printf, format_index, format_index + 1)))
#else
#define PRINTF_LIKE(format_index)
#endif

/* Report a refusal: "<instance>: <message> (t = ... s)" at the error status, whether logging
 * is on or off (an error nobody can read helps no one). Returns 0 so that `return refuse(...)`
 * reads. */
int refuse(Instance *inst, const char *format, ...) PRINTF_LIKE(2);

/* "<instance>: <message>" of the given category (LOG_EVENTS, LOG_ALL) at the OK status, only when
 * the importer asked for it. */
void log_message(Instance *inst, int category, const char *format, ...) PRINTF_LIKE(3);

/* Whether the importer asked for messages of this category. */
int logging_wanted(Instance *inst, int category);

/* Logging on or off, and which categories (none named: all); refuses an unknown name in the
 * call `call`, and then changes nothing. */
int choose_categories(Instance *inst, int on, size_t n, const char *const names[], const char *call);

/* Python's repr of a non-finite float ("nan", "inf", "-inf"); glibc may print "-nan". */
const char *nonfinite_text(double value);

/* An array argument `what` of n values: NULL is refused when n > 0. */
int check_array(Instance *inst, const void *p, size_t n, const char *what);

/* A value reference `vr` of a get or set of the given type in the call `call`. */
int check_vr(Instance *inst, unsigned vr, VarType type, const char *call);

/* The variable that a set of `value` in the call `call` may change, or NULL after refusing:
 * an output, or a fixed parameter (parameters_open 0: after initialisation), is not set. */
const Variable *settable(Instance *inst, unsigned vr, VarType type, double value, int parameters_open,
                         const char *call);

/* A step of h [s] from communication point t, where the instance stands at time_now. */
int check_step(Instance *inst, double t, double h);

#endif
