/* Reference source r(t) = offset + amplitude sin(2 pi f t + phase)
 * + step_height [t >= step_time] (components/model/sources.py Reference), t = t_k. */
#include "portable.h"

#include <math.h>

#include "checks.h"
#include "detmath.h"

#define PI 3.141592653589793 /* Python's math.pi */

struct ModelState {
    double amplitude, w, offset, phase, step_height, step_time;
};
const size_t model_state_size = sizeof(struct ModelState);
const size_t model_mutable_offset = sizeof(struct ModelState); /* a function of time only */

int model_setup(Instance *inst) {
    ModelState *m = state_of(inst);
    const double *v = vars(inst);
    if (!check_finite(inst, "amplitude", v[VR_amplitude]) || !check_non_negative(inst, "frequency", v[VR_frequency]) ||
        !check_finite(inst, "offset", v[VR_offset]) || !check_finite(inst, "phase", v[VR_phase]) ||
        !check_finite(inst, "step_height", v[VR_step_height]) ||
        !check_non_negative(inst, "step_time", v[VR_step_time]))
        return 0;
    m->amplitude = v[VR_amplitude];
    m->w = 2.0 * PI * v[VR_frequency];
    m->offset = v[VR_offset];
    m->phase = v[VR_phase];
    m->step_height = v[VR_step_height];
    m->step_time = v[VR_step_time];
    return 1;
}

void model_outputs(Instance *inst) {
    const ModelState *m = state_of(inst);
    double t = time_at(inst, 0);
    double r = m->offset + m->amplitude * detmath_sin(m->w * t + m->phase);
    vars(inst)[VR_y] = t >= m->step_time && m->step_height != 0.0 ? r + m->step_height : r;
}

int model_step(Instance *inst, long long n, double h) {
    (void)inst, (void)n, (void)h; /* a function of time only */
    return 1;
}

/* Model exchange: r(t) at the time fmi2SetTime gave; the step at step_time is a
 * time event, so that a host stops there. */
MODEL_ME_ALGEBRAIC

double model_me_next_time_event(Instance *inst) {
    const ModelState *m = state_of(inst);
    return m->step_height != 0.0 && time_at(inst, 0) < m->step_time ? m->step_time : INFINITY;
}

MODEL_NO_OWN_EVENTS

/* r(t) has neither states nor inputs. */
void model_me_directional(Instance *inst, const double s[], double d[]) {
    (void)inst, (void)s;
    d[VR_y] = 0.0;
}
