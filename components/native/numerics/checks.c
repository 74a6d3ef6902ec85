/* Parameter checks, same tests and messages as components/model/validation.py. */
#include "portable.h"

#include <math.h>

#include "checks.h"

int check_finite(Instance *inst, const char *name, double value) {
    if (isfinite(value)) return 1;
    return refuse(inst, "%s = %s is not finite", name, nonfinite_text(value));
}

int check_positive(Instance *inst, const char *name, double value) {
    if (!check_finite(inst, name, value)) return 0;
    if (value > 0.0) return 1;
    return refuse(inst, "%s = %g must be > 0", name, value);
}

int check_non_negative(Instance *inst, const char *name, double value) {
    if (!check_finite(inst, name, value)) return 0;
    if (value >= 0.0) return 1;
    return refuse(inst, "%s = %g must be >= 0", name, value);
}

int check_in_range(Instance *inst, const char *name, double value, double low, double high) {
    if (!check_finite(inst, name, value)) return 0;
    if (low <= value && value <= high) return 1;
    return refuse(inst, "%s = %g must be in [%g, %g]", name, value, low, high);
}

int check_greater(Instance *inst, const char *name, double value, const char *other_name, double other) {
    if (!check_finite(inst, name, value)) return 0;
    if (value > other) return 1;
    return refuse(inst, "%s = %g must be > %s = %g", name, value, other_name, other);
}

double snapped_step(double dt) {
    if (!(dt >= 1e-10 && dt < 1e11)) return dt;
    double scale = 1.0;
    while (dt * scale < 1e11) scale *= 10.0;
    return nearbyint(dt * scale) / scale; /* half to even, as Python's round() */
}
