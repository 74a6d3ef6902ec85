/* The front library, version-neutral part: fmi_front.h. */
#include "portable.h"

#include "fmi_front.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

const Variable VARIABLES[N_VARIABLES] = {
#define ROW(vr, name, type, causality, start) {name, type, causality, start},
    MODEL_VARIABLES(ROW)
#undef ROW
};

const char *const CATEGORIES[N_CATEGORIES] = {"logStatusWarning", "logStatusDiscard", "logStatusError",
                                              "logStatusFatal",   "logAll",           "logEvents"};

int category_index(const char *name) {
    for (int j = 0; j < N_CATEGORIES; j++)
        if (name && strcmp(name, CATEGORIES[j]) == 0) return j;
    return -1;
}

/* --- logging ------------------------------------------------------------------------------------ */

/* "<instance>: <message><tail>" at the given status and category. */
static void emit_named(Instance *inst, int status, int category, const char *tail, const char *format, va_list args) {
    char message[2048], line[2400];
    vsnprintf(message, sizeof message, format, args);
    snprintf(line, sizeof line, "%s: %s%s", head_of(inst)->name, message, tail);
    emit(inst, status, CATEGORIES[category], line);
}

int refuse(Instance *inst, const char *format, ...) {
    char tail[64];
    snprintf(tail, sizeof tail, " (t = %.6g s)", time_now(inst));
    va_list args;
    va_start(args, format);
    emit_named(inst, STATUS_ERROR, LOG_ERROR, tail, format, args);
    va_end(args);
    return 0;
}

void log_message(Instance *inst, int category, const char *format, ...) {
    if (!logging_wanted(inst, category)) return;
    va_list args;
    va_start(args, format);
    emit_named(inst, STATUS_OK, category, "", format, args);
    va_end(args);
}

int logging_wanted(Instance *inst, int category) {
    const Head *head = head_of(inst);
    return head->logging_on && (head->categories[category] || head->categories[LOG_ALL]);
}

int choose_categories(Instance *inst, int on, size_t n, const char *const names[], const char *call) {
    int chosen[N_CATEGORIES] = {0};
    for (size_t i = 0; i < n; i++) {
        int found = category_index(names[i]);
        if (found < 0) return refuse(inst, "%s: unknown log category '%s'", call, names[i] ? names[i] : "(null)");
        chosen[found] = 1;
    }
    Head *head = head_of(inst);
    head->logging_on = on;
    for (int j = 0; j < N_CATEGORIES; j++) head->categories[j] = n == 0 || chosen[j];
    return 1;
}

/* --- checks ------------------------------------------------------------------------------------- */

const char *nonfinite_text(double value) { return isnan(value) ? "nan" : value > 0.0 ? "inf" : "-inf"; }

int check_array(Instance *inst, const void *p, size_t n, const char *what) {
    if (n > 0 && !p) return refuse(inst, "%s is NULL with %u value reference(s)", what, (unsigned)n);
    return 1;
}

int check_vr(Instance *inst, unsigned vr, VarType type, const char *call) {
    if (vr >= N_VARIABLES) return refuse(inst, "%s: value reference %u is not a variable of %s", call, vr, MODEL_NAME);
    if (VARIABLES[vr].type != type)
        return refuse(inst, "%s: variable '%s' (value reference %u) is a %s, not a %s", call, VARIABLES[vr].name, vr,
                      TYPE_NAMES[VARIABLES[vr].type], TYPE_NAMES[type]);
    return 1;
}

const Variable *settable(Instance *inst, unsigned vr, VarType type, double value, int parameters_open,
                         const char *call) {
    if (!check_vr(inst, vr, type, call)) return NULL;
    const Variable *var = &VARIABLES[vr];
    if (var->causality == OUTPUT) return refuse(inst, "%s: '%s' is an output and cannot be set", call, var->name), NULL;
    if (var->causality == PARAMETER && !parameters_open)
        return refuse(inst, "%s: parameter '%s' is fixed, it cannot be set to %g after initialisation", call, var->name,
                      value),
               NULL;
    return var;
}

int check_step(Instance *inst, double t, double h) {
    if (!(h > 0.0 && h <= DBL_MAX)) return refuse(inst, "step size dt = %g must be a finite number > 0", h);
    double t_now = time_now(inst);
    if (!isfinite(t) || fabs(t - t_now) > 1e-3 * h + 1e-12 * fabs(t_now))
        return refuse(
            inst, "communication point %.17g s does not continue from t = %.17g s (a step cannot skip or repeat time)",
            t, t_now);
    return 1;
}
