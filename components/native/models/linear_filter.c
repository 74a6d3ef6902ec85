/* y = F(z) u + F_b(z) u_b (components/fmi/blocks.py LinearFilterSlave): Q, Q1,
 * Q2 = Q/Q1 (eq. Q-filter, eq. Qfilter) and the DOB estimate
 * d_hat = Q P_nd^-1 y - Q u_p, whose u_b path is strictly proper. */
#include "portable.h"

#include "checks.h"
#include "df2t.h"
#include "sampler.h"

struct ModelState {
    Df2t f, f_b;
    Sampler me; /* model exchange: no co-simulation step changes it */
    Df2tState x, x_b;
};
const size_t model_state_size = sizeof(struct ModelState);
const size_t model_mutable_offset = offsetof(struct ModelState, x);

int model_setup(Instance *inst) {
    ModelState *m = state_of(inst);
    const double *v = vars(inst);
    if (!df2t_setup(inst, &m->f, v + VR_b_0, v + VR_a_0, DF2T_MAX_COEFFICIENTS, "b", "a", "u path")) return 0;
    if (v[VR_b_b_0] != 0.0)
        return refuse(inst, "b_b[0] = %g must be 0, the u_b path has no direct feedthrough (it closes the DOB loop)",
                      v[VR_b_b_0]);
    return df2t_setup(inst, &m->f_b, v + VR_b_b_0, v + VR_a_b_0, DF2T_MAX_COEFFICIENTS, "b_b", "a_b", "u_b path");
}

void model_outputs(Instance *inst) {
    const ModelState *m = state_of(inst);
    double *v = vars(inst);
    v[VR_y] = df2t_output(&m->f, &m->x, v[VR_u]) + df2t_output(&m->f_b, &m->x_b, v[VR_u_b]);
}

int model_step(Instance *inst, long long n, double h) {
    ModelState *m = state_of(inst);
    const double *v = vars(inst);
    (void)h;
    for (long long i = 0; i < n; i++) {
        df2t_update(&m->f, &m->x, v[VR_u]);
        df2t_update(&m->f_b, &m->x_b, v[VR_u_b]);
    }
    return 1;
}

/* Model exchange: the same recursions at the time events k Ts, y(k) held until the next. */
MODEL_ME_SAMPLED

void model_event_update(Instance *inst, int *states_changed) {
    ModelState *m = state_of(inst);
    const double *v = vars(inst);
    *states_changed = 0;
    for (; sampler_due(inst, &m->me, v[VR_Ts]); m->me.samples++)
        m->me.y = df2t_update(&m->f, &m->x, v[VR_u]) + df2t_update(&m->f_b, &m->x_b, v[VR_u_b]);
}

MODEL_NO_OWN_EVENTS

/* y is held between samples; before the first, y = b[0] u + b_b[0] u_b + the states' part (df2t_output). */
void model_me_directional(Instance *inst, const double s[], double d[]) {
    const ModelState *m = state_of(inst);
    d[VR_y] = m->me.samples ? 0.0 : m->f.b[0] * s[VR_u] + m->f_b.b[0] * s[VR_u_b];
}
