/* Parameter checks shared by the models (components/model/validation.py): each
 * refuses through refuse() naming the parameter, its value and the allowed
 * range, and returns 0; 1 when the value is fine. */
#ifndef RDOB_CHECKS_H
#define RDOB_CHECKS_H

#include "model.h"

int check_finite(Instance *inst, const char *name, double value);
int check_positive(Instance *inst, const char *name, double value);
int check_non_negative(Instance *inst, const char *name, double value);
int check_in_range(Instance *inst, const char *name, double value, double low, double high);
int check_greater(Instance *inst, const char *name, double value, const char *other_name, double other);

/* dt rounded to 12 significant digits (components.model.validation.snapped_step). */
double snapped_step(double dt);

#endif
