/* CgLp reset element (paper section 3.4): SORE R (eq. Reset-lag) with its
 * states reset at the interpolated zero crossing of the input (x_R -> gamma x_R,
 * A_rho of eq. Arhocglp), in series with the Tustin lead L (eq. Linear-lead).
 * Same operations as components/cglp.py CgLp; see its docstrings for why. */
#include <math.h>

#include "checks.h"
#include "df2t.h"
#include "sore.h"

struct ModelState {
    Sore sore;                            /* SORE's A and B, sore_matrices */
    RampPropagator full;                  /* over a whole sample */
    Df2t lead;
    double gamma, Ts;
    double x[2], e_prev, last_sign;
    int reset_count;
};
const size_t model_state_size = sizeof(struct ModelState);

/* lead_tf + lead_tustin: L's bilinear equivalent, unnormalised. */
static void bilinear(double c0, double c1, double c2, double K, double K2, double out[3]) {
    out[0] = c0 * K2 + c1 * K + c2;
    out[1] = 2.0 * (c2 - c0 * K2);
    out[2] = c0 * K2 - c1 * K + c2;
}

int model_setup(Instance *inst) {
    ModelState *m = state_of(inst);
    const double *v = vars(inst);
    double omega_r = v[VR_omega_r], zeta_r = v[VR_zeta_r], omega_f = v[VR_omega_f];
    double alpha = v[VR_alpha], gamma = v[VR_gamma], Ts = v[VR_Ts];
    if (!check_positive(inst, "omega_r", omega_r) || !check_positive(inst, "zeta_r", zeta_r) ||
        !check_positive(inst, "alpha", alpha) ||
        !check_greater(inst, "omega_f", omega_f, "omega_r", omega_r) ||
        !check_in_range(inst, "gamma", gamma, -1.0, 1.0) || !check_positive(inst, "Ts", Ts))
        return 0;
    Sore sore = {0.0, 1.0, -pow(omega_r, 2.0), -2.0 * zeta_r * omega_r, 0.0, pow(omega_r, 2.0)};
    m->sore = sore;
    m->full = sore_ramp_propagator(&m->sore, Ts);
    double w_ra = alpha * omega_r, g = pow(omega_f / w_ra, 2.0);
    double K = 2.0 / Ts, K2 = K * K, b[3], a[3];
    bilinear(g * 1.0, g * (2.0 * zeta_r * w_ra), g * pow(w_ra, 2.0), K, K2, b);
    bilinear(1.0, 2.0 * omega_f, pow(omega_f, 2.0), K, K2, a);
    if (!df2t_setup(inst, &m->lead, b, a, 3, "lead b", "lead a", "CgLp lead")) return 0;
    m->x[0] = m->x[1] = 0.0;
    m->e_prev = m->last_sign = 0.0;
    m->reset_count = 0;
    m->gamma = gamma;
    m->Ts = Ts;
    return 1;
}

static void apply(const RampPropagator *r, const double x0[2], double e0, double e1, double x[2]) {
    double y0 = r->p00 * x0[0] + r->p01 * x0[1] + r->g0[0] * e0 + r->g1[0] * e1;
    double y1 = r->p10 * x0[0] + r->p11 * x0[1] + r->g0[1] * e0 + r->g1[1] * e1;
    x[0] = y0;
    x[1] = y1;
}

/* R over a fraction h of the sample (CgLp._propagate). */
static void propagate(const ModelState *m, double x[2], double e0, double e1, double h) {
    if (h <= 0.0) return;
    RampPropagator r = sore_ramp_propagator(&m->sore, h);
    apply(&r, x, e0, e1, x);
}

/* R's state at the next sample for input e (CgLp._advance); returns whether it
 * resets: e's sign differs from that of the last non-zero input sample. The
 * reset is placed at the zero crossing of the interpolated input. */
static int advance(const ModelState *m, double e, double x[2]) {
    int sign = (e > 0.0) - (e < 0.0);
    int crossed = sign != 0 && m->last_sign != 0.0 && (double)sign != m->last_sign;
    double e0 = m->e_prev;
    if (crossed) {
        double theta = e0 != 0.0 ? e0 / (e0 - e) : 0.0;
        x[0] = m->x[0];
        x[1] = m->x[1];
        propagate(m, x, e0, 0.0, theta * m->Ts);
        x[0] = m->gamma * x[0];
        x[1] = m->gamma * x[1];
        propagate(m, x, 0.0, e, (1.0 - theta) * m->Ts);
    } else {
        apply(&m->full, m->x, e0, e, x);
    }
    return crossed;
}

void model_outputs(Instance *inst) {
    ModelState *m = state_of(inst);
    double *v = vars(inst), x[2];
    int crossed = advance(m, v[VR_u], x);
    v[VR_y] = df2t_output(&m->lead, x[0]);
    v[VR_reset_count] = (double)(m->reset_count + crossed);
}

int model_step(Instance *inst, long long n, double h) {
    ModelState *m = state_of(inst);
    double e = vars(inst)[VR_u], x[2];
    (void)h;
    for (long long i = 0; i < n; i++) {
        int crossed = advance(m, e, x);
        df2t_update(&m->lead, x[0]);
        m->x[0] = x[0];
        m->x[1] = x[1];
        m->e_prev = e;
        if (e != 0.0) m->last_sign = copysign(1.0, e);
        if (crossed) {
            m->reset_count += 1;
            log_event(inst, "reset #%d at t = %.6f s (input %.4g)", m->reset_count, time_at(inst, i), e);
        }
    }
    return 1;
}
