/* The paper's discrete H-infinity controller C(z), eq. eq_controller1, as the
 * transfer function y = b(z^-1)/a(z^-1) u (components/fmi/blocks.py). */
#include "portable.h"

#include "df2t.h"
#include "sampler.h"

struct ModelState {
    Df2t c;
    Sampler me; /* model exchange: no co-simulation step changes it */
    Df2tState x;
};
const size_t model_state_size = sizeof(struct ModelState);
const size_t model_mutable_offset = offsetof(struct ModelState, x);

int model_setup(Instance *inst) {
    return df2t_setup(inst, &state_of(inst)->c, vars(inst) + VR_b_0, vars(inst) + VR_a_0, DF2T_MAX_COEFFICIENTS, "b",
                      "a", "u path");
}

void model_outputs(Instance *inst) {
    const ModelState *m = state_of(inst);
    vars(inst)[VR_y] = df2t_output(&m->c, &m->x, vars(inst)[VR_u]);
}

int model_step(Instance *inst, long long n, double h) {
    ModelState *m = state_of(inst);
    (void)h;
    for (long long i = 0; i < n; i++) df2t_update(&m->c, &m->x, vars(inst)[VR_u]);
    return 1;
}

/* Model exchange: the same recursion at the time events k Ts, y(k) held until the next. */
MODEL_ME_SAMPLED

void model_event_update(Instance *inst, int *states_changed) {
    ModelState *m = state_of(inst);
    *states_changed = 0;
    for (double Ts = vars(inst)[VR_Ts]; sampler_due(inst, &m->me, Ts); m->me.samples++)
        m->me.y = df2t_update(&m->c, &m->x, vars(inst)[VR_u]);
}

MODEL_NO_OWN_EVENTS

/* y is held between samples; before the first, y = b[0] u + the state's part (df2t_output). */
void model_me_directional(Instance *inst, const double s[], double d[]) {
    const ModelState *m = state_of(inst);
    d[VR_y] = m->me.samples ? 0.0 : m->c.b[0] * s[VR_u];
}
