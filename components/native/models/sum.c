/* Signed summing junction y = sum_i sign_i u_i, sign_i in {-1, 0, +1}
 * (components/model/sources.py Sum): the loop's error and DOB junctions. */
#include "portable.h"

#include <math.h>
#include <stdio.h>

#include "model.h"

struct ModelState {
    double sign[4];
};
const size_t model_state_size = sizeof(struct ModelState);
const size_t model_mutable_offset = sizeof(struct ModelState); /* stateless */

static const int SIGNS[4] = {VR_sign1, VR_sign2, VR_sign3, VR_sign4};
static const int INPUTS[4] = {VR_u1, VR_u2, VR_u3, VR_u4};

int model_setup(Instance *inst) {
    ModelState *m = state_of(inst);
    for (int i = 0; i < 4; i++) {
        double s = vars(inst)[SIGNS[i]];
        if (!(s == -1.0 || s == 0.0 || s == 1.0)) return refuse(inst, "sign%d = %g must be -1, 0 or +1", i + 1, s);
        m->sign[i] = s;
    }
    return 1;
}

void model_outputs(Instance *inst) {
    const ModelState *m = state_of(inst);
    double *v = vars(inst), y = 0.0; /* Python's sum() starts at 0 */
    for (int i = 0; i < 4; i++) y += m->sign[i] * v[INPUTS[i]];
    v[VR_y] = y;
}

int model_step(Instance *inst, long long n, double h) {
    (void)inst, (void)n, (void)h; /* stateless */
    return 1;
}

/* Model exchange: algebraic, no events. */
MODEL_ME_ALGEBRAIC

double model_me_next_time_event(Instance *inst) {
    (void)inst;
    return INFINITY;
}

MODEL_NO_OWN_EVENTS

/* y = sum_i sign_i u_i: linear. */
void model_me_directional(Instance *inst, const double s[], double d[]) {
    const ModelState *m = state_of(inst);
    double y = 0.0;
    for (int i = 0; i < 4; i++) y += m->sign[i] * s[INPUTS[i]];
    d[VR_y] = y;
}
