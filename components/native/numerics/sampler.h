/* Model exchange of a discrete block: its samples are time events at
 * start + k Ts (no accumulated rounding, as time_at in co-simulation), its
 * output is held between them. */
#ifndef RDOB_SAMPLER_H
#define RDOB_SAMPLER_H

#include "model.h"

typedef struct {
    long long samples; /* samples taken (0: none yet, the output follows the input) */
    double y;          /* the output of the last sample, held */
} Sampler;

/* The time of the next sample. */
static inline double sampler_next(const Instance *inst, const Sampler *s, double Ts) {
    return start_time_of(inst) + (double)s->samples * Ts;
}

/* The host stands at the next sample (within 1e-9 Ts: hosts compute the event time). */
static inline int sampler_due(const Instance *inst, const Sampler *s, double Ts) {
    return time_at(inst, 0) >= sampler_next(inst, s, Ts) - 1e-9 * Ts;
}

/* The ME functions a sampled block (ModelState field `me`, parameter Ts) shares: no
 * continuous state; before the first sample the output follows the input as at
 * k = 0 in co-simulation, then y(k) is held; the next sample is the next time event. */
#define MODEL_ME_SAMPLED                                                   \
    MODEL_ME_NO_STATES                                                     \
    int model_me_setup(Instance *inst) {                                   \
        state_of(inst)->me.samples = 0;                                    \
        return 1;                                                          \
    }                                                                      \
    void model_me_outputs(Instance *inst) {                                \
        const ModelState *m = state_of(inst);                              \
        if (m->me.samples) vars(inst)[VR_y] = m->me.y;                     \
        else model_outputs(inst);                                          \
    }                                                                      \
    double model_me_next_time_event(Instance *inst) {                      \
        return sampler_next(inst, &state_of(inst)->me, vars(inst)[VR_Ts]); \
    }

#endif
